// NumPy .npy reading and writing (format versions 1.0-3.0, little-endian, C or Fortran
// order; dtypes f2/f4/f8, i1/i2/i4/i8, u1, b1). The header is validated against the file
// size before any allocation. Used for parity fixtures and for `dedode detect` output.
#pragma once

#include <ATen/core/Tensor.h>

#include <string>

namespace dedode::io {

// Reads a .npy file into a contiguous CPU tensor of the stored dtype.
at::Tensor ReadNpy(const std::string& path);
// Parses .npy bytes (`source` names them in errors).
at::Tensor ParseNpy(const std::string& bytes, const std::string& source);
// Encodes a tensor (any strides or device; f16/f32/f64/i8-i64/u8/bool) as .npy v1.0 bytes.
std::string EncodeNpy(const at::Tensor& tensor);
// Writes EncodeNpy(tensor) to `path`.
void WriteNpy(const at::Tensor& tensor, const std::string& path);

}  // namespace dedode::io
