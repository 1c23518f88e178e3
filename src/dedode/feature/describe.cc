#include "dedode/feature/describe.h"

#include <ATen/ATen.h>

#include <stdexcept>

#include "dedode/kernels/bilinear_taps.h"

namespace dedode::feature {

at::Tensor SampleDescriptions(const at::Tensor& grid, const at::Tensor& keypoints) {
  if (grid.dim() != 4) throw std::invalid_argument("SampleDescriptions: grid must be (B, D, H, W)");
  if (keypoints.dim() != 3 || keypoints.size(2) != 2 || keypoints.size(0) != grid.size(0))
    throw std::invalid_argument("SampleDescriptions: keypoints must be (B, K, 2) with the grid's B");
  if (grid.is_contiguous(at::MemoryFormat::ChannelsLast) && !grid.is_contiguous()) {
    // Channels-last grid (the fused engine's output): gather the four neighbours' rows of
    // D values directly, no NCHW copy of the (large) grid; same maths as grid_sample.
    return kernels::GatherTaps(grid, kernels::GridSampleTaps(keypoints.to(grid.device()), grid.size(2), grid.size(3)));
  }
  at::Tensor g = grid.to(at::kFloat);
  at::Tensor k = keypoints.to(g.device(), at::kFloat).unsqueeze(1);  // (B, 1, K, 2)
  // mode 0 = bilinear, padding 0 = zeros
  at::Tensor s = at::grid_sampler(g, k, 0, 0, /*align_corners=*/false);  // (B, D, 1, K)
  return s.squeeze(2).transpose(1, 2).contiguous();
}

}  // namespace dedode::feature
