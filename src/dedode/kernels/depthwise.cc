#include "dedode/kernels/depthwise.h"

#include "dedode/kernels/cpu_features.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/util/BFloat16.h>

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <vector>

#if defined(__GNUC__) && defined(__x86_64__)
#include <immintrin.h>
// GCC 12 reports its own AVX-512 intrinsics' undefined-mask temporaries as maybe uninitialised.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

namespace dedode::kernels {
namespace {

constexpr int kLanes = 16;  // channels per slice (one AVX-512 register of floats)

inline float Load(const float* p) { return *p; }
inline void Store(float* p, float v) { *p = v; }
// bfloat16 as raw bits (branch-free, so the loops vectorise): widen by a 16-bit shift,
// narrow with round-to-nearest-even (NaNs stay NaN except signalling ones, which are
// not produced by convolutions of finite data).
inline float Load(const uint16_t* p) {
  const uint32_t u = uint32_t(*p) << 16;
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}
inline void Store(uint16_t* p, float v) {
  uint32_t u;
  std::memcpy(&u, &v, 4);
  u += 0x7FFFu + ((u >> 16) & 1u);
  *p = uint16_t(u >> 16);
}

// Interior pixels of one row of one full 16-channel slice: every tap is inside the image,
// all loop bounds are compile-time constants, so the 16 lanes become one vector register.
template <typename T, int K>
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
__attribute__((target_clones("avx512f", "avx2", "default")))
#endif
void InteriorRow(const T* __restrict in, T* __restrict out, const float* __restrict w, const float* __restrict b,
                 int W, int C, int y, int xbegin, int xend, bool relu) {
  constexpr int R = K / 2;
  for (int x = xbegin; x < xend; ++x) {
    float acc[kLanes];
    for (int l = 0; l < kLanes; ++l) acc[l] = b[l];
    for (int dy = 0; dy < K; ++dy) {
      const T* row = in + (size_t(y + dy - R) * W + (x - R)) * C;
      for (int dx = 0; dx < K; ++dx) {
        const T* p = row + size_t(dx) * C;
        const float* wk = w + (dy * K + dx) * kLanes;
        for (int l = 0; l < kLanes; ++l) acc[l] += Load(p + l) * wk[l];
      }
    }
    T* o = out + (size_t(y) * W + x) * C;
    for (int l = 0; l < kLanes; ++l) Store(o + l, relu ? (acc[l] > 0 ? acc[l] : 0.f) : acc[l]);
  }
}

#if defined(__GNUC__) && defined(__x86_64__)
#define DEDODE_DEPTHWISE_AVX512 1
// AVX-512 interior row, register-blocked: 8 adjacent output pixels of one 16-channel
// slice accumulate at once, so each input vector loaded for a kernel row serves up to k
// outputs (12 loads per 40 FMAs for k = 5 instead of 2 loads per FMA); the k weights of
// that kernel row stay in registers. 8 + k + 1 vector registers.
__attribute__((target("avx512f"))) inline __m512 LoadVec(const float* p) { return _mm512_loadu_ps(p); }
__attribute__((target("avx512f"))) inline __m512 LoadVec(const uint16_t* p) {
  const __m512i u = _mm512_cvtepu16_epi32(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)));
  return _mm512_castsi512_ps(_mm512_slli_epi32(u, 16));
}
__attribute__((target("avx512f"))) inline void StoreVec(float* p, __m512 v) { _mm512_storeu_ps(p, v); }
__attribute__((target("avx512f"))) inline void StoreVec(uint16_t* p, __m512 v) {
  // Round to nearest even, as Store(uint16_t*, float) above.
  const __m512i u = _mm512_castps_si512(v);
  const __m512i lsb = _mm512_and_si512(_mm512_srli_epi32(u, 16), _mm512_set1_epi32(1));
  const __m512i r = _mm512_srli_epi32(_mm512_add_epi32(_mm512_add_epi32(u, _mm512_set1_epi32(0x7FFF)), lsb), 16);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), _mm512_cvtepi32_epi16(r));
}

template <typename T, int K>
__attribute__((target("avx512f"))) void InteriorRowAvx512(const T* __restrict in, T* __restrict out,
                                                          const float* __restrict w, const float* __restrict b, int W,
                                                          int C, int y, int xbegin, int xend, bool relu) {
  constexpr int R = K / 2, XB = 8;
  const __m512 bias = _mm512_loadu_ps(b), zero = _mm512_setzero_ps();
  int x = xbegin;
  for (; x + XB <= xend; x += XB) {
    __m512 acc[XB];
#pragma GCC unroll 8
    for (int i = 0; i < XB; ++i) acc[i] = bias;
    for (int dy = 0; dy < K; ++dy) {
      const T* row = in + (size_t(y + dy - R) * W + (x - R)) * C;
      __m512 wk[K];
#pragma GCC unroll 7
      for (int dx = 0; dx < K; ++dx) wk[dx] = _mm512_loadu_ps(w + (dy * K + dx) * kLanes);
#pragma GCC unroll 16
      for (int j = 0; j < XB + K - 1; ++j) {  // input column x - R + j feeds outputs j - dx
        const __m512 v = LoadVec(row + size_t(j) * C);
#pragma GCC unroll 7
        for (int dx = 0; dx < K; ++dx) {
          const int i = j - dx;
          if (i >= 0 && i < XB) acc[i] = _mm512_fmadd_ps(v, wk[dx], acc[i]);
        }
      }
    }
    T* o = out + (size_t(y) * W + x) * C;
#pragma GCC unroll 8
    for (int i = 0; i < XB; ++i) StoreVec(o + size_t(i) * C, relu ? _mm512_max_ps(acc[i], zero) : acc[i]);
  }
  if (x < xend) InteriorRow<T, K>(in, out, w, b, W, C, y, x, xend, relu);
}

#endif

// Any pixel range of a row, any slice width (borders and the channel tail): bounds-checked.
template <typename T, int K>
void GenericRow(const T* in, T* out, const float* w, const float* b, int H, int W, int C, int y, int xbegin, int xend,
                int lanes, bool relu) {
  constexpr int R = K / 2;
  const int y0 = std::max(0, y - R), y1 = std::min(H - 1, y + R);
  for (int x = xbegin; x < xend; ++x) {
    float acc[kLanes];
    for (int l = 0; l < kLanes; ++l) acc[l] = b[l];
    const int x0 = std::max(0, x - R), x1 = std::min(W - 1, x + R);
    for (int yy = y0; yy <= y1; ++yy)
      for (int xx = x0; xx <= x1; ++xx) {
        const float* wk = w + ((yy - y + R) * K + (xx - x + R)) * kLanes;
        const T* p = in + (size_t(yy) * W + xx) * C;
        for (int l = 0; l < lanes; ++l) acc[l] += Load(p + l) * wk[l];
      }
    T* o = out + (size_t(y) * W + x) * C;
    for (int l = 0; l < lanes; ++l) Store(o + l, relu ? (acc[l] > 0 ? acc[l] : 0.f) : acc[l]);
  }
}

// One output row of one 16-channel slice. w: [k*k][16] weights of the slice, b: [16].
template <typename T, int K>
void RowSlice(const T* in, T* out, const float* w, const float* b, int H, int W, int C, int y, int c0, int lanes,
              bool relu) {
  constexpr int R = K / 2;
  const bool interior_row = y >= R && y < H - R && W > 2 * R;
  if (lanes == kLanes && interior_row) {
    GenericRow<T, K>(in + c0, out + c0, w, b, H, W, C, y, 0, R, lanes, relu);
#ifdef DEDODE_DEPTHWISE_AVX512
    if (CpuHasAvx512F())
      InteriorRowAvx512<T, K>(in + c0, out + c0, w, b, W, C, y, R, W - R, relu);
    else
#endif
      InteriorRow<T, K>(in + c0, out + c0, w, b, W, C, y, R, W - R, relu);
    GenericRow<T, K>(in + c0, out + c0, w, b, H, W, C, y, W - R, W, lanes, relu);
  } else {
    GenericRow<T, K>(in + c0, out + c0, w, b, H, W, C, y, 0, W, lanes, relu);
  }
}

template <typename T, int K>
void Run(const at::Tensor& x, at::Tensor& out, const std::vector<float>& w, const std::vector<float>& b, bool relu) {
  const int B = int(x.size(0)), C = int(x.size(1)), H = int(x.size(2)), W = int(x.size(3));
  const int slices = (C + kLanes - 1) / kLanes;
  const T* in = static_cast<const T*>(x.data_ptr());
  T* o = static_cast<T*>(out.data_ptr());
  // Work items: (image, row); each does every slice of its row (weights stay hot in L1).
  at::parallel_for(0, int64_t(B) * H, 1, [&](int64_t begin, int64_t end) {
    for (int64_t item = begin; item < end; ++item) {
      const int n = int(item / H), y = int(item % H);
      const T* img = in + size_t(n) * H * W * C;
      T* dst = o + size_t(n) * H * W * C;
      for (int s = 0; s < slices; ++s) {
        const int c0 = s * kLanes;
        RowSlice<T, K>(img, dst, &w[size_t(s) * K * K * kLanes], &b[size_t(s) * kLanes], H, W, C, y, c0,
                       std::min(kLanes, C - c0), relu);
      }
    }
  });
}

// bfloat16: each (row, slice) first widens the k input rows it needs into an fp32 scratch
// laid out [row][x][16], runs the fp32 row kernel on it, and narrows the result; the
// conversions then vectorise separately from the FMA loop.
template <int K>
void RunBf16(const at::Tensor& x, at::Tensor& out, const std::vector<float>& w, const std::vector<float>& b,
             bool relu) {
  constexpr int R = K / 2;
  const int B = int(x.size(0)), C = int(x.size(1)), H = int(x.size(2)), W = int(x.size(3));
  const int slices = (C + kLanes - 1) / kLanes;
  const uint16_t* in = static_cast<const uint16_t*>(x.data_ptr());
  uint16_t* o = static_cast<uint16_t*>(out.data_ptr());
  at::parallel_for(0, int64_t(B) * H, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> scratch(static_cast<size_t>(K * W * kLanes)), row(static_cast<size_t>(W * kLanes));
    for (int64_t item = begin; item < end; ++item) {
      const int n = int(item / H), y = int(item % H);
      const int y0 = std::max(0, y - R), y1 = std::min(H - 1, y + R);
      const uint16_t* img = in + size_t(n) * H * W * C;
      uint16_t* dst = o + (size_t(n) * H * W + size_t(y) * W) * C;
      for (int s = 0; s < slices; ++s) {
        const int c0 = s * kLanes, lanes = std::min(kLanes, C - c0);
        for (int yy = y0; yy <= y1; ++yy) {
          const uint16_t* src = img + size_t(yy) * W * C + c0;
          float* sp = &scratch[size_t(yy - y0) * W * kLanes];
          for (int xx = 0; xx < W; ++xx)
            for (int l = 0; l < kLanes; ++l) sp[xx * kLanes + l] = l < lanes ? Load(src + size_t(xx) * C + l) : 0.f;
        }
        // Row y of the scratch "image" (rows y0..y1, 16 channels) into `row`.
        RowSlice<float, K>(scratch.data(), row.data() - size_t(y - y0) * W * kLanes, &w[size_t(s) * K * K * kLanes],
                           &b[size_t(s) * kLanes], y1 - y0 + 1, W, kLanes, y - y0, 0, kLanes, relu);
        for (int xx = 0; xx < W; ++xx)
          for (int l = 0; l < lanes; ++l) Store(dst + size_t(xx) * C + c0 + l, row[size_t(xx) * kLanes + l]);
      }
    }
  });
}

}  // namespace

bool DepthwiseHasFastBf16() { return CpuHasAvx512F(); }

at::Tensor DepthwiseConvNhwc(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias, bool relu) {
  if (!x.defined() || x.dim() != 4 || !x.device().is_cpu())
    throw std::invalid_argument("DepthwiseConvNhwc: expected a 4-D CPU tensor");
  if (!x.is_contiguous(at::MemoryFormat::ChannelsLast))
    throw std::invalid_argument("DepthwiseConvNhwc: input must be channels-last");
  if (x.scalar_type() != at::kFloat && x.scalar_type() != at::kBFloat16)
    throw std::invalid_argument("DepthwiseConvNhwc: input must be float32 or bfloat16");
  const int64_t C = x.size(1);
  const int64_t k = weight.size(-1);
  if (weight.dim() != 4 || weight.size(0) != C || weight.size(1) != 1 || weight.size(2) != k || k % 2 == 0 || k > 7)
    throw std::invalid_argument("DepthwiseConvNhwc: weight must be (C, 1, k, k) with odd k <= 7");
  if (bias.numel() != C) throw std::invalid_argument("DepthwiseConvNhwc: bias must have C entries");
  // Re-pack weights as [slice][tap][16] (zero-padded channels) and bias as [slice][16].
  const int64_t slices = (C + kLanes - 1) / kLanes;
  std::vector<float> w(size_t(slices * k * k * kLanes), 0.f), b(size_t(slices * kLanes), 0.f);
  const at::Tensor wc = weight.to(at::kFloat).contiguous(), bc = bias.to(at::kFloat).contiguous();
  const float* wp = wc.data_ptr<float>();
  const float* bp = bc.data_ptr<float>();
  for (int64_t c = 0; c < C; ++c) {
    const int64_t s = c / kLanes, l = c % kLanes;
    b[size_t(s * kLanes + l)] = bp[c];
    for (int64_t t = 0; t < k * k; ++t) w[size_t((s * k * k + t) * kLanes + l)] = wp[c * k * k + t];
  }
  at::Tensor out = at::empty(x.sizes(), x.options().memory_format(at::MemoryFormat::ChannelsLast));
  const bool bf16 = x.scalar_type() == at::kBFloat16;
  // bfloat16 with AVX-512: converted in registers by the vector kernel; otherwise through
  // an fp32 scratch (RunBf16).
  const bool direct = !bf16 || CpuHasAvx512F();
  switch (k) {
    case 1:
      !direct ? RunBf16<1>(x, out, w, b, relu)
      : bf16  ? Run<uint16_t, 1>(x, out, w, b, relu)
              : Run<float, 1>(x, out, w, b, relu);
      break;
    case 3:
      !direct ? RunBf16<3>(x, out, w, b, relu)
      : bf16  ? Run<uint16_t, 3>(x, out, w, b, relu)
              : Run<float, 3>(x, out, w, b, relu);
      break;
    case 5:
      !direct ? RunBf16<5>(x, out, w, b, relu)
      : bf16  ? Run<uint16_t, 5>(x, out, w, b, relu)
              : Run<float, 5>(x, out, w, b, relu);
      break;
    case 7:
      !direct ? RunBf16<7>(x, out, w, b, relu)
      : bf16  ? Run<uint16_t, 7>(x, out, w, b, relu)
              : Run<float, 7>(x, out, w, b, relu);
      break;
  }
  return out;
}

}  // namespace dedode::kernels
