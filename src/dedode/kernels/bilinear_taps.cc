#include "dedode/kernels/bilinear_taps.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <stdexcept>
#include <string>

namespace dedode::kernels {
namespace {

// Left tap, right tap and right weight of F.interpolate's linear resampling from `in` to
// `out` samples (align_corners=False) for integer output positions `pos` (float32 math as
// PyTorch's CPU kernel: scale = in / out, source clamped at 0, right tap clamped to in - 1).
void UpsampleAxis(const at::Tensor& pos, int64_t in, int64_t out, at::Tensor& lo, at::Tensor& hi, at::Tensor& lam) {
  const float scale = float(in) / float(out);
  const at::Tensor src = ((pos.to(at::kFloat) + 0.5f) * scale - 0.5f).clamp_min(0.0f);
  lo = src.floor().to(at::kLong).clamp_max(in - 1);
  lam = (src - lo.to(at::kFloat)).clamp(0.0f, 1.0f);
  hi = (lo + 1).clamp_max(in - 1);
}

// out[k] = sum_t w[k, t] * rows[idx[k, t]] (float accumulation), points in parallel.
template <typename T>
void GatherRowsCpu(const T* src, const int64_t* ip, const float* wp, int64_t points, int64_t T_, int64_t C,
                   float* dst) {
  at::parallel_for(0, points, 64, [&](int64_t begin, int64_t end) {
    for (int64_t k = begin; k < end; ++k) {
      float* o = dst + k * C;
      for (int64_t c = 0; c < C; ++c) o[c] = 0.0f;
      for (int64_t t = 0; t < T_; ++t) {
        const float w = wp[k * T_ + t];
        if (w == 0.0f) continue;
        const T* r = src + ip[k * T_ + t] * C;
        for (int64_t c = 0; c < C; ++c) o[c] += w * float(r[c]);
      }
    }
  });
}

}  // namespace

BilinearTaps GridSampleTaps(const at::Tensor& keypoints, int64_t H, int64_t W) {
  if (keypoints.dim() != 3 || keypoints.size(2) != 2)
    throw std::invalid_argument("GridSampleTaps: keypoints must be (B, K, 2), got " + std::to_string(keypoints.dim()) +
                                " dimensions");
  if (H < 1 || W < 1) throw std::invalid_argument("GridSampleTaps: empty grid");
  const at::Tensor kp = keypoints.to(at::kFloat);
  if (kp.numel() > 0 && !at::isfinite(kp).all().item<bool>())
    throw std::invalid_argument("GridSampleTaps: keypoints must be finite (NaN or inf given)");
  const at::Tensor px = ((kp.select(2, 0) + 1) * float(W) - 1) / 2, py = ((kp.select(2, 1) + 1) * float(H) - 1) / 2;
  const at::Tensor x0 = px.floor(), y0 = py.floor();
  const at::Tensor fx = px - x0, fy = py - y0;
  std::vector<at::Tensor> ys, xs, ws;
  for (int dy = 0; dy <= 1; ++dy)
    for (int dx = 0; dx <= 1; ++dx) {
      const at::Tensor xi = x0 + dx, yi = y0 + dy;
      const at::Tensor inside = (xi >= 0) & (xi <= W - 1) & (yi >= 0) & (yi <= H - 1);
      ws.push_back((dx ? fx : 1 - fx) * (dy ? fy : 1 - fy) * inside.to(at::kFloat));
      ys.push_back(yi.clamp(0, H - 1).to(at::kLong));
      xs.push_back(xi.clamp(0, W - 1).to(at::kLong));
    }
  return {at::stack(ys, 2), at::stack(xs, 2), at::stack(ws, 2)};
}

BilinearTaps ComposeUpsampleTaps(const BilinearTaps& fine, int64_t H, int64_t W, int64_t h, int64_t w) {
  if (h < 1 || w < 1 || h > H || w > W)
    throw std::invalid_argument("ComposeUpsampleTaps: source grid " + std::to_string(h) + "x" + std::to_string(w) +
                                " must be non-empty and not larger than " + std::to_string(H) + "x" +
                                std::to_string(W));
  at::Tensor y0, y1, ly, x0, x1, lx;
  UpsampleAxis(fine.y, h, H, y0, y1, ly);
  UpsampleAxis(fine.x, w, W, x0, x1, lx);
  const at::Tensor ys = at::cat({y0, y0, y1, y1}, 2), xs = at::cat({x0, x1, x0, x1}, 2);
  const at::Tensor ws =
      at::cat({(1 - ly) * (1 - lx), (1 - ly) * lx, ly * (1 - lx), ly * lx}, 2) * fine.weight.repeat({1, 1, 4});
  return {ys, xs, ws};
}

at::Tensor GatherTaps(const at::Tensor& grid, const BilinearTaps& taps) {
  if (grid.dim() != 4) throw std::invalid_argument("GatherTaps: grid must be (B, C, H, W)");
  const int64_t B = grid.size(0), C = grid.size(1), H = grid.size(2), W = grid.size(3);
  if (taps.y.dim() != 3 || taps.y.size(0) != B)
    throw std::invalid_argument("GatherTaps: taps must be (B, K, T) with the grid's batch size " + std::to_string(B));
  const int64_t K = taps.y.size(1), T = taps.y.size(2);
  if (taps.x.sizes() != taps.y.sizes() || taps.weight.sizes() != taps.y.sizes())
    throw std::invalid_argument("GatherTaps: taps y, x and weight must have the same (B, K, T) shape");
  if (taps.y.numel() > 0) {
    // The CPU loop reads rows by these indices: refuse any outside the grid.
    const auto [ymin, ymax] = at::aminmax(taps.y);
    const auto [xmin, xmax] = at::aminmax(taps.x);
    if (ymin.item<int64_t>() < 0 || ymax.item<int64_t>() >= H || xmin.item<int64_t>() < 0 || xmax.item<int64_t>() >= W)
      throw std::invalid_argument("GatherTaps: tap outside the " + std::to_string(H) + "x" + std::to_string(W) +
                                  " grid");
  }
  const at::Tensor rows =
      grid.contiguous(at::MemoryFormat::ChannelsLast).permute({0, 2, 3, 1}).reshape({B * H * W, C}).contiguous();
  const at::Tensor base =
      (at::arange(B, at::TensorOptions().dtype(at::kLong).device(grid.device())) * (H * W)).view({B, 1, 1});
  const at::Tensor index = (base + taps.y.to(grid.device()) * W + taps.x.to(grid.device())).view({B * K, T});
  const at::Tensor weight = taps.weight.to(grid.device(), at::kFloat).view({B * K, 1, T});
  at::Tensor out = at::empty({B * K, C}, grid.options().dtype(at::kFloat));
  if (rows.device().is_cpu() && (rows.scalar_type() == at::kFloat || rows.scalar_type() == at::kBFloat16)) {
    // CPU: accumulate each point's weighted rows in place (one output row in L1 at a time).
    const at::Tensor idx = index.contiguous(), wt = weight.contiguous();
    if (rows.scalar_type() == at::kFloat)
      GatherRowsCpu(rows.data_ptr<float>(), idx.data_ptr<int64_t>(), wt.data_ptr<float>(), B * K, T, C,
                    out.data_ptr<float>());
    else
      GatherRowsCpu(rows.data_ptr<at::BFloat16>(), idx.data_ptr<int64_t>(), wt.data_ptr<float>(), B * K, T, C,
                    out.data_ptr<float>());
    return out.view({B, K, C});
  }
  // Elsewhere: chunks of points keep the gathered (chunk, T, C) rows around 32 MB.
  const int64_t chunk = std::max<int64_t>(1, (int64_t(8) << 20) / std::max<int64_t>(1, T * C));
  for (int64_t s = 0; s < B * K; s += chunk) {
    const int64_t n = std::min(chunk, B * K - s);
    const at::Tensor g = rows.index_select(0, index.narrow(0, s, n).reshape({-1})).view({n, T, C}).to(at::kFloat);
    out.narrow(0, s, n).copy_(at::bmm(weight.narrow(0, s, n), g).squeeze(1));
  }
  return out.view({B, K, C});
}

at::Tensor TapWeightSum(const BilinearTaps& taps) { return taps.weight.sum(2); }

}  // namespace dedode::kernels
