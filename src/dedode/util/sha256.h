// SHA-256 (FIPS 180-4), for verifying downloaded weight files.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace dedode::util {

class Sha256 {
 public:
  Sha256();
  void Update(const void* data, size_t size);
  std::string HexDigest();  // 64 lower-case hex digits; ends the computation

 private:
  void Block(const uint8_t* p);
  uint32_t h_[8];
  uint8_t buffer_[64];
  size_t buffered_ = 0;
  uint64_t total_ = 0;
};

// SHA-256 of a whole file (streamed); throws std::runtime_error naming an unreadable file.
std::string Sha256OfFile(const std::string& path);

}  // namespace dedode::util
