// Google Benchmark of one DINOv2 ViT-L/14 block (descriptor G's frozen backbone) at the
// token count of a 784x784 input (56 x 56 patches + the class token), random weights, fp32
// and bf16; the attention alone (q k^T, softmax, a v); the whole 24-block backbone.
// Built with -DDEDODE_BUILD_BENCHMARKS=ON:
//   ./build/src/dedode/dedode_dinov2_bench --benchmark_min_time=1
// (DEDODE_THREADS=N: threads; DEDODE_ATTENTION_ROWS=R: query rows per attention block)
// Counter: GFLOP/s of the block's arithmetic (2 flops per multiply-add).
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>
#include <c10/core/InferenceMode.h>

#include <algorithm>
#include <cstdlib>
#include <thread>

#include "dedode/kernels/matmul.h"
#include "dedode/models/dinov2.h"
#include "dedode/util/bench_main.h"

namespace {

constexpr int64_t kTokens = 56 * 56 + 1, kDim = 1024, kHeads = 16;

double BlockFlops() {
  const double n = kTokens, d = kDim;
  return 2.0 * (n * d * 3 * d + n * d * d + 2 * n * d * 4 * d) + 2.0 * 2 * n * n * d;
}

void Block(benchmark::State& state) {
  c10::InferenceMode guard;
  const bool bf16 = state.range(0) != 0;
  dedode::models::DinoBlock block(int(kDim), int(kHeads), int(4 * kDim), false);
  for (auto& p : block->parameters()) p.normal_(0, 0.02);
  if (bf16) block->to(at::kBFloat16);
  const at::Tensor x = at::randn({1, kTokens, kDim}).to(bf16 ? at::kBFloat16 : at::kFloat);
  for (auto _ : state) benchmark::DoNotOptimize(block->forward(x));
  state.counters["GFLOP/s"] = benchmark::Counter(BlockFlops() * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

// The attention alone: DinoBlock's blocked form (arg blocked = 1) against the whole
// (heads, N, N) score tensor at once (blocked = 0: at::matmul in bf16, per-head MatMulNT
// in fp32, what DinoBlock did before 2026-12-21).
void Attention(benchmark::State& state) {
  c10::InferenceMode guard;
  const bool bf16 = state.range(0) != 0, blocked = state.range(1) != 0;
  const auto dt = bf16 ? at::kBFloat16 : at::kFloat;
  const at::Tensor q = at::randn({1, kHeads, kTokens, kDim / kHeads}).to(dt), k = at::randn_like(q), v = at::randn_like(q);
  auto mm = [&](const at::Tensor& a, const at::Tensor& b) {  // (H, n, k) x (H, k, m)
    if (bf16) return at::matmul(a, b);
    at::Tensor out = at::empty({a.size(0), a.size(1), b.size(2)}, a.options());
    for (int64_t h = 0; h < a.size(0); ++h) out[h].copy_(dedode::kernels::MatMulNT(a[h], b[h].t()));
    return out;
  };
  for (auto _ : state) {
    if (blocked) {
      benchmark::DoNotOptimize(dedode::models::BlockedAttention(q, k, v));
    } else {
      const at::Tensor a = mm(q[0], k[0].transpose(-2, -1)).softmax(-1);
      benchmark::DoNotOptimize(mm(a, v[0]));
    }
  }
  const double n = kTokens;
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * 2 * n * n * kDim * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

// The whole ViT-L/14 (24 blocks) on a 784x784 input, as descriptor G runs it.
void Backbone(benchmark::State& state) {
  c10::InferenceMode guard;
  const bool bf16 = state.range(0) != 0;
  dedode::models::DinoV2 vit(dedode::models::DinoV2Config::VitL14());
  for (auto& p : vit->parameters()) p.normal_(0, 0.02);
  if (bf16) vit->to(at::kBFloat16);
  const at::Tensor x = at::randn({1, 3, 784, 784});
  for (auto _ : state) benchmark::DoNotOptimize(vit->FeatureMap(x));
  state.counters["GFLOP/s"] =
      benchmark::Counter(24 * BlockFlops() * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void Args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"bf16"})->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();
}
BENCHMARK(Block)->Apply(Args);
BENCHMARK(Attention)
    ->ArgNames({"bf16", "blocked"})
    ->ArgsProduct({{0, 1}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(Backbone)->Apply(Args)->Iterations(2);

}  // namespace

int main(int argc, char** argv) {
  if (const char* rows = std::getenv("DEDODE_ATTENTION_ROWS"))  // query rows per attention block
    dedode::models::SetAttentionBlockRows(std::atoi(rows));
  return dedode::util::RunBenchmarks(argc, argv);
}
