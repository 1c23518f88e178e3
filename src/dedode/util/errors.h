// Exception types that callers may want to tell apart from other failures. Each derives
// from the standard type the code threw before, so `catch (const std::runtime_error&)`
// still catches it; the Python module maps FileNotFound to FileNotFoundError.
#pragma once

#include <stdexcept>

namespace dedode {

// A file that was asked for does not exist (an image, a weights file that no search
// place holds). The message names the file and, for weights, the places searched.
class FileNotFound : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace dedode
