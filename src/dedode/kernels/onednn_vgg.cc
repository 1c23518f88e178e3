#include "dedode/kernels/onednn_vgg.h"

#include "dedode/build_config.h"
#include "dedode/util/allocator.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <cstring>
#include <map>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <tuple>
#include <unordered_map>
#include <utility>

#if DEDODE_HAVE_ONEDNN
#include <oneapi/dnnl/dnnl.hpp>
#endif

namespace dedode::kernels {

void OneDnnVggOptions::Check() const {
  if (feature_dtype != at::kFloat && feature_dtype != at::kBFloat16)
    throw std::invalid_argument("OneDnnVggOptions: feature_dtype must be float32 or bfloat16");
}

#if !DEDODE_HAVE_ONEDNN

bool OneDnnAvailable() { return false; }
bool OneDnnHasWinograd() { return false; }
void ReleaseOneDnnScratch() {}
double internal::WinogradWeightTransformError(int64_t, int64_t, int64_t) { return -1; }
struct OneDnnVgg::Impl {};
namespace {
[[noreturn]] void NoOneDnn() {
  throw std::runtime_error(
      "OneDnnVgg: dedode was built without oneDNN (install libdnnl-dev and configure with -DDEDODE_WITH_ONEDNN=ON)");
}
}  // namespace
OneDnnVgg::OneDnnVgg(std::vector<OneDnnVggLayer>, const OneDnnVggOptions&) { NoOneDnn(); }
std::vector<at::Tensor> OneDnnVgg::Run(const at::Tensor&) const { NoOneDnn(); }
std::string OneDnnVgg::Plan(int64_t, int64_t, int64_t) const { NoOneDnn(); }

#else

namespace {

using dnnl::memory;
using Tag = memory::format_tag;
using Dt = memory::data_type;

dnnl::engine& Engine() {
  static dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  return engine;
}

// 3x3, stride 1, zero padding 1, fused ReLU; layouts left to oneDNN ("any") so Winograd can
// pick its blocked formats. Throws dnnl::error where the algorithm has no implementation.
dnnl::convolution_forward::primitive_desc ConvPd(int64_t b, int64_t ci, int64_t co, int64_t h, int64_t w,
                                                 bool winograd) {
  dnnl::post_ops ops;
  ops.append_eltwise(1.f, dnnl::algorithm::eltwise_relu, 0.f, 0.f);
  dnnl::primitive_attr attr;
  attr.set_post_ops(ops);
  attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
  const dnnl::convolution_forward::desc d(
      dnnl::prop_kind::forward_inference,
      winograd ? dnnl::algorithm::convolution_winograd : dnnl::algorithm::convolution_direct,
      memory::desc({b, ci, h, w}, Dt::f32, Tag::any), memory::desc({co, ci, 3, 3}, Dt::f32, Tag::any),
      memory::desc({co}, Dt::f32, Tag::x), memory::desc({b, co, h, w}, Dt::f32, Tag::any), {1, 1}, {1, 1}, {1, 1});
  return dnnl::convolution_forward::primitive_desc(d, attr, Engine());
}

// Winograd where asked for and implemented for the shape, else direct.
std::pair<dnnl::convolution_forward::primitive_desc, bool> ChooseConv(int64_t b, int64_t ci, int64_t co, int64_t h,
                                                                      int64_t w, bool winograd) {
  if (winograd) {
    try {
      return {ConvPd(b, ci, co, h, w, true), true};
    } catch (const dnnl::error&) {  // no Winograd kernel for this shape: direct (Plan() reports it)
    }
  }
  return {ConvPd(b, ci, co, h, w, false), false};
}

at::Tensor Buffer(const memory::desc& md) { return at::empty({int64_t(md.get_size())}, at::kByte); }

// oneDNN's own reorder of OIHW fp32 weights into the layout md (into dst, md.get_size() bytes).
void OneDnnReorderWeights(const at::Tensor& oihw, const memory::desc& md, const at::Tensor& dst, dnnl::stream& stream) {
  memory user(memory::desc({oihw.size(0), oihw.size(1), 3, 3}, Dt::f32, Tag::oihw), Engine(), oihw.data_ptr());
  memory out(md, Engine(), dst.data_ptr());
  dnnl::reorder(user, out).execute(stream, user, out);
  stream.wait();
}

// Winograd F(4x4, 3x3) weights, U = G g G^T per (output, input) channel pair, written
// straight into the blocked layout oneDNN's avx512 Winograd convolution reads
// (dnnl_wino_wei_OBaaIBOIio, its parameters from the memory descriptor). oneDNN's own
// reorder does the same on one thread with strided reads and two full-size passes: 180 ms
// for each 512 x 512 layer, 1.3 s of the first detect + describe of detector L and
// descriptor B (DNNL_VERBOSE=2). Returns false for any other layout (the caller then
// uses oneDNN's reorder). The G rows are the ones that kernel's input and output
// transforms are paired with (its interpolation points with their scaling folded in);
// test OneDnnVgg.OwnWinogradWeightTransformEqualsOneDnns compares with oneDNN's reorder.
bool WinogradWeightsOBaaIBOIio(const at::Tensor& oihw, const memory::desc& md, at::Tensor& out) {
  const dnnl_memory_desc_t& d = md.data;
  if (d.format_kind != dnnl_format_kind_wino || d.data_type != dnnl_f32) return false;
  const dnnl_wino_desc_t& wd = d.format_desc.wino_desc;
  if (wd.wino_format != dnnl_wino_wei_OBaaIBOIio || wd.r != 3 || wd.alpha != 6) return false;
  const int64_t oc = wd.oc, ic = wd.ic, ocb = wd.oc_block, icb = wd.ic_block, oc2 = wd.oc2_block, ic2 = wd.ic2_block;
  if (ocb <= 0 || icb <= 0 || oc2 <= 0 || ic2 <= 0 || oc % (ocb * oc2) != 0 || ic % (icb * ic2) != 0) return false;
  const int64_t real_oc = oihw.size(0), real_ic = oihw.size(1);
  if (real_oc > oc || real_ic > ic) return false;
  if (size_t(out.numel()) < size_t(36 * oc * ic) * sizeof(float)) return false;  // the layout's extent
  static const float G[6][3] = {{1.13777777777778f, 0.f, 0.f},
                                {-0.688403361344538f, -0.430252100840336f, -0.26890756302521f},
                                {-0.688403361344538f, 0.430252100840336f, -0.26890756302521f},
                                {0.119514472455649f, 0.179271708683473f, 0.26890756302521f},
                                {0.119514472455649f, -0.179271708683473f, 0.26890756302521f},
                                {0.f, 0.f, 1.f}};
  float* dst = reinterpret_cast<float*>(out.data_ptr());
  const size_t extent = size_t(36 * oc * ic);
  if (size_t(out.numel()) > extent * sizeof(float))  // any tail of the buffer past the layout's extent
    std::memset(dst + extent, 0, size_t(out.numel()) - extent * sizeof(float));
  const at::Tensor w = oihw.contiguous();
  const float* src = w.data_ptr<float>();
  const int64_t ic_chunks = ic / (icb * ic2);
  // One task per (ocb output channels) x (icb input channels) block: for each of the 36
  // (u_h, u_w) it owns one contiguous run of icb * ocb floats of the layout, written once and
  // in order (padded channels as zeros), so every destination line is filled by one thread.
  const int64_t p_blocks = oc / ocb, q_blocks = ic / icb;
  at::parallel_for(0, p_blocks * q_blocks, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> u(size_t(36 * icb * ocb));  // u[k][i][o], k = u_h * 6 + u_w
    for (int64_t task = begin; task < end; ++task) {
      const int64_t pb = task / q_blocks, qb = task % q_blocks;
      for (int64_t o = 0; o < ocb; ++o)
        for (int64_t i = 0; i < icb; ++i) {
          const int64_t p = pb * ocb + o, q = qb * icb + i;
          float* uk = u.data() + i * ocb + o;  // stride icb * ocb over k
          if (p >= real_oc || q >= real_ic) {
            for (int k = 0; k < 36; ++k) uk[k * icb * ocb] = 0.f;
            continue;
          }
          const float* g = src + (p * real_ic + q) * 9;
          float t[3][6];  // t[row][j] = sum_x g[row][x] G[j][x]
          for (int r = 0; r < 3; ++r)
            for (int j = 0; j < 6; ++j) t[r][j] = g[r * 3] * G[j][0] + g[r * 3 + 1] * G[j][1] + g[r * 3 + 2] * G[j][2];
          for (int uh = 0; uh < 6; ++uh)
            for (int uw = 0; uw < 6; ++uw)
              uk[(uh * 6 + uw) * icb * ocb] = G[uh][0] * t[0][uw] + G[uh][1] * t[1][uw] + G[uh][2] * t[2][uw];
        }
      const int64_t occ = pb / oc2, ob = pb % oc2, icc = qb / ic2, ib = qb % ic2;
      for (int64_t k = 0; k < 36; ++k) {
        const int64_t base = ((((occ * 36 + k) * ic_chunks + icc) * oc2 + ob) * ic2 + ib) * icb * ocb;
        std::memcpy(dst + base, u.data() + k * icb * ocb, size_t(icb * ocb) * sizeof(float));
      }
    }
  });
  return true;
}

struct LayerPlan {
  dnnl::convolution_forward conv;
  memory::desc src_md, dst_md;
  bool reorder_src = false;  // previous output's layout differs from what this conv reads
  dnnl::reorder src_reorder;
  at::Tensor weights;  // reordered into the conv's weight layout (raw bytes)
  memory::desc weights_md;
  bool winograd = false;
  std::string impl;
  int64_t out_channels = 0, height = 0, width = 0;
  // Feature map: dst -> NHWC tensor of the feature dtype.
  dnnl::reorder feature_reorder;
  memory::desc feature_md;
  // Max-pool after this layer.
  bool pool = false;
  dnnl::pooling_forward pooling;
  memory::desc pool_dst_md;
};

struct ShapePlan {
  memory::desc input_md;  // NCHW float32, as the caller's contiguous tensor
  std::vector<LayerPlan> layers;
  size_t scratch_bytes = 0;
};

memory Mem(const memory::desc& md, const at::Tensor& t) { return memory(md, Engine(), t.data_ptr()); }

// The scratchpad (Winograd's is up to ~360 MiB at 784x784). With the caching allocator
// (util/allocator.h) each Run takes it from the cache and gives it back when it ends, so
// the decoder that runs next reuses those pages. Keeping it for the next encoder run held
// it idle through the decoder: the first detect + describe of a process mapped 1662
// instead of 1394 MiB (peak RSS 1892 vs 1627 MiB, `dedode bench`, 784x784), and first
// touch is most of what a cold `dedode match` spends over a warm one. Without the caching
// allocator (DEDODE_DEFAULT_MALLOC=1, sanitizers) a block that size goes back to the kernel
// when freed, and faulting it in again made the 392x392 layers 7x slower (measured), so
// there one scratchpad is shared by every chain of the process and kept between runs; a
// Run that finds it in use by another thread takes a buffer of its own.
struct ScratchArena {
  std::mutex mutex;
  at::Tensor buffer;
};
ScratchArena& Arena() {
  static ScratchArena arena;
  return arena;
}

}  // namespace

void ReleaseOneDnnScratch() {
  std::lock_guard<std::mutex> lock(Arena().mutex);
  Arena().buffer = at::Tensor();
}

bool OneDnnAvailable() { return true; }

double internal::WinogradWeightTransformError(int64_t out_channels, int64_t in_channels, int64_t side) {
  dnnl::convolution_forward::primitive_desc pd;
  try {
    pd = ConvPd(1, in_channels, out_channels, side, side, true);
  } catch (const dnnl::error&) {
    return -1;
  }
  const memory::desc md = pd.weights_desc();
  const at::Tensor w = at::randn({out_channels, in_channels, 3, 3});
  at::Tensor ours = Buffer(md), theirs = Buffer(md);
  if (!WinogradWeightsOBaaIBOIio(w, md, ours)) return -2;
  dnnl::stream stream(Engine());
  OneDnnReorderWeights(w, md, theirs, stream);
  const int64_t n = int64_t(md.get_size() / sizeof(float));
  const at::Tensor a = ours.view(at::kFloat).narrow(0, 0, n), b = theirs.view(at::kFloat).narrow(0, 0, n);
  return (a - b).abs().max().item<double>() / std::max(1e-30, b.abs().max().item<double>());
}

bool OneDnnHasWinograd() {
  static const bool has = [] {
    try {
      ConvPd(1, 64, 64, 32, 32, true);
      return true;
    } catch (const dnnl::error&) {
      return false;
    }
  }();
  return has;
}

struct OneDnnVgg::Impl {
  std::vector<OneDnnVggLayer> layers;
  OneDnnVggOptions options;
  mutable std::mutex mutex;  // guards plans, last_use, weights and tick
  struct Cached {
    std::shared_ptr<const ShapePlan> plan;
    uint64_t last_use = 0;
  };
  mutable std::map<std::tuple<int64_t, int64_t, int64_t>, Cached> plans;
  // Reordered weights per layer, shared by the plans whose weight layout is the same (the
  // Winograd-transformed weights are 4x the fp32 size: ~170 MB for the VGG19 encoder).
  mutable std::vector<std::vector<std::pair<memory::desc, at::Tensor> > > weights;
  mutable uint64_t tick = 0;
  static constexpr size_t kMaxPlans = 4;  // input shapes kept (least recently used dropped)

  // Spatial size at each layer for an H x W input; refuses inputs its max-pools cannot take.
  std::vector<std::pair<int64_t, int64_t> > LayerSizes(int64_t h, int64_t w) const {
    std::vector<std::pair<int64_t, int64_t> > sizes;
    for (size_t i = 0; i < layers.size(); ++i) {
      sizes.emplace_back(h, w);
      if (layers[i].feature && i + 1 < layers.size()) {
        if (h < 2 || w < 2)
          throw std::invalid_argument("OneDnnVgg: input too small for its max-pools (" + std::to_string(h) + "x" +
                                      std::to_string(w) + " before the pool after layer " + std::to_string(i) + ")");
        h /= 2;  // floor, as at::max_pool2d
        w /= 2;
      }
    }
    return sizes;
  }

  std::shared_ptr<const ShapePlan> Get(int64_t b, int64_t h, int64_t w) const {
    std::lock_guard<std::mutex> lock(mutex);
    const auto key = std::make_tuple(b, h, w);
    auto it = plans.find(key);
    if (it != plans.end()) {
      it->second.last_use = ++tick;
      return it->second.plan;
    }
    std::shared_ptr<const ShapePlan> plan;
    try {
      plan = Build(b, h, w);
    } catch (const dnnl::error& e) {
      throw std::runtime_error("OneDnnVgg: oneDNN could not set up the encoder for a " + std::to_string(b) + "x" +
                               std::to_string(layers[0].weight.size(1)) + "x" + std::to_string(h) + "x" +
                               std::to_string(w) + " input: " + e.what());
    }
    if (plans.size() >= kMaxPlans) {  // runs in flight keep their plan alive through their shared_ptr
      auto oldest = plans.begin();
      for (auto j = plans.begin(); j != plans.end(); ++j)
        if (j->second.last_use < oldest->second.last_use) oldest = j;
      plans.erase(oldest);
    }
    plans[key] = {plan, ++tick};
    return plan;
  }

  // The weights of layer i in layout md: reused when an earlier plan has that layout.
  at::Tensor Weights(size_t i, const memory::desc& md, dnnl::stream& stream) const {
    for (const auto& [m, t] : weights[i])
      if (m == md) return t;
    const OneDnnVggLayer& L = layers[i];
    at::Tensor t = Buffer(md);
    if (!WinogradWeightsOBaaIBOIio(L.weight, md, t))
      OneDnnReorderWeights(L.weight, md, t, stream);  // any other layout: oneDNN's reorder
    if (weights[i].size() >= kMaxPlans) weights[i].erase(weights[i].begin());
    weights[i].emplace_back(md, t);
    return t;
  }

  std::shared_ptr<const ShapePlan> Build(int64_t b, int64_t h0, int64_t w0) const {
    const auto sizes = LayerSizes(h0, w0);
    auto plan = std::make_shared<ShapePlan>();
    plan->input_md = memory::desc({b, layers[0].weight.size(1), h0, w0}, Dt::f32, Tag::nchw);
    memory::desc cur = plan->input_md;
    dnnl::stream stream(Engine());
    // Reorders and pooling use the caller's scratchpad too: with oneDNN's OpenMP runtime a
    // library-managed scratchpad ties a primitive to the thread that created it.
    dnnl::primitive_attr attr;
    attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
    auto need = [&](const memory::desc& scratch) {
      plan->scratch_bytes = std::max(plan->scratch_bytes, scratch.get_size());
    };
    for (size_t i = 0; i < layers.size(); ++i) {
      const OneDnnVggLayer& L = layers[i];
      const int64_t ci = L.weight.size(1), co = L.weight.size(0);
      const auto [h, w] = sizes[i];
      LayerPlan p;
      p.out_channels = co;
      p.height = h;
      p.width = w;
      dnnl::convolution_forward::primitive_desc pd;
      std::tie(pd, p.winograd) = ChooseConv(b, ci, co, h, w, options.winograd);
      p.impl = pd.impl_info_str();
      p.conv = dnnl::convolution_forward(pd);
      p.src_md = pd.src_desc();
      p.dst_md = pd.dst_desc();
      need(pd.scratchpad_desc());
      p.reorder_src = p.src_md != cur;
      if (p.reorder_src) {
        const dnnl::reorder::primitive_desc rpd(Engine(), cur, Engine(), p.src_md, attr);
        need(rpd.scratchpad_desc());
        p.src_reorder = dnnl::reorder(rpd);
      }
      p.weights_md = pd.weights_desc();
      p.weights = Weights(i, p.weights_md, stream);
      if (L.feature) {
        p.feature_md =
            memory::desc({b, co, h, w}, options.feature_dtype == at::kBFloat16 ? Dt::bf16 : Dt::f32, Tag::nhwc);
        const dnnl::reorder::primitive_desc rpd(Engine(), p.dst_md, Engine(), p.feature_md, attr);
        need(rpd.scratchpad_desc());
        p.feature_reorder = dnnl::reorder(rpd);
      }
      cur = p.dst_md;
      if (L.feature && i + 1 < layers.size()) {
        const dnnl::pooling_forward::desc d(dnnl::prop_kind::forward_inference, dnnl::algorithm::pooling_max, cur,
                                            memory::desc({b, co, h / 2, w / 2}, Dt::f32, Tag::any), {2, 2}, {2, 2},
                                            {0, 0}, {0, 0});
        const dnnl::pooling_forward::primitive_desc ppd(d, attr, Engine());
        need(ppd.scratchpad_desc());
        p.pool = true;
        p.pooling = dnnl::pooling_forward(ppd);
        p.pool_dst_md = ppd.dst_desc();
        cur = p.pool_dst_md;
      }
      plan->layers.push_back(std::move(p));
    }
    return plan;
  }
};

OneDnnVgg::OneDnnVgg(std::vector<OneDnnVggLayer> layers, const OneDnnVggOptions& options) {
  options.Check();
  if (layers.empty()) throw std::invalid_argument("OneDnnVgg: no layers");
  if (options.feature_dtype != at::kFloat && options.feature_dtype != at::kBFloat16)
    throw std::invalid_argument(std::string("OneDnnVgg: feature dtype must be float32 or bfloat16, got ") +
                                c10::toString(options.feature_dtype));
  int64_t in = layers[0].weight.defined() ? layers[0].weight.size(1) : 0;
  for (size_t i = 0; i < layers.size(); ++i) {
    OneDnnVggLayer& L = layers[i];
    const std::string where = "OneDnnVgg: layer " + std::to_string(i);
    if (!L.weight.defined() || L.weight.dim() != 4 || L.weight.size(2) != 3 || L.weight.size(3) != 3)
      throw std::invalid_argument(where + ": weight must be (O, I, 3, 3)");
    if (L.weight.size(1) != in)
      throw std::invalid_argument(where + ": expects " + std::to_string(L.weight.size(1)) +
                                  " input channels, the layer before gives " + std::to_string(in));
    if (!L.bias.defined() || L.bias.dim() != 1 || L.bias.size(0) != L.weight.size(0))
      throw std::invalid_argument(where + ": bias must be (" + std::to_string(L.weight.size(0)) + ",)");
    if (!L.weight.device().is_cpu() || !L.bias.device().is_cpu())
      throw std::invalid_argument(where + ": weights must be on the CPU");
    L.weight = L.weight.to(at::kFloat).contiguous();
    L.bias = L.bias.to(at::kFloat).contiguous();
    in = L.weight.size(0);
  }
  auto impl = std::make_shared<Impl>();
  impl->layers = std::move(layers);
  impl->options = options;
  impl->weights.resize(impl->layers.size());
  impl_ = std::move(impl);
}

std::vector<at::Tensor> OneDnnVgg::Run(const at::Tensor& images) const {
  if (!impl_) throw std::logic_error("OneDnnVgg: empty chain");
  const int64_t ci = impl_->layers[0].weight.size(1);
  if (images.dim() != 4 || images.size(0) < 1 || images.size(1) != ci || images.size(2) < 1 || images.size(3) < 1)
    throw std::invalid_argument("OneDnnVgg: images must be (B >= 1, " + std::to_string(ci) + ", H, W), got " +
                                c10::str(images.sizes()));
  if (!images.device().is_cpu() || images.scalar_type() != at::kFloat)
    throw std::invalid_argument("OneDnnVgg: images must be float32 on the CPU, got " +
                                std::string(c10::toString(images.scalar_type())) + " on " + images.device().str());
  impl_->LayerSizes(images.size(2), images.size(3));  // refuses inputs too small before building anything
  const at::Tensor x = images.contiguous();
  auto plan = impl_->Get(x.size(0), x.size(2), x.size(3));
  const int64_t scratch_bytes = int64_t(std::max<size_t>(plan->scratch_bytes, 1));
  std::unique_lock<std::mutex> arena_lock(Arena().mutex, std::defer_lock);
  if (!util::CachingAllocatorInstalled()) arena_lock.try_lock();
  at::Tensor scratch;
  if (arena_lock.owns_lock()) {
    if (!Arena().buffer.defined() || Arena().buffer.numel() < scratch_bytes) {
      Arena().buffer = at::Tensor();  // free the smaller one first
      Arena().buffer = at::empty({scratch_bytes}, at::kByte);
    }
    scratch = Arena().buffer;
  } else {
    scratch = at::empty({scratch_bytes}, at::kByte);  // freed (back to the cache) when Run returns
  }
  const memory scratch_mem(memory::desc({scratch_bytes}, Dt::u8, Tag::x), Engine(), scratch.data_ptr());
  std::vector<at::Tensor> features;
  const int64_t b = x.size(0);
  try {
    dnnl::stream stream(Engine());
    // Each step waits for its primitive before the buffer it read is released.
    auto run = [&](const dnnl::primitive& prim, std::unordered_map<int, memory> args) {
      args.emplace(DNNL_ARG_SCRATCHPAD, scratch_mem);
      prim.execute(stream, args);
      stream.wait();
    };
    at::Tensor cur_buf = x;
    memory cur = Mem(plan->input_md, x);
    // Runs a primitive reading `cur` into a new buffer of layout md, which becomes `cur`.
    auto advance = [&](const dnnl::primitive& prim, const memory::desc& md, int in_arg, int out_arg,
                       std::unordered_map<int, memory> args = {}) {
      at::Tensor buf = Buffer(md);
      memory m = Mem(md, buf);
      args.emplace(in_arg, cur);
      args.emplace(out_arg, m);
      run(prim, std::move(args));
      cur_buf = buf;
      cur = m;
    };
    for (size_t i = 0; i < plan->layers.size(); ++i) {
      const LayerPlan& p = plan->layers[i];
      if (p.reorder_src) advance(p.src_reorder, p.src_md, DNNL_ARG_FROM, DNNL_ARG_TO);
      const at::Tensor& bias = impl_->layers[i].bias;
      advance(p.conv, p.dst_md, DNNL_ARG_SRC, DNNL_ARG_DST,
              {{DNNL_ARG_WEIGHTS, Mem(p.weights_md, p.weights)},
               {DNNL_ARG_BIAS, memory(memory::desc({p.out_channels}, Dt::f32, Tag::x), Engine(), bias.data_ptr())}});
      if (impl_->layers[i].feature) {
        at::Tensor f = at::empty(
            {b, p.out_channels, p.height, p.width},
            at::TensorOptions().dtype(impl_->options.feature_dtype).memory_format(at::MemoryFormat::ChannelsLast));
        run(p.feature_reorder, {{DNNL_ARG_FROM, cur}, {DNNL_ARG_TO, Mem(p.feature_md, f)}});
        features.push_back(std::move(f));
      }
      if (p.pool) advance(p.pooling, p.pool_dst_md, DNNL_ARG_SRC, DNNL_ARG_DST);
    }
  } catch (const dnnl::error& e) {
    throw std::runtime_error(std::string("OneDnnVgg: oneDNN failed while running the encoder: ") + e.what());
  }
  return features;
}

std::string OneDnnVgg::Plan(int64_t batch, int64_t height, int64_t width) const {
  if (!impl_) throw std::logic_error("OneDnnVgg: empty chain");
  // Primitive descriptors only (no weights are reordered, nothing is cached).
  const auto sizes = impl_->LayerSizes(height, width);
  struct Entry {
    bool winograd;
    std::string impl;
  };
  std::vector<Entry> entries;
  size_t scratch = 0;
  try {
    for (size_t i = 0; i < impl_->layers.size(); ++i) {
      const OneDnnVggLayer& L = impl_->layers[i];
      auto [pd, winograd] = ChooseConv(batch, L.weight.size(1), L.weight.size(0), sizes[i].first, sizes[i].second,
                                       impl_->options.winograd);
      entries.push_back({winograd, pd.impl_info_str()});
      scratch = std::max(scratch, pd.scratchpad_desc().get_size());
    }
  } catch (const dnnl::error& e) {
    throw std::runtime_error(std::string("OneDnnVgg::Plan: ") + e.what());
  }
  // Runs of consecutive layers with the same algorithm and implementation: "conv 0-11 winograd (...)".
  std::ostringstream s;
  for (size_t i = 0; i < entries.size();) {
    size_t j = i;
    while (j + 1 < entries.size() && entries[j + 1].winograd == entries[i].winograd &&
           entries[j + 1].impl == entries[i].impl)
      ++j;
    if (i) s << ", ";
    s << "conv " << i;
    if (j > i) s << "-" << j;
    s << " " << (entries[i].winograd ? "winograd" : "direct") << " (" << entries[i].impl << ")";
    i = j + 1;
  }
  s << "; conv scratch " << scratch / (1 << 20) << " MiB";
  return s.str();
}

#endif  // DEDODE_HAVE_ONEDNN

}  // namespace dedode::kernels
