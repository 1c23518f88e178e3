#include "dedode/train/gt_warp.h"

#include <ATen/ATen.h>

#include <stdexcept>
#include <string>

#include "dedode/feature/keypoints.h"
#include "dedode/models/state_dict.h"

namespace dedode::train {

void GtWarpOptions::Check() const {
  if (!(relative_depth_error_threshold > 0))
    throw std::invalid_argument("GtWarpOptions: relative_depth_error_threshold must be > 0");
  if ((height != -1 && height < 1) || (width != -1 && width < 1))
    throw std::invalid_argument("GtWarpOptions: height / width must be -1 or >= 1, got " + std::to_string(height) +
                                " / " + std::to_string(width));
}
namespace {

void CheckShape(const at::Tensor& t, const char* name, std::initializer_list<int64_t> tail, int64_t batch) {
  const std::string where = std::string("ComputeGtWarp: ") + name;
  if (!t.defined()) throw std::invalid_argument(where + " is undefined");
  if (!at::isFloatingType(t.scalar_type())) throw std::invalid_argument(where + " must be floating point");
  const int64_t dims = 1 + int64_t(tail.size());
  bool ok = t.dim() == dims && (batch < 0 || t.size(0) == batch);
  int64_t d = 1;
  for (int64_t s : tail) {
    if (ok && s > 0 && t.size(d) != s) ok = false;
    ++d;
  }
  if (!ok) {
    std::string want = "(B";
    for (int64_t s : tail) want += s > 0 ? ", " + std::to_string(s) : std::string(", *");
    throw std::invalid_argument(where + ": expected shape " + want + ") with B = " + std::to_string(batch) + ", got " +
                                models::ShapeString(t.sizes()));
  }
}

// Bilinear sample of (B, h, w) maps at normalised points (B, L, 2): (B, L).
at::Tensor SampleMap(const at::Tensor& map, const at::Tensor& points) {
  return at::grid_sampler(map.unsqueeze(1), points.unsqueeze(2), /*bilinear*/ 0, /*zeros*/ 0,
                          /*align_corners=*/false)
      .select(1, 0)
      .select(-1, 0);
}

}  // namespace

KeypointWarp WarpKeypointsByDepth(const at::Tensor& kpts_in, const at::Tensor& depth1_in, const at::Tensor& depth2_in,
                                  const at::Tensor& T_in, const at::Tensor& K1_in, const at::Tensor& K2_in,
                                  double threshold) {
  CheckShape(kpts_in, "keypoints", {0, 2}, -1);
  const int64_t B = kpts_in.size(0);
  CheckShape(depth1_in, "depth1", {0, 0}, B);
  CheckShape(depth2_in, "depth2", {0, 0}, B);
  CheckShape(K1_in, "K1", {3, 3}, B);
  CheckShape(K2_in, "K2", {3, 3}, B);
  CheckShape(T_in, "T_1to2", {0, 4}, B);
  if (T_in.size(1) != 3 && T_in.size(1) != 4)
    throw std::invalid_argument("ComputeGtWarp: T_1to2 must be (B, 4, 4) or (B, 3, 4), got " +
                                models::ShapeString(T_in.sizes()));
  if (!(threshold > 0)) throw std::invalid_argument("ComputeGtWarp: relative_depth_error_threshold must be > 0");
  at::ScalarType dt = kpts_in.scalar_type();
  for (const at::Tensor* t : {&depth1_in, &depth2_in, &T_in, &K1_in, &K2_in})
    dt = at::promote_types(dt, t->scalar_type());
  const auto opt = kpts_in.options().dtype(dt);
  const at::Tensor x1 = kpts_in.to(opt), depth1 = depth1_in.to(opt), depth2 = depth2_in.to(opt);
  const at::Tensor T = T_in.to(opt), K1 = K1_in.to(opt), K2 = K2_in.to(opt);
  const int64_t h1 = depth1.size(1), w1 = depth1.size(2), h2 = depth2.size(1), w2 = depth2.size(2);

  const at::Tensor z1 = SampleMap(depth1, x1);  // (B, L)
  const at::Tensor px = at::stack({w1 * (x1.select(-1, 0) + 1) / 2, h1 * (x1.select(-1, 1) + 1) / 2}, -1);
  const at::Tensor ph = at::cat({px, at::ones_like(px.narrow(-1, 0, 1))}, -1) * z1.unsqueeze(-1);  // (B, L, 3)
  const at::Tensor cam1 = at::matmul(at::inverse(K1), ph.transpose(1, 2));                         // (B, 3, L)
  const at::Tensor cam2 = at::matmul(T.narrow(1, 0, 3).narrow(2, 0, 3), cam1) + T.narrow(1, 0, 3).narrow(2, 3, 1);
  const at::Tensor z_computed = cam2.select(1, 2);
  const at::Tensor proj = at::matmul(K2, cam2).transpose(1, 2);                  // (B, L, 3)
  const at::Tensor p2 = proj.narrow(-1, 0, 2) / (proj.narrow(-1, 2, 1) + 1e-4);  // official +1e-4
  const at::Tensor u = p2.select(-1, 0), v = p2.select(-1, 1);
  const at::Tensor covisible = (u > 0) * (u < w2 - 1) * (v > 0) * (v < h2 - 1);
  const at::Tensor x2 = at::stack({2 * u / w2 - 1, 2 * v / h2 - 1}, -1);
  const at::Tensor z2 = SampleMap(depth2, x2);
  const at::Tensor rel = ((z2 - z_computed) / z2).abs();
  return {x2, (z1 != 0) * covisible * (rel < threshold)};
}

GtWarp ComputeGtWarp(const at::Tensor& depth1_in, const at::Tensor& depth2_in, const at::Tensor& T_in,
                     const at::Tensor& K1_in, const at::Tensor& K2_in, const GtWarpOptions& o) {
  o.Check();
  CheckShape(depth1_in, "depth1", {0, 0}, -1);
  const int64_t B = depth1_in.size(0);
  const int64_t H = o.height > 0 ? o.height : depth1_in.size(1);
  const int64_t W = o.width > 0 ? o.width : depth1_in.size(2);
  if ((o.height > 0) != (o.width > 0) || H < 1 || W < 1)
    throw std::invalid_argument("ComputeGtWarp: give both height and width (or neither)");

  at::NoGradGuard no_grad;
  // The grid is made in float32 (as torch.linspace in the official code) and widened.
  const at::Tensor x1 = feature::PixelCentreGrid(B, H, W, depth1_in.options().dtype(at::kFloat)).to(at::kDouble);
  const KeypointWarp kw = WarpKeypointsByDepth(x1, depth1_in.to(at::kDouble), depth2_in, T_in, K1_in, K2_in,
                                               o.relative_depth_error_threshold);
  GtWarp g;
  g.warp = at::cat({x1.reshape({B, H, W, 2}), kw.warped.reshape({B, H, W, 2})}, -1);
  g.valid = kw.valid.to(at::kFloat).reshape({B, H, W});
  return g;
}

KeypointWarp WarpKeypointsByHomography(const at::Tensor& kpts, const at::Tensor& H) {
  CheckShape(kpts, "keypoints", {0, 2}, -1);
  CheckShape(H, "homography", {3, 3}, kpts.size(0));
  const at::ScalarType dt = at::promote_types(kpts.scalar_type(), H.scalar_type());
  const at::Tensor x = kpts.to(dt), Hm = H.to(kpts.options().dtype(dt));
  const at::Tensor xh = at::cat({x, at::ones_like(x.narrow(-1, 0, 1))}, -1);  // (B, L, 3)
  const at::Tensor yh = at::matmul(Hm, xh.transpose(1, 2)).transpose(1, 2);
  const at::Tensor w = yh.narrow(-1, 2, 1);
  const at::Tensor y = yh.narrow(-1, 0, 2) / (w + 1e-12);  // official from_homogeneous eps
  const at::Tensor inside = (y.abs() < 1).all(-1) * (w.squeeze(-1) > 0);
  return {y, inside};
}

GtWarp ComputeHomographyWarp(const at::Tensor& H, int64_t height, int64_t width) {
  if (!H.defined() || H.dim() != 3 || H.size(1) != 3 || H.size(2) != 3)
    throw std::invalid_argument("ComputeHomographyWarp: H must be (B, 3, 3), got " +
                                (H.defined() ? models::ShapeString(H.sizes()) : std::string("undefined")));
  if (height < 1 || width < 1) throw std::invalid_argument("ComputeHomographyWarp: height and width must be >= 1");
  at::NoGradGuard no_grad;
  const int64_t B = H.size(0);
  const at::Tensor x1 = feature::PixelCentreGrid(B, height, width, H.options().dtype(at::kFloat)).to(at::kDouble);
  const KeypointWarp kw = WarpKeypointsByHomography(x1, H.to(at::kDouble));
  GtWarp g;
  g.warp = at::cat({x1.reshape({B, height, width, 2}), kw.warped.reshape({B, height, width, 2})}, -1);
  g.valid = kw.valid.to(at::kFloat).reshape({B, height, width});
  return g;
}

}  // namespace dedode::train
