// Google Benchmark of one ConvRefiner hidden block of detector L at 784x784, per decoder
// level: the depthwise 5x5 + bias + ReLU (kernels/depthwise) and the 1x1 convolution after
// it (oneDNN through at::conv2d), NHWC, fp32 and bf16. Built with -DDEDODE_BUILD_BENCHMARKS=ON:
//   ./build/src/dedode/dedode_decoder_bench --benchmark_min_time=0.5   (DEDODE_THREADS=N: threads)
// Counters: GFLOP/s of the block's arithmetic, GB/s of one read + one write of the map.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>
#include <c10/core/InferenceMode.h>

#include <algorithm>
#include <cstdlib>
#include <string>
#include <thread>

#include "dedode/kernels/depthwise.h"
#include "dedode/util/bench_main.h"

namespace {

// Level shapes of detector L at 784x784: (channels, side) for scales 8, 4, 2, 1.
constexpr int kLevels[4][2] = {{512, 98}, {256, 196}, {128, 392}, {64, 784}};

at::ScalarType Dtype(int64_t bf16) { return bf16 ? at::kBFloat16 : at::kFloat; }

void Depthwise(benchmark::State& state) {
  c10::InferenceMode guard;
  const int C = kLevels[state.range(0)][0], S = kLevels[state.range(0)][1];
  const at::Tensor x = at::randn({1, C, S, S}).to(Dtype(state.range(1))).contiguous(at::MemoryFormat::ChannelsLast);
  const at::Tensor w = at::randn({C, 1, 5, 5}), b = at::randn({C});
  for (auto _ : state) benchmark::DoNotOptimize(dedode::kernels::DepthwiseConvNhwc(x, w, b, true));
  const double px = double(S) * S;
  state.counters["GFLOP/s"] =
      benchmark::Counter(50.0 * C * px, benchmark::Counter::kIsIterationInvariantRate, benchmark::Counter::kIs1000);
  state.counters["GB/s"] = benchmark::Counter(
      2.0 * C * px * x.element_size(), benchmark::Counter::kIsIterationInvariantRate, benchmark::Counter::kIs1000);
}

void Pointwise(benchmark::State& state) {
  c10::InferenceMode guard;
  const int C = kLevels[state.range(0)][0], S = kLevels[state.range(0)][1];
  const at::ScalarType dt = Dtype(state.range(1));
  const at::Tensor x = at::randn({1, C, S, S}).to(dt).contiguous(at::MemoryFormat::ChannelsLast);
  const at::Tensor w = at::randn({C, C, 1, 1}).to(dt).contiguous(at::MemoryFormat::ChannelsLast);
  const at::Tensor b = at::randn({C}).to(dt);
  for (auto _ : state) benchmark::DoNotOptimize(at::conv2d(x, w, b));
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * C * C * S * S, benchmark::Counter::kIsIterationInvariantRate,
                                                 benchmark::Counter::kIs1000);
}

void Args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"level", "bf16"});
  for (int bf16 : {0, 1})
    for (int level = 0; level < 4; ++level) b->Args({level, bf16});
  b->Unit(benchmark::kMillisecond)->UseRealTime();
}

BENCHMARK(Depthwise)->Apply(Args);
BENCHMARK(Pointwise)->Apply(Args);

}  // namespace

int main(int argc, char** argv) { return dedode::util::RunBenchmarks(argc, argv); }
