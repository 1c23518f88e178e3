// libFuzzer target: .npy arrays (io/npy.h) and .npy / .npz pickles of numpy objects
// (io/numpy_pickle.h LoadNumpyPickle, as scene infos are read).
#include <cstdint>
#include <stdexcept>
#include <string>

#include "dedode/fuzz/fuzz_input.h"
#include "dedode/io/npy.h"
#include "dedode/io/numpy_pickle.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
    (void)dedode::io::ParseNpy(bytes, "fuzz.npy").numel();
  } catch (const std::exception&) {}
  try {
    const std::string path = dedode::fuzz::WriteInput(data, size, "input.npy");
    dedode::io::PickleValuePtr v = dedode::io::LoadNumpyPickle(path);
    (void)v->Describe();
  } catch (const std::exception&) {}
  return 0;
}
