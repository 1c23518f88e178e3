// libFuzzer target: the restricted unpickler with the numpy allow-list (io/pickle.h,
// io/numpy_pickle.h). Any input must end in a value or a std::exception.
#include <cstdint>
#include <stdexcept>
#include <string>

#include "dedode/io/numpy_pickle.h"
#include "dedode/io/pickle.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
    dedode::io::PickleValuePtr v = dedode::io::Unpickle(bytes, dedode::io::NumpyHooks(), "fuzz.pkl");
    (void)v->Describe();
  } catch (const std::exception&) {}
  return 0;
}
