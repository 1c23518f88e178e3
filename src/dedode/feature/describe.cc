#include "dedode/feature/describe.h"

#include <ATen/ATen.h>

#include <stdexcept>

namespace dedode::feature {

at::Tensor SampleDescriptions(const at::Tensor& grid, const at::Tensor& keypoints) {
  if (grid.dim() != 4) throw std::invalid_argument("SampleDescriptions: grid must be (B, D, H, W)");
  if (keypoints.dim() != 3 || keypoints.size(2) != 2 || keypoints.size(0) != grid.size(0))
    throw std::invalid_argument("SampleDescriptions: keypoints must be (B, K, 2) with the grid's B");
  if (grid.is_contiguous(at::MemoryFormat::ChannelsLast) && !grid.is_contiguous()) {
    // Channels-last grid (the fused engine's output): gather the four neighbours' rows of
    // D values directly, no NCHW copy of the (large) grid. Same maths as grid_sample
    // (bilinear, zeros padding, align_corners=False): pixel = ((x + 1) * W - 1) / 2.
    const int64_t B = grid.size(0), D = grid.size(1), H = grid.size(2), W = grid.size(3), K = keypoints.size(1);
    const at::Tensor g2 = grid.permute({0, 2, 3, 1}).reshape({B * H * W, D});
    const at::Tensor kp = keypoints.to(grid.device(), at::kFloat);
    const at::Tensor px = ((kp.select(2, 0) + 1) * W - 1) / 2, py = ((kp.select(2, 1) + 1) * H - 1) / 2;
    const at::Tensor x0 = px.floor(), y0 = py.floor();
    const at::Tensor fx = px - x0, fy = py - y0;
    const at::Tensor base = (at::arange(B, kp.options().dtype(at::kLong)) * (H * W)).unsqueeze(1);
    at::Tensor out = at::zeros({B, K, D}, grid.options().dtype(at::kFloat));
    for (int dy = 0; dy <= 1; ++dy)
      for (int dx = 0; dx <= 1; ++dx) {
        const at::Tensor xi = x0 + dx, yi = y0 + dy;
        const at::Tensor w = (dx ? fx : 1 - fx) * (dy ? fy : 1 - fy) *
                             ((xi >= 0) & (xi <= W - 1) & (yi >= 0) & (yi <= H - 1)).to(at::kFloat);
        const at::Tensor idx = base + yi.clamp(0, H - 1).to(at::kLong) * W + xi.clamp(0, W - 1).to(at::kLong);
        out.add_(g2.index_select(0, idx.reshape({-1})).reshape({B, K, D}).to(at::kFloat) * w.unsqueeze(2));
      }
    return out;
  }
  at::Tensor g = grid.to(at::kFloat);
  at::Tensor k = keypoints.to(g.device(), at::kFloat).unsqueeze(1);  // (B, 1, K, 2)
  // mode 0 = bilinear, padding 0 = zeros
  at::Tensor s = at::grid_sampler(g, k, 0, 0, /*align_corners=*/false);  // (B, D, 1, K)
  return s.squeeze(2).transpose(1, 2).contiguous();
}

}  // namespace dedode::feature
