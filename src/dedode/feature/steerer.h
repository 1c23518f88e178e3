// Rotation steerers (Bökman, Edstedt, Felsberg, Kahl, "Steerers: A framework for rotation
// equivariant keypoint descriptors", CVPR 2024; official rotation_steerers/steerers.py):
// a linear map G of the descriptions such that describing an image rotated by 2*pi/order
// gives G times the descriptions of the upright image. Matching then tries the `order`
// steered copies of A's descriptions (steered_matcher.h).
//
// Generators in closed form, as the official setting-C experiments build them:
//   C4 "Perm":   block-diagonal, D/4 copies of the 4x4 cyclic permutation
//                [[0,1,0,0],[0,0,1,0],[0,0,0,1],[1,0,0,0]] (order 4)
//   SO2 "Spread": the Lie-algebra generator blockdiag(0_{D-12q}, q x [[0,j],[-j,0]] for
//                j = 1..6), q = D/14 (experiments/SettingC-SO2-Spread-B.py), discretised to
//                order k as exp(2*pi/k * G) (closed form: per block a rotation by j*2*pi/k).
// Steering applies G on the right as torch's F.linear: d' = d G^T.
#pragma once

#include <ATen/core/Tensor.h>

#include <optional>
#include <string>

namespace dedode::feature {

struct Steerer {
  at::Tensor step;   // (D, D) float32: one steering step, a rotation by 2*pi/order
  int order = 4;     // steered copies tried by the matchers (powers 0 .. order-1)
  std::string name;  // "C4", "SO2:8" or the file it came from, for messages
};

at::Tensor C4PermGenerator(int dim);     // (dim, dim); dim % 4 == 0
at::Tensor SO2SpreadGenerator(int dim);  // (dim, dim) skew-symmetric Lie-algebra generator
// exp(angle * G) of a skew-symmetric generator (torch.matrix_exp).
at::Tensor ExponentiateGenerator(const at::Tensor& lie_generator, double angle);

// A steerer from a specification for `dim`-dimensional descriptions:
//   "C4"            the C4 Perm generator, order 4
//   "SO2" / "SO2:k" the SO2 Spread generator discretised to order k (default 8)
//   "FILE[:k]"      a torch-saved (dim, dim) tensor (the official steerer files), read by
//                   the restricted loader: a skew-symmetric matrix is an SO2 Lie generator
//                   (discretised to order k, default 8), any other a one-step matrix
//                   (order k, default 4).
// Throws std::invalid_argument / std::runtime_error naming the spec or file.
Steerer MakeSteerer(const std::string& spec, int dim);
// MakeSteerer's checks that need no dimension (the spec's form, the order, the file's
// existence), for commands that know the dimension only later: throws std::invalid_argument.
void CheckSteererSpec(const std::string& spec);
// True for a spec that names a built-in steerer (C4, SO2[:order], as MakeSteerer accepts
// them), false for anything else, a file path included (never loads or throws).
bool IsBuiltInSteererSpec(const std::string& spec);

// The steerer a descriptor was trained with, from its alias or official file name:
// "C4" for B-C4 / G-C4 (B_/G_C4_Perm_descriptor_setting_C.pth), "SO2:8" for B-SO2 / G-SO2
// (B_/G_SO2_Spread_descriptor_setting_C.pth) and for the bundled S (alias "S" or the
// bundled file itself), "" for any other descriptor.
std::string DefaultSteererSpec(const std::string& descriptor);

// DefaultSteererSpec where the descriptor is known: its spec for the steerable ones, "" for
// the known upright ones (official B / G, the bundled S-upright, by alias, official file
// name or the bundled file), nullopt for any other file (it may be steerable: unknown).
std::optional<std::string> KnownSteererSpec(const std::string& descriptor);

// descriptions (N, D) (or (1, N, D)) steered `power` times: d (G^T)^power.
at::Tensor Steer(const at::Tensor& descriptions, const Steerer& steerer, int power = 1);

}  // namespace dedode::feature
