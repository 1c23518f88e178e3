// CUDA autocast state across libtorch versions (1.13's global switch, the per-device API of
// 2.4 and later), for the trainer and the gradient checkpoint's rerun.
#pragma once

#include <c10/core/ScalarType.h>

namespace dedode::models {

bool CudaAutocastEnabled();
at::ScalarType CudaAutocastDtype();
void SetCudaAutocast(bool on, at::ScalarType dtype);

}  // namespace dedode::models
