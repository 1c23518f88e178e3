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

}  // namespace dedode::util
