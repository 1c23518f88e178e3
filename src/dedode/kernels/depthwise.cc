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

// Layout of the work: one item is a tile of kTileH rows and `tile_w` columns with all
// channels, walked row by row. Each input row a row reads is copied once (widened to fp32,
// zero outside the image) into a ring of k packed rows laid out [row][slice][x][16], so the
// FMA loop reads contiguous 64-byte vectors of one 16-channel slice and has no border cases.
// Why packing: in NHWC the 16 channels of neighbouring pixels are C x 4 bytes apart
// (2 KB for C = 512), so a slice's k-row window fell into a few L1 sets (a 4 KB period) and
// was evicted before its k reuses. Why all slices at once: a row's pixels are then read
// front to back (the hardware prefetcher follows them); one slice at a time read 32 or 64
// bytes per pixel at a C-element stride, latency bound (fp32 1.1-1.6x slower, bf16 about
// the same: kernels/decoder_block_bench.cc, docs/BENCHMARKS.md).
// The tile width keeps the ring within kRingBytes (L2; each slice's k rows are read
// from it k times): wider tiles pack fewer halo columns; 384 KiB measured best of 64-768.
// Where a map gives fewer than two tiles per thread (coarse levels, many cores), the
// slices are split into groups, each an item of its own.
constexpr int kTileH = 32;
constexpr size_t kRingBytes = 384 * 1024;

// Copies pixels [xa, xb) of row yy (zero outside the image) of one slice into `dst`
// ([x][16], fp32).
template <typename T>
void PackRow(const T* img, float* dst, int H, int W, int C, int yy, int xa, int xb, int c0, int lanes) {
  const int n = xb - xa;
  if (yy < 0 || yy >= H) {
    std::memset(dst, 0, sizeof(float) * size_t(n) * kLanes);
    return;
  }
  for (int i = 0; i < n; ++i) {
    const int xx = xa + i;
    float* d = dst + size_t(i) * kLanes;
    if (xx < 0 || xx >= W) {
      for (int l = 0; l < kLanes; ++l) d[l] = 0.f;
      continue;
    }
    const T* p = img + (size_t(yy) * W + xx) * C + c0;
    if (lanes == kLanes) {
      for (int l = 0; l < kLanes; ++l) d[l] = Load(p + l);
    } else {
      for (int l = 0; l < kLanes; ++l) d[l] = l < lanes ? Load(p + l) : 0.f;
    }
  }
}

// One output row segment of npx pixels from k packed rows (rows[dy] points at the
// segment's first input column, i.e. output pixel 0 minus R): portable version, the 16
// lanes written as fixed-length loops for the auto-vectoriser. Not cloned under
// ThreadSanitizer: gcc instruments the clones' ifunc resolver, which the loader runs before
// the TSan runtime is initialised (SIGSEGV in ld.so before main).
template <typename T, int K>
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(__SANITIZE_THREAD__)
__attribute__((target_clones("avx2", "default")))
#endif
void PackedRow(const float* const* rows, T* out, int C, int npx, const float* __restrict w, const float* __restrict b,
               int lanes, bool relu) {
  for (int x = 0; x < npx; ++x) {
    float acc[kLanes];
    for (int l = 0; l < kLanes; ++l) acc[l] = b[l];
    for (int dy = 0; dy < K; ++dy)
      for (int dx = 0; dx < K; ++dx) {
        const float* p = rows[dy] + size_t(x + dx) * kLanes;
        const float* wk = w + (dy * K + dx) * kLanes;
        for (int l = 0; l < kLanes; ++l) acc[l] += p[l] * wk[l];
      }
    T* o = out + size_t(x) * C;
    for (int l = 0; l < lanes; ++l) Store(o + l, relu ? (acc[l] > 0 ? acc[l] : 0.f) : acc[l]);
  }
}

#if defined(__GNUC__) && defined(__x86_64__)
#define DEDODE_DEPTHWISE_AVX512 1
// AVX-512 row segment, register-blocked: 16 adjacent output pixels accumulate at once, so
// each input vector loaded for a kernel row serves up to k outputs (20 loads per 80 FMAs
// for k = 5); the k weights of that kernel row stay in registers. 16 + k + 1 registers.
__attribute__((target("avx512f"))) inline void StoreVec(float* p, __m512 v) { _mm512_storeu_ps(p, v); }
__attribute__((target("avx512f"))) inline void StoreVec(uint16_t* p, __m512 v) {
  // Round to nearest even, as Store(uint16_t*, float) above.
  const __m512i u = _mm512_castps_si512(v);
  const __m512i lsb = _mm512_and_si512(_mm512_srli_epi32(u, 16), _mm512_set1_epi32(1));
  const __m512i r = _mm512_srli_epi32(_mm512_add_epi32(_mm512_add_epi32(u, _mm512_set1_epi32(0x7FFF)), lsb), 16);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), _mm512_cvtepi32_epi16(r));
}

// Packs pixels [xa, xb) of row yy, every channel, into dst ([slice][x][16], `stride`
// floats per slice), reading the row front to back; bf16 is widened by a zero-extend and
// a shift. The last slice may have fewer than 16 channels (zero-filled lanes).
template <typename T>
__attribute__((target("avx512f"))) void PackRowAllAvx512(const T* img, float* dst, size_t stride, int H, int W, int C,
                                                         int yy, int xa, int xb, int s0, int s1) {
  const int n = xb - xa, slices = s1 - s0, full = std::min(s1, C / kLanes) - s0;  // slices [s0, s1) of the row
  const __m512 zero = _mm512_setzero_ps();
  const int ia = (yy < 0 || yy >= H) ? n : std::clamp(-xa, 0, n);  // pixels [ia, ib) are inside the image
  const int ib = (yy < 0 || yy >= H) ? n : std::clamp(W - xa, ia, n);
  for (int s = 0; s < slices; ++s) {
    float* d = dst + size_t(s) * stride;
    for (int i = 0; i < ia; ++i) _mm512_storeu_ps(d + size_t(i) * kLanes, zero);
    for (int i = ib; i < n; ++i) _mm512_storeu_ps(d + size_t(i) * kLanes, zero);
  }
  for (int i = ia; i < ib; ++i) {
    const T* p = img + (size_t(yy) * W + xa + i) * C + size_t(s0) * kLanes;
    float* d = dst + size_t(i) * kLanes;
    for (int s = 0; s < full; ++s) {
      __m512 v;
      if constexpr (sizeof(T) == 2) {
        const __m256i h = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p + s * kLanes));
        v = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(h), 16));
      } else {
        v = _mm512_loadu_ps(reinterpret_cast<const float*>(p + s * kLanes));
      }
      _mm512_storeu_ps(d + size_t(s) * stride, v);
    }
    if (full < slices) {  // the partial last slice of the tensor
      float* t = d + size_t(full) * stride;
      const int c = (s0 + full) * kLanes;
      for (int l = 0; l < kLanes; ++l) t[l] = c + l < C ? Load(p + full * kLanes + l) : 0.f;
    }
  }
}

template <typename T, int K>
__attribute__((target("avx512f"))) void PackedRowAvx512(const float* const* rows, T* out, int C, int npx,
                                                        const float* __restrict w, const float* __restrict b, int lanes,
                                                        bool relu) {
  constexpr int XB = 16;
  const __m512 bias = _mm512_loadu_ps(b), zero = _mm512_setzero_ps();
  int x = 0;
  if (lanes == kLanes) {
    for (; x + XB <= npx; x += XB) {
      __m512 acc[XB];
#pragma GCC unroll 16
      for (int i = 0; i < XB; ++i) acc[i] = bias;
      for (int dy = 0; dy < K; ++dy) {
        const float* row = rows[dy] + size_t(x) * kLanes;
        __m512 wk[K];
#pragma GCC unroll 7
        for (int dx = 0; dx < K; ++dx) wk[dx] = _mm512_loadu_ps(w + (dy * K + dx) * kLanes);
#pragma GCC unroll 24
        for (int j = 0; j < XB + K - 1; ++j) {  // input column x + j feeds outputs j - dx
          const __m512 v = _mm512_loadu_ps(row + size_t(j) * kLanes);
#pragma GCC unroll 7
          for (int dx = 0; dx < K; ++dx) {
            const int i = j - dx;
            if (i >= 0 && i < XB) acc[i] = _mm512_fmadd_ps(v, wk[dx], acc[i]);
          }
        }
      }
      T* o = out + size_t(x) * C;
#pragma GCC unroll 16
      for (int i = 0; i < XB; ++i) StoreVec(o + size_t(i) * C, relu ? _mm512_max_ps(acc[i], zero) : acc[i]);
    }
  }
  for (; x < npx; ++x) {  // the last < 16 pixels, and slices of fewer than 16 channels
    __m512 acc = bias;
    for (int dy = 0; dy < K; ++dy)
      for (int dx = 0; dx < K; ++dx)
        acc = _mm512_fmadd_ps(_mm512_loadu_ps(rows[dy] + size_t(x + dx) * kLanes),
                              _mm512_loadu_ps(w + (dy * K + dx) * kLanes), acc);
    if (relu) acc = _mm512_max_ps(acc, zero);
    T* o = out + size_t(x) * C;
    if (lanes == kLanes) {
      StoreVec(o, acc);
    } else {
      alignas(64) float tmp[kLanes];
      _mm512_store_ps(tmp, acc);
      for (int l = 0; l < lanes; ++l) Store(o + l, tmp[l]);
    }
  }
}
#endif

template <typename T, int K>
void Run(const at::Tensor& x, at::Tensor& out, const std::vector<float>& w, const std::vector<float>& b, bool relu) {
  constexpr int R = K / 2;
  const int B = int(x.size(0)), C = int(x.size(1)), H = int(x.size(2)), W = int(x.size(3));
  const int slices = (C + kLanes - 1) / kLanes;
  // Widest multiple of 16 columns whose ring fits kRingBytes (at least 16, at most W),
  // then evened out over the tiles it takes (no narrow last tile).
  const size_t per_column = size_t(K) * slices * kLanes * sizeof(float);
  const int fit = std::max(16, (int(kRingBytes / per_column) - (K - 1)) / 16 * 16);
  const int tiles_x = (W + fit - 1) / fit, tiles_y = (H + kTileH - 1) / kTileH;
  const int tile_w = std::min(W, ((W + tiles_x - 1) / tiles_x + 15) / 16 * 16);
  // Small maps with many channels give few tiles: split the slices into groups until every
  // thread has about two items (each group packs and runs only its own slices).
  const int64_t tiles = int64_t(B) * tiles_y * tiles_x;
  const int64_t want = 2 * int64_t(std::max(1, at::get_num_threads()));
  const int groups_wanted = int(std::min<int64_t>(slices, (want + tiles - 1) / tiles));
  const int group = (slices + groups_wanted - 1) / groups_wanted;  // slices per group
  const int groups = (slices + group - 1) / group;
  const size_t stride = size_t(tile_w + K - 1) * kLanes;  // floats per packed slice row
  const T* in = static_cast<const T*>(x.data_ptr());
  T* o = static_cast<T*>(out.data_ptr());
#ifdef DEDODE_DEPTHWISE_AVX512
  const bool avx512 = CpuHasAvx512F();
#endif
  // Item order: image, row strip, column strip, slice group.
  const int64_t per_image = int64_t(tiles_y) * tiles_x * groups;
  at::parallel_for(0, B * per_image, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> ring(static_cast<size_t>(K) * group * stride);
    for (int64_t item = begin; item < end; ++item) {
      const int n = int(item / per_image);
      int64_t r = item % per_image;
      const int g = int(r % groups);
      r /= groups;
      const int ty = int(r / tiles_x), tx = int(r % tiles_x);
      const int s0 = g * group, s1 = std::min(slices, s0 + group);
      const T* img = in + size_t(n) * H * W * C;
      T* dst = o + size_t(n) * H * W * C;
      const int x0 = tx * tile_w, x1 = std::min(W, x0 + tile_w), npx = x1 - x0;
      const int ybegin = ty * kTileH, yend = std::min(H, ybegin + kTileH);
      // ring slot (yy mod K) holds input row yy of the tile, columns x0 - R .. x1 + R.
      // (ring slices are numbered from s0)
      auto slot = [&](int yy) { return ring.data() + size_t(((yy % K) + K) % K) * group * stride; };
      auto pack = [&](int yy) {
        float* d = slot(yy);
#ifdef DEDODE_DEPTHWISE_AVX512
        if (avx512) return PackRowAllAvx512(img, d, stride, H, W, C, yy, x0 - R, x1 + R, s0, s1);
#endif
        for (int s = s0; s < s1; ++s)
          PackRow(img, d + size_t(s - s0) * stride, H, W, C, yy, x0 - R, x1 + R, s * kLanes,
                  std::min(kLanes, C - s * kLanes));
      };
      for (int yy = ybegin - R; yy < ybegin + R; ++yy) pack(yy);
      for (int y = ybegin; y < yend; ++y) {
        pack(y + R);
        for (int s = s0; s < s1; ++s) {
          const int c0 = s * kLanes, lanes = std::min(kLanes, C - c0);
          const float* ws = &w[size_t(s) * K * K * kLanes];
          const float* bs = &b[size_t(s) * kLanes];
          const float* rows[K];
          for (int dy = 0; dy < K; ++dy) rows[dy] = slot(y - R + dy) + size_t(s - s0) * stride;
          T* orow = dst + (size_t(y) * W + x0) * C + c0;
#ifdef DEDODE_DEPTHWISE_AVX512
          if (avx512) {
            PackedRowAvx512<T, K>(rows, orow, C, npx, ws, bs, lanes, relu);
            continue;
          }
#endif
          PackedRow<T, K>(rows, orow, C, npx, ws, bs, lanes, relu);
        }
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
  if (out.numel() == 0) return out;
  const bool bf16 = x.scalar_type() == at::kBFloat16;
  switch (k) {
    case 1:
      bf16 ? Run<uint16_t, 1>(x, out, w, b, relu) : Run<float, 1>(x, out, w, b, relu);
      break;
    case 3:
      bf16 ? Run<uint16_t, 3>(x, out, w, b, relu) : Run<float, 3>(x, out, w, b, relu);
      break;
    case 5:
      bf16 ? Run<uint16_t, 5>(x, out, w, b, relu) : Run<float, 5>(x, out, w, b, relu);
      break;
    case 7:
      bf16 ? Run<uint16_t, 7>(x, out, w, b, relu) : Run<float, 7>(x, out, w, b, relu);
      break;
  }
  return out;
}

}  // namespace dedode::kernels
