#include "dedode/models/precision.h"

#include <ATen/core/Tensor.h>

#include <stdexcept>

namespace dedode::models {

at::ScalarType PrecisionDtype(Precision p) {
  switch (p) {
    case Precision::kFloat32:
      return at::kFloat;
    case Precision::kBFloat16:
      return at::kBFloat16;
    case Precision::kFloat16:
      return at::kHalf;
  }
  return at::kFloat;
}

Precision ParsePrecision(const std::string& n) {
  if (n == "fp32" || n == "float32") return Precision::kFloat32;
  if (n == "bf16" || n == "bfloat16") return Precision::kBFloat16;
  if (n == "fp16" || n == "float16") return Precision::kFloat16;
  throw std::invalid_argument("precision must be fp32, bf16 or fp16, got '" + n + "'");
}

EncoderConv ParseEncoderConv(const std::string& n) {
  if (n == "auto") return EncoderConv::kAuto;
  if (n == "direct") return EncoderConv::kDirect;
  if (n == "winograd") return EncoderConv::kWinograd;
  throw std::invalid_argument("encoder convolution must be auto, direct or winograd, got '" + n + "'");
}

const char* EncoderConvName(EncoderConv e) {
  switch (e) {
    case EncoderConv::kAuto:
      return "auto";
    case EncoderConv::kDirect:
      return "direct";
    case EncoderConv::kWinograd:
      return "winograd";
  }
  return "?";
}

const char* PrecisionName(Precision p) {
  switch (p) {
    case Precision::kFloat32:
      return "fp32";
    case Precision::kBFloat16:
      return "bf16";
    case Precision::kFloat16:
      return "fp16";
  }
  return "?";
}

}  // namespace dedode::models
