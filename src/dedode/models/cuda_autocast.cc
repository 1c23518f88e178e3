#include "dedode/models/cuda_autocast.h"

#include <ATen/autocast_mode.h>
#include <torch/version.h>

namespace dedode::models {

#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 4)
bool CudaAutocastEnabled() { return at::autocast::is_autocast_enabled(at::kCUDA); }
at::ScalarType CudaAutocastDtype() { return at::autocast::get_autocast_dtype(at::kCUDA); }
void SetCudaAutocast(bool on, at::ScalarType dtype) {
  at::autocast::set_autocast_dtype(at::kCUDA, dtype);
  at::autocast::set_autocast_enabled(at::kCUDA, on);
}
#else
bool CudaAutocastEnabled() { return at::autocast::is_enabled(); }
at::ScalarType CudaAutocastDtype() { return at::autocast::get_autocast_gpu_dtype(); }
void SetCudaAutocast(bool on, at::ScalarType dtype) {
  at::autocast::set_autocast_gpu_dtype(dtype);
  at::autocast::set_enabled(on);
}
#endif

}  // namespace dedode::models
