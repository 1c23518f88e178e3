// Devices as text: "cpu", "cuda", "cuda:N". One parser for CLI flags, JSON configs and the
// library's options, so every entry point accepts the same names.
#pragma once

#include <c10/core/Device.h>

#include <string>

namespace dedode::util {

// Parses "cpu" / "cuda" / "cuda:N"; throws std::invalid_argument for other text.
c10::Device ParseDevice(const std::string& name);

// "cpu", "cuda", "cuda:1" (the text ParseDevice reads back).
std::string DeviceName(const c10::Device& device);

// Throws std::invalid_argument naming `what` when the device cannot run here: not CPU or
// CUDA, or CUDA without a CUDA-enabled libtorch and a visible GPU (or N past the GPU count).
void CheckDeviceAvailable(const c10::Device& device, const std::string& what);

// How many threads at::parallel_for really runs on inside dedode's CPU kernels (depthwise,
// matcher, sampling) for `items` work items: at::get_num_threads() when the library was
// compiled with OpenMP, 1 otherwise (ATen's OpenMP backend splits work only in translation
// units compiled with -fopenmp; without it every such kernel ran on one thread).
int CpuKernelThreads(int64_t items = 1024);

}  // namespace dedode::util
