// NumPy objects inside pickles (np.save with allow_pickle, LoFTR/DKM scene infos): an
// allow-list extension of the restricted unpickler. Accepted globals, and nothing else:
// numpy.core.multiarray._reconstruct / numpy._core.multiarray._reconstruct (with
// numpy.ndarray), numpy.dtype, numpy.core.multiarray.scalar (and the numpy._core names).
// Numeric dtypes b1, i1-i8, u1-u8, f2-f8 (little-endian or not applicable) and object
// arrays ("O8") are supported; object elements are ordinary pickle values.
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

#include "dedode/io/pickle.h"

namespace dedode::io {

struct NumpyArray {
  char kind = 'f';             // 'f' float, 'i' signed, 'u' unsigned, 'b' bool, 'O' object
  int itemsize = 8;            // bytes per element (8 for object arrays)
  std::vector<int64_t> shape;  // () for scalars
  bool fortran = false;        // column-major data
  std::string data;            // raw little-endian bytes (numeric arrays)
  int64_t numel() const;
  // Element i (in C order) as double; throws for object arrays.
  double at(int64_t i) const;
};

// Hooks that build numpy arrays / dtypes / scalars; `base` handles any other global
// (may be empty). Object arrays are kObject values of type "numpy.ndarray" whose
// elements are in PickleValue::items.
PickleHooks NumpyHooks(const PickleHooks& base = {});

// The array in a "numpy.ndarray" / "numpy.scalar" value, or nullptr.
const NumpyArray* NumpyOf(const PickleValue& v);

// Reads a whole file as a pickle with NumpyHooks. Also accepts a .npy file holding an
// object array (allow_pickle) and returns its single pickled object.
PickleValuePtr LoadNumpyPickle(const std::string& path, const PickleLimits& limits = {});

// Convenience accessors with errors naming `what`: numeric array -> doubles (C order),
// 3x3 / 4x4 matrices, ints.
std::vector<double> ToDoubles(const PickleValue& v, const std::string& what);
cv::Matx33d ToMatx33(const PickleValue& v, const std::string& what);
cv::Matx44d ToMatx44(const PickleValue& v, const std::string& what);

// Dict field `key` of `d`; throws "<source>: no '<key>'" when absent.
const PickleValue& RequireField(const PickleValue& d, const std::string& key, const std::string& source);

// Elements of a list, tuple or 1-D object array; throws naming `what` otherwise.
const std::vector<PickleValuePtr>& ObjectElements(const PickleValue& v, const std::string& what);

}  // namespace dedode::io
