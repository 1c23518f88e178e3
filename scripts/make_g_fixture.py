#!/usr/bin/env python3
"""Writes the descriptor-G parity fixture in src/dedode/models/testdata/descriptor_g/.

Runs the OFFICIAL DeDoDe descriptor code (Parskatt/DeDoDe, commit 6d15618: DeDoDeDescriptor,
VGG_DINOv2, VGG, Decoder, ConvRefiner, DinoVisionTransformer) on a small descriptor G: the level
layout of `dedode_descriptor_G` ("14", "8", "4", "2", "1": the stride-14 DINOv2 patch tokens as
the coarsest level, upsampled to the stride-8 VGG grid by the official F.interpolate), but with
small widths so that the fixture stays under 5 MB:

  VGG19-BN layer structure (features[:40], keys encoder.vgg.layers.*) with stage widths 8/16/32/64
  (the official VGG class always builds torchvision's 64/128/256/512, ~10.6M parameters = 42 MB;
  its `layers` ModuleList is replaced by a narrower one of the same layout, which the official
  VGG.forward runs unchanged),
  the tiny DINOv2 of the shared fixtures (dinov2_tiny_random.pth: DinoVisionTransformer with patch
  14, img_size 518, init_values 1.0, mlp FFN, embed 64, depth 2, 4 heads; NOT stored here),
  decoder (in -> hidden -> out = context + D, 5 depthwise 5x5 blocks each, residual, D = 16):
    "14": 64 -> 48 -> 64 + D   "8": 64 + 64 -> 64 -> 32 + D   "4": 32 + 32 -> 32 -> 16 + D
    "2": 16 + 16 -> 8 -> 4 + D  "1": 8 + 4 -> 8 -> 1 + D
at H x W = 168 x 224 (multiples of 14 and 8): the stride-14 grid is 12 x 16 and is upsampled to
the stride-8 grid 21 x 28, a non-integer ratio (7/4) like 24 x 32 -> 42 x 56 at 336 x 448.

The frozen DINOv2 wrapper is ours: the official FrozenDINOv2 builds a ViT-L (vit_large) and its
forward reshapes the patch tokens to 1024 channels; ours holds the tiny ViT the same way (in a
list, so its weights are not in the descriptor's state_dict, as officially) and does the same
forward_features -> x_norm_patchtokens -> permute/reshape to (B, embed_dim, H//14, W//14), in
float32 (the official casts the ViT and its input to amp_dtype = float16 under amp; on the CPU
that does not run, so CPU parity is against float32). ConvRefiner's amp is off (its autocast is
"cuda"-only, a no-op for CPU tensors either way).

Weights: PyTorch's default initialisation (seeded), parameters rounded to multiples of 2^-12,
BatchNorm affine parameters randomised, BatchNorm statistics calibrated (train mode, momentum
None, on the fixture input and three smooth random images), then eval.

Files (all float32 unless noted, arrays as .npy, C order):
  descriptor_G_tiny.pth       state_dict (keys exactly as official: encoder.vgg.layers.*,
                              decoder.layers.*; no dinov2.* keys)
  input.npy                   (1, 3, 168, 224) ImageNet-normalised image (the shared input_A.npy
                              resampled with mode "area"; smooth noise if that file is absent)
  description_grid.npy        (1, D, 168, 224) forward(...)["description_grid"]
  keypoints.npy               (1, 256, 2) normalised (x, y): 248 uniform in (-1, 1), then the
                              four corner pixel centres, the centre (0, 0) and three points at
                              stride-14 cell centres
  descriptions.npy            (1, 256, D) describe_keypoints(batch, keypoints)["descriptions"]
  descriptions_fp64.npy       float64: the same network run in float64 (ViT included), for the
                              float32 noise floor (meta.json: fp32_vs_fp64_*)
  dinov2_features.npy         (1, 64, 12, 16) the "14" level's input (official encoder output)
  level14_descriptor_up.npy   (1, D, 21, 28) level "14"'s descriptor after F.interpolate to the
                              stride-8 size (bilinear, align_corners=False), as in forward
  level14_context_up.npy      (1, 64, 21, 28) level "14"'s context after the same interpolation
  meta.json                   sizes, architecture, seeds, commit, errors, file sizes

Needs torch and numpy (Debian python3-torch works; torchvision, PIL, cv2, einops are stubbed if
missing: the code run here does not use them):
  /usr/bin/python3 scripts/make_g_fixture.py --repo /tmp/dedode_official
"""
import argparse
import json
import os
import subprocess
import sys
import types

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

COMMIT = "6d15618"
H, W = 168, 224
D = 16
K = 256
VGG_WIDTHS = (8, 16, 32, 64)
# (scale, in_dim, hidden_dim, out_dim); out_dim = context handed to the next level + D
LEVELS = [("14", 64, 48, 64 + D), ("8", 64 + 64, 64, 32 + D), ("4", 32 + 32, 32, 16 + D),
          ("2", 16 + 16, 8, 4 + D), ("1", 8 + 4, 8, 1 + D)]
HIDDEN_BLOCKS = 5
VIT = dict(img_size=518, patch_size=14, embed_dim=64, depth=2, num_heads=4, mlp_ratio=4.0,
           init_values=1.0, ffn_layer="mlp", block_chunks=0)
ROUND = 2.0 ** -12


# ---------------------------------------------------------------------------------------------
# Importing the official modules
# ---------------------------------------------------------------------------------------------
def _vgg19_layer_kinds(widths):
    """torchvision's VGG19 ("E") feature layers with batch norm, stage widths `widths` (the first
    four stages; the fifth, never used by DeDoDe, keeps the fourth's width)."""
    w0, w1, w2, w3 = widths
    return [w0, w0, "M", w1, w1, "M", w2, w2, w2, w2, "M", w3, w3, w3, w3, "M", w3, w3, w3, w3, "M"]


def make_vgg_features(widths):
    layers, cin = [], 3
    for v in _vgg19_layer_kinds(widths):
        if v == "M":
            layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
        else:
            layers += [nn.Conv2d(cin, v, kernel_size=3, padding=1), nn.BatchNorm2d(v), nn.ReLU(inplace=True)]
            cin = v
    return nn.Sequential(*layers)


def install_stand_ins():
    """Modules the official files import at top level but the descriptor forward never uses."""
    stubbed = []
    try:
        import torchvision  # noqa: F401
    except ImportError:
        stubbed.append("torchvision")
        tv = types.ModuleType("torchvision")
        models = types.ModuleType("torchvision.models")
        transforms = types.ModuleType("torchvision.transforms")
        functional = types.ModuleType("torchvision.transforms.functional")

        def factory(size):
            def build(pretrained=False, **kwargs):
                if pretrained:
                    raise RuntimeError("stand-in torchvision has no pretrained weights")
                full = {"19": (64, 128, 256, 512)}
                if size not in full:
                    raise NotImplementedError("stand-in torchvision: vgg%s_bn" % size)
                return types.SimpleNamespace(features=make_vgg_features(full[size]))
            return build

        for size in ("11", "13", "19"):
            setattr(models, "vgg%s_bn" % size, factory(size))

        class Normalize:
            def __init__(self, mean, std):
                self.mean, self.std = mean, std

            def __call__(self, x):
                m = torch.tensor(self.mean, dtype=x.dtype)[:, None, None]
                s = torch.tensor(self.std, dtype=x.dtype)[:, None, None]
                return (x - m) / s

        transforms.Normalize = Normalize
        functional.InterpolationMode = types.SimpleNamespace(NEAREST="nearest", BILINEAR="bilinear",
                                                             BICUBIC="bicubic")
        transforms.functional = functional
        tv.models, tv.transforms = models, transforms
        sys.modules.update({"torchvision": tv, "torchvision.models": models,
                            "torchvision.transforms": transforms,
                            "torchvision.transforms.functional": functional})

    def unavailable(name):
        def f(*args, **kwargs):
            raise NotImplementedError(name + " is a stand-in here")
        return f

    for name in ("cv2", "einops", "PIL"):
        try:
            __import__(name)
        except ImportError:
            stubbed.append(name)
            mod = types.ModuleType(name)
            mod.rearrange = unavailable(name + ".rearrange")
            sys.modules[name] = mod
            if name == "PIL":
                image = types.ModuleType("PIL.Image")
                image.open = image.fromarray = unavailable("PIL.Image")
                mod.Image = image
                sys.modules["PIL.Image"] = image
    return stubbed


def import_official(repo):
    stubbed = install_stand_ins()
    sys.path.insert(0, os.path.abspath(repo))
    import logging
    logging.getLogger("dinov2").setLevel(logging.ERROR)  # "xFormers not available"
    from DeDoDe.decoder import ConvRefiner, Decoder
    from DeDoDe.descriptors.dedode_descriptor import DeDoDeDescriptor
    from DeDoDe.encoder import VGG, VGG_DINOv2
    from DeDoDe.transformer.dinov2 import DinoVisionTransformer
    return types.SimpleNamespace(ConvRefiner=ConvRefiner, Decoder=Decoder, DeDoDeDescriptor=DeDoDeDescriptor,
                                 VGG=VGG, VGG_DINOv2=VGG_DINOv2, DinoVisionTransformer=DinoVisionTransformer,
                                 stubbed=stubbed)


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------
class FrozenTinyDINOv2(nn.Module):
    """The official FrozenDINOv2's forward for a ViT of any width (see the module docstring)."""

    def __init__(self, vit):
        super().__init__()
        self.vit = [vit.eval()]  # a list: not a submodule, not in the state_dict (as officially)

    def forward(self, x):
        B, C, Hx, Wx = x.shape
        vit = self.vit[0]
        with torch.inference_mode():
            tokens = vit.forward_features(x.to(vit.cls_token.dtype))["x_norm_patchtokens"]
            fmap = tokens.permute(0, 2, 1).reshape(B, vit.embed_dim, Hx // 14, Wx // 14)
        return [fmap.clone()], [(Hx // 14, Wx // 14)]


def build(off, dinov2_sd, seed):
    vgg = off.VGG(size="19", pretrained=False, amp=False)
    torch.manual_seed(seed)  # the weights below do not depend on how torchvision initialised its VGG
    narrow = list(make_vgg_features(VGG_WIDTHS))[:40]
    assert len(vgg.layers) == len(narrow) == 40
    for a, b in zip(vgg.layers, narrow):
        assert type(a) is type(b), (type(a), type(b))
    vgg.layers = nn.ModuleList(narrow)

    vit = off.DinoVisionTransformer(**VIT)
    vit.load_state_dict(dinov2_sd, strict=True)
    encoder = off.VGG_DINOv2.__new__(off.VGG_DINOv2)  # its __init__ builds a ViT-L
    nn.Module.__init__(encoder)
    encoder.vgg = vgg
    encoder.frozen_dinov2 = FrozenTinyDINOv2(vit)

    layers = nn.ModuleDict({s: off.ConvRefiner(i, h, o, hidden_blocks=HIDDEN_BLOCKS, residual=True, amp=False)
                            for s, i, h, o in LEVELS})
    decoder = off.Decoder(layers, num_prototypes=D)
    return off.DeDoDeDescriptor(encoder=encoder, decoder=decoder)


def smooth_noise(gen, h, w):
    lo = torch.randn(1, 3, h // 16 + 2, w // 16 + 2, generator=gen)
    return F.interpolate(lo, size=(h, w), mode="bicubic", align_corners=False) + \
        0.25 * torch.randn(1, 3, h, w, generator=gen)


@torch.no_grad()
def randomise_and_calibrate(model, x, gen):
    for p in model.parameters():
        p.copy_(torch.round(p / ROUND) * ROUND)
    bns = [m for m in model.modules() if isinstance(m, nn.BatchNorm2d)]
    for bn in bns:
        bn.weight.copy_(torch.round((0.5 + torch.rand(bn.weight.shape, generator=gen)) / ROUND) * ROUND)
        bn.bias.copy_(torch.round(0.1 * torch.randn(bn.bias.shape, generator=gen) / ROUND) * ROUND)
        bn.reset_running_stats()
        bn.momentum = None  # cumulative average over the calibration batches
    model.train()
    for im in [x] + [smooth_noise(gen, H, W) for _ in range(3)]:
        model({"image": im})
    model.eval()


def load_input(shared):
    path = os.path.join(shared, "fixtures", "reference", "input_A.npy")
    if os.path.exists(path):
        src = torch.from_numpy(np.load(path))
        return F.interpolate(src, size=(H, W), mode="area").contiguous(), "input_A.npy resampled (area)"
    gen = torch.Generator().manual_seed(7)
    return smooth_noise(gen, H, W), "smooth noise (input_A.npy not found)"


def make_keypoints(gen):
    kp = torch.rand(1, K - 8, 2, generator=gen) * 2 - 1
    cx, cy = 1 - 1 / W, 1 - 1 / H
    special = [(-cx, -cy), (cx, -cy), (-cx, cy), (cx, cy), (0.0, 0.0)]
    for (i, j) in ((0, 0), (5, 7), (11, 15)):  # centres of stride-14 cells (row i, column j)
        px, py = 14 * j + 6.5, 14 * i + 6.5   # pixel coordinates of the cell centre
        special.append(((2 * px + 1) / W - 1, (2 * py + 1) / H - 1))
    return torch.cat([kp, torch.tensor(special, dtype=torch.float32)[None]], 1)


def git_commit(repo):
    try:
        return subprocess.check_output(["git", "-C", repo, "rev-parse", "--short=7", "HEAD"],
                                       stderr=subprocess.DEVNULL, text=True).strip()
    except Exception:
        return None


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repo", required=True, help="checkout of Parskatt/DeDoDe (commit %s)" % COMMIT)
    ap.add_argument("--out", default=os.path.join(root, "src", "dedode", "models", "testdata", "descriptor_g"))
    ap.add_argument("--shared", default=os.environ.get("DEDODE_SHARED_DIR", os.path.join(os.path.dirname(root), "shared")),
                    help="the shared/ folder (fixtures/reference/dinov2_tiny_random.pth, input_A.npy)")
    ap.add_argument("--seed", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    off = import_official(a.repo)
    commit = git_commit(a.repo)
    if commit is not None and not COMMIT.startswith(commit[:7]) and not commit.startswith(COMMIT):
        print("warning: official checkout is at %s, the fixture documents %s" % (commit, COMMIT), file=sys.stderr)

    dinov2_path = os.path.join(a.shared, "fixtures", "reference", "dinov2_tiny_random.pth")
    dinov2_sd = torch.load(dinov2_path, map_location="cpu")
    model = build(off, dinov2_sd, a.seed)
    gen = torch.Generator().manual_seed(a.seed + 1)
    x, input_source = load_input(a.shared)
    randomise_and_calibrate(model, x, gen)
    kp = make_keypoints(gen)

    sd = model.state_dict()
    assert not any(k.startswith("dinov2") or "frozen_dinov2" in k for k in sd), "ViT weights leaked into the state_dict"
    assert all(k.startswith("encoder.vgg.layers.") or k.startswith("decoder.layers.") for k in sd)

    batch = {"image": x}
    with torch.inference_mode():
        feats, sizes = model.encoder(x)
        grid = model(batch)["description_grid"]
        desc = model.describe_keypoints(batch, kp)["descriptions"]
        # Level "14" alone, then the interpolation to the stride-8 size exactly as in forward.
        d14, c14 = model.decoder(feats[-1], scale="14")
        d14_up = F.interpolate(d14, size=sizes[-2], mode="bilinear", align_corners=False)
        c14_up = F.interpolate(c14, size=sizes[-2], mode="bilinear", align_corners=False)
        resampled = F.grid_sample(grid, kp[:, None], mode="bilinear", align_corners=False)[:, :, 0].mT
        assert torch.equal(resampled, desc)

    # float64 run of the same network (the ViT too) for the float32 noise floor.
    with torch.inference_mode():
        m64 = build(off, dinov2_sd, a.seed)
        m64.load_state_dict(sd)
        m64.eval().double()
        m64.encoder.frozen_dinov2.vit[0].double()
        grid64 = m64({"image": x.double()})["description_grid"]
        desc64 = F.grid_sample(grid64, kp.double()[:, None], mode="bilinear", align_corners=False)[:, :, 0].mT

    os.makedirs(a.out, exist_ok=True)
    torch.save(sd, os.path.join(a.out, "descriptor_G_tiny.pth"))
    arrays = {
        "input.npy": x, "description_grid.npy": grid, "keypoints.npy": kp, "descriptions.npy": desc,
        "descriptions_fp64.npy": desc64, "dinov2_features.npy": feats[-1],
        "level14_descriptor_up.npy": d14_up, "level14_context_up.npy": c14_up,
    }
    for name, t in arrays.items():
        np.save(os.path.join(a.out, name), np.ascontiguousarray(t.detach().numpy()))

    files = {f: os.path.getsize(os.path.join(a.out, f)) for f in sorted(os.listdir(a.out)) if f != "meta.json"}
    meta = {
        "what": "descriptor G (official DeDoDeDescriptor + VGG_DINOv2 forward) with small widths, random "
                "weights; see scripts/make_g_fixture.py",
        "official_commit": COMMIT, "official_checkout_commit": commit,
        "torch": torch.__version__, "numpy": np.__version__, "stubbed_modules": off.stubbed,
        "seed": a.seed, "threads": a.threads,
        "image_hw": [H, W], "input": input_source,
        "feature_sizes_fine_to_coarse": [list(s) for s in sizes],
        "feature_channels_fine_to_coarse": [int(f.shape[1]) for f in feats],
        "vgg_stage_widths": list(VGG_WIDTHS), "vgg_first_conv_keys": ["encoder.vgg.layers.%d.weight" % i for i in (0, 7, 14, 27)],
        "decoder_levels": [{"scale": s, "in_dim": i, "hidden_dim": h, "out_dim": o, "context_out": o - D,
                            "hidden_blocks": HIDDEN_BLOCKS, "kernel_size": 5, "residual": True} for s, i, h, o in LEVELS],
        "descriptor_dim": D, "num_keypoints": K,
        "dinov2": dict(VIT, file="fixtures/reference/dinov2_tiny_random.pth (shared, not copied)"),
        "description_abs_max": float(grid.abs().max()), "description_abs_mean": float(grid.abs().mean()),
        "fp32_vs_fp64_descriptions_max_abs": float((desc.double() - desc64).abs().max()),
        "fp32_vs_fp64_descriptions_mean_abs": float((desc.double() - desc64).abs().mean()),
        "fp32_vs_fp64_grid_max_abs": float((grid.double() - grid64).abs().max()),
        "files_bytes": files, "total_bytes": sum(files.values()),
    }
    with open(os.path.join(a.out, "meta.json"), "w") as f:
        json.dump(meta, f, indent=1)
    for name, size in files.items():
        print("%-28s %9d bytes" % (name, size))
    print("total %d bytes; |grid| max %.3f; fp32 vs fp64 descriptions max %.2e" %
          (meta["total_bytes"], meta["description_abs_max"], meta["fp32_vs_fp64_descriptions_max_abs"]))


if __name__ == "__main__":
    main()
