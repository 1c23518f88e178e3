// Read-only access to the uncompressed ZIP archives written by torch.save (and numpy's
// .npz). Only the "stored" method (no compression) is accepted, which is what torch.save
// writes; ZIP64 records are supported so files above 4 GiB work. Every offset and size is
// checked against the file size before anything is read or allocated.
#pragma once

#include <cstdint>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace dedode::io {

struct ZipEntry {
  std::string name;          // Full path inside the archive.
  uint64_t data_offset = 0;  // Offset of the first data byte in the file.
  uint64_t size = 0;         // Uncompressed (= stored) size in bytes.
  uint32_t crc32 = 0;        // CRC-32 from the central directory.
};

class ZipArchive {
 public:
  // Opens `path` and parses its central directory. Throws std::runtime_error naming the
  // file and the problem (not a zip, truncated, compressed entry, overlapping data...).
  explicit ZipArchive(const std::string& path);

  const std::string& path() const { return path_; }
  uint64_t file_size() const { return file_size_; }
  const std::vector<ZipEntry>& entries() const { return entries_; }

  // Entry by exact name, or nullptr.
  const ZipEntry* Find(const std::string& name) const;
  // Reads a whole entry into memory (throws if absent).
  std::string Read(const std::string& name) const;
  // Reads `entry` into caller memory of exactly entry.size bytes.
  void ReadInto(const ZipEntry& entry, void* dst) const;
  // Verifies the CRC-32 of an entry already read.
  static uint32_t Crc32(const void* data, size_t size);

 private:
  std::string path_;
  uint64_t file_size_ = 0;
  mutable std::ifstream in_;
  std::vector<ZipEntry> entries_;
  std::map<std::string, size_t> index_;

  void ReadAt(uint64_t offset, void* dst, uint64_t size) const;
};

// Writes an uncompressed ZIP archive (the layout torch.save produces: stored entries, data
// aligned to 64 bytes through the local header's extra field). Sizes must stay below 4 GiB
// per entry and in total (no ZIP64 on write).
class ZipWriter {
 public:
  explicit ZipWriter(const std::string& path);
  ~ZipWriter();
  void Add(const std::string& name, const void* data, size_t size);
  void Add(const std::string& name, const std::string& data) { Add(name, data.data(), data.size()); }
  // Writes the central directory and closes the file; throws on I/O failure.
  void Finish();

 private:
  struct Record {
    std::string name;
    uint32_t crc, size, offset;
  };
  std::string path_;
  std::ofstream out_;
  std::vector<Record> records_;
  uint64_t pos_ = 0;
  bool finished_ = false;
  void Write(const void* p, size_t n);
};

}  // namespace dedode::io
