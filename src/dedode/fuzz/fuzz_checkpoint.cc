// libFuzzer target: .pth archives (zip reader + torch pickle + storages, io/checkpoint.h).
#include <cstdint>
#include <stdexcept>

#include "dedode/fuzz/fuzz_input.h"
#include "dedode/io/checkpoint.h"
#include "dedode/io/zip_archive.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = dedode::fuzz::WriteInput(data, size, "input.pth");
  try {
    const dedode::io::StateDict sd = dedode::io::LoadStateDict(path);
    (void)sd.NumParameters();
  } catch (const std::exception&) {}
  try {  // every entry of the archive, CRC-checked
    dedode::io::ZipArchive z(path);
    for (const auto& e : z.entries()) (void)z.Read(e.name);
  } catch (const std::exception&) {}
  return 0;
}
