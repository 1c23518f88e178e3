#!/usr/bin/env python3
"""Writes the descriptor-loss fixture in src/dedode/train/testdata/descriptor_loss/.

Runs the OFFICIAL DeDoDe `DescriptorLoss.supervised_loss` (Parskatt/DeDoDe, commit 6d15618) on
small random inputs and saves inputs, loss, d loss / d description_grid and the ground-truth pairs
(`inds`) that it computes, plus the official `warp_kpts` results, so that the C++ port can be
checked against them. The official code is not part of this repository: pass a checkout of
https://github.com/Parskatt/DeDoDe with --repo (its package __init__ is bypassed, and missing
third-party modules it imports at top level (cv2, torchvision, PIL, einops) are stubbed; none of
them is used by the code paths run here).

Variants (file prefixes):
  depth_      two pairs with depth maps of a slanted plane (48x48 images, 32x32 description grid),
              a zero-depth hole in depth_A and an "occluder" (0.7x depth) in depth_B around the
              epipole, so that some ground-truth pairs have an invalid A->B warp.
  homog_      two pairs related by a near-identity homography in normalised coordinates.
  homog_raw_  the same inputs as homog_, normalize_descriptions=False and inv_temp=1.
The descriptor dimension is 16 (not 32) so that the whole fixture stays under 1.5 MB.
All tensors are float32 on the CPU; losses are 0-d float32 (the official computation is float32).
The keypoints of B are adjusted until every pair decision (mutual nearest neighbour, distance
< 0.01) is at least --margin away from flipping (in exact float64 distances), so that a port with
slightly different rounding finds the same pairs.

Needs torch and numpy (Debian python3-torch works):
  /usr/bin/python3 scripts/make_descriptor_loss_fixture.py --repo /tmp/dedode_official
"""
import argparse
import json
import os
import sys
import tempfile
import types

import numpy as np
import torch

COMMIT = "6d15618"
B, K, D, GH, GW = 2, 256, 16, 32, 32   # pairs, keypoints per image, descriptor dim, grid size
IH, IW = 48, 48                        # image (depth map) resolution
SEEDS = {"depth": 1234, "homog": 4321}
WARPED_SHARE = 0.7
NOISE_STD = 0.002
THRESH = 0.01                          # the official pair distance threshold


# ---------------------------------------------------------------------------------------------
# Importing the official modules
# ---------------------------------------------------------------------------------------------
def import_official(repo):
    stubs = {
        "cv2": "",
        "einops": "def rearrange(*a, **k):\n    raise NotImplementedError('einops stub')\n",
        "PIL/__init__.py": "",
        "PIL/Image.py": "def fromarray(*a, **k):\n    raise NotImplementedError('PIL stub')\n"
                        "def open(*a, **k):\n    raise NotImplementedError('PIL stub')\n",
        "torchvision/__init__.py": "",
        "torchvision/transforms/__init__.py":
            "class _Missing:\n    def __init__(self, *a, **k):\n"
            "        raise NotImplementedError('torchvision stub')\n"
            "Resize = Normalize = ToTensor = Compose = _Missing\n",
        "torchvision/transforms/functional.py":
            "class InterpolationMode:\n    NEAREST = 'nearest'\n    BILINEAR = 'bilinear'\n"
            "    BICUBIC = 'bicubic'\n",
    }
    stub_dir = tempfile.mkdtemp(prefix="dedode_stubs_")
    stubbed = []
    for top in ("cv2", "einops", "PIL", "torchvision"):
        try:
            __import__(top)
            continue
        except ImportError:
            stubbed.append(top)
        for rel, text in stubs.items():
            if rel == top:
                rel = top + ".py"
            elif not rel.startswith(top + "/"):
                continue
            path = os.path.join(stub_dir, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "w") as f:
                f.write(text)
    sys.path.insert(0, stub_dir)
    # DeDoDe/__init__.py imports the model zoo (torchvision models); only utils and the
    # descriptor loss are needed, so register the package without running its __init__.
    pkg = types.ModuleType("DeDoDe")
    pkg.__path__ = [os.path.join(os.path.abspath(repo), "DeDoDe")]
    pkg.DEBUG_MODE = False
    sys.modules["DeDoDe"] = pkg
    from DeDoDe import utils
    from DeDoDe.descriptors import descriptor_loss
    return utils, descriptor_loss, stubbed


class FixedDetector:
    """Stands in for the detector: returns the given keypoints of A and B."""

    def __init__(self, kpts_A, kpts_B):
        self.kpts = torch.cat((kpts_A, kpts_B))

    def detect(self, batch, num_keypoints):
        return {"keypoints": self.kpts}


def run_official(descriptor_loss, grid_np, kpts_A, kpts_B, batch, normalize, inv_temp):
    """Calls the official supervised_loss; returns loss, grad and the locals it computed."""
    loss_mod = descriptor_loss.DescriptorLoss(FixedDetector(kpts_A, kpts_B), num_keypoints=K,
                                              normalize_descriptions=normalize, inv_temp=inv_temp,
                                              device=torch.device("cpu"))
    grid = torch.from_numpy(grid_np.copy()).requires_grad_(True)
    code = descriptor_loss.DescriptorLoss.supervised_loss.__code__
    seen = {}

    def profiler(frame, event, arg):
        if event == "return" and frame.f_code is code:
            seen.update(frame.f_locals)

    np.random.seed(0)  # the official loss draws np.random.rand() to decide whether to print
    sys.setprofile(profiler)
    try:
        loss = loss_mod.supervised_loss({"description_grid": grid}, batch)
    finally:
        sys.setprofile(None)
    loss.backward()
    return loss.detach(), grid.grad.detach().clone(), seen


# ---------------------------------------------------------------------------------------------
# Geometry (float64, own code)
# ---------------------------------------------------------------------------------------------
def rotation(axis_angle_deg):
    r = np.deg2rad(np.asarray(axis_angle_deg, np.float64))
    th = np.linalg.norm(r)
    k = r / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


def plane_depth(Kmat, n, d, h, w):
    """Depth (z) at pixel centres (x = j + 0.5, y = i + 0.5) of the plane n . X = d."""
    ys, xs = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
    pix = np.stack((xs, ys, np.ones_like(xs)), -1)            # (h, w, 3)
    rays = pix @ np.linalg.inv(Kmat).T                         # z component is 1
    return d / (rays @ n)


def make_depth_geometry(rng):
    planes = [((0.12, -0.08, 1.0), 4.5), ((-0.10, 0.15, 1.0), 4.0)]
    rots = [(2.0, -3.0, 1.5), (-2.5, 1.5, -2.0)]
    trans = [(0.04, -0.025, 0.25), (-0.03, 0.035, 0.22)]
    holes = [(6, 16, 5, 17), (30, 42, 28, 41)]     # zero-depth rectangle in A: rows, cols
    depth_A, depth_B, K1s, K2s, Ts, occluders = [], [], [], [], [], []
    for b in range(B):
        K1 = np.array([[50 + rng.uniform(-2, 2), 0, 24 + rng.uniform(-0.5, 0.5)],
                       [0, 50 + rng.uniform(-2, 2), 24 + rng.uniform(-0.5, 0.5)], [0, 0, 1]])
        K2 = np.array([[50 + rng.uniform(-2, 2), 0, 24 + rng.uniform(-0.5, 0.5)],
                       [0, 50 + rng.uniform(-2, 2), 24 + rng.uniform(-0.5, 0.5)], [0, 0, 1]])
        n = np.asarray(planes[b][0]) / np.linalg.norm(planes[b][0])
        d = planes[b][1]
        R = rotation(rots[b])
        t = np.asarray(trans[b])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        # camera 2: X2 = R X1 + t, so the plane is (R n) . X2 = d + (R n) . t
        n2 = R @ n
        dA = plane_depth(K1, n, d, IH, IW)
        dB = plane_depth(K2, n2, d + n2 @ t, IH, IW)
        r0, r1, c0, c1 = holes[b]
        dA[r0:r1, c0:c1] = 0.0
        # occluder around the epipole in B (projection of camera 1's centre), where a wrong
        # depth moves the B->A warp the least, so that some pairs survive with an invalid mask
        e = K2 @ t / t[2]
        ex, ey = int(round(e[0] - 0.5)), int(round(e[1] - 0.5))
        occ = (max(ey - 7, 0), min(ey + 7, IH), max(ex - 7, 0), min(ex + 7, IW))
        dB[occ[0]:occ[1], occ[2]:occ[3]] *= 0.7
        depth_A.append(dA); depth_B.append(dB); K1s.append(K1); K2s.append(K2); Ts.append(T)
        occluders.append({"rows": [occ[0], occ[1]], "cols": [occ[2], occ[3]],
                          "epipole_B_px": [float(e[0]), float(e[1])]})
    f32 = lambda x: torch.from_numpy(np.stack(x).astype(np.float32))
    geo = {"depth_A": f32(depth_A), "depth_B": f32(depth_B), "K1": f32(K1s), "K2": f32(K2s),
           "T_1to2": f32(Ts)}
    info = {"zero_depth_rect_A": [{"rows": [h[0], h[1]], "cols": [h[2], h[3]]} for h in holes],
            "occluder_rect_B": occluders, "plane_normal_offset_cam1": planes,
            "rotation_axis_angle_deg": rots, "translation": trans}
    return geo, info


def make_homographies(rng):
    Hs = []
    for _ in range(B):
        Hm = np.eye(3) + 0.1 * rng.uniform(-1, 1, (3, 3))
        Hm[2, 2] = 1.0
        Hs.append(Hm)
    return torch.from_numpy(np.stack(Hs).astype(np.float32))


# ---------------------------------------------------------------------------------------------
# Keypoints of B: warped share + noise, the rest random, shuffled; repaired until robust
# ---------------------------------------------------------------------------------------------
def fragile_B_points(kA, kAB, kB, kBA, margin):
    """Indices j of B whose pair decisions are within `margin` of flipping (float64)."""
    kA, kAB, kB, kBA = (x.double() for x in (kA, kAB, kB, kBA))
    DB = torch.cdist(kAB, kB, compute_mode="donot_use_mm_for_euclid_dist")
    DA = torch.cdist(kA, kBA, compute_mode="donot_use_mm_for_euclid_dist")
    cand = (DB < THRESH + margin) & (DA < THRESH + margin)
    bad = cand & (((DB - THRESH).abs() < margin) | ((DA - THRESH).abs() < margin))
    # distance to the best competitor in the row of D_B (over j' != j) / column of D_A (i' != i)
    two_B = DB.topk(2, dim=-1, largest=False).values          # (..., N, 2)
    other_B = torch.where(DB == two_B[..., :1], two_B[..., 1:], two_B[..., :1])
    two_A = DA.topk(2, dim=-2, largest=False).values          # (..., 2, M)
    other_A = torch.where(DA == two_A[..., :1, :], two_A[..., 1:, :], two_A[..., :1, :])
    bad |= cand & (((DB - other_B).abs() < margin) | ((DA - other_A).abs() < margin))
    return bad.any(dim=-2)                                    # (..., M)


def exact_pairs(kA, kAB, kB, kBA):
    kA, kAB, kB, kBA = (x.double() for x in (kA, kAB, kB, kBA))
    DB = torch.cdist(kAB, kB, compute_mode="donot_use_mm_for_euclid_dist")
    DA = torch.cdist(kA, kBA, compute_mode="donot_use_mm_for_euclid_dist")
    return torch.nonzero((DB == DB.min(-1, keepdim=True).values) & (DA == DA.min(-2, keepdim=True).values)
                         & (DB < THRESH) & (DA < THRESH))


def make_kpts_B(rng, kpts_A, kpts_A_to_B, warp_B_to_A, margin, max_rounds=200):
    """kpts_A_to_B: (B, K, 2) warps of kpts_A. warp_B_to_A(kpts_B) -> (B, K, 2)."""
    n_warped = int(round(WARPED_SHARE * K))
    src = np.full((B, K), -1, np.int64)          # index in A a B keypoint was warped from, or -1
    kB = np.zeros((B, K, 2), np.float64)
    AB = kpts_A_to_B.double().numpy()

    def draw_warped(b, i):
        for _ in range(5):
            p = AB[b, i] + rng.normal(0.0, NOISE_STD, 2)
            if np.all(np.abs(p) < 1.0):
                return p
        return None

    for b in range(B):
        slots = []
        for i in rng.permutation(K):
            if len(slots) == n_warped:
                break
            if not np.all(np.abs(AB[b, i]) < 1.0):
                continue
            p = draw_warped(b, i)
            if p is not None:
                slots.append((i, p))
        while len(slots) < K:
            slots.append((-1, rng.uniform(-0.95, 0.95, 2)))
        order = rng.permutation(K)
        for j, s in zip(order, slots):
            src[b, j], kB[b, j] = s
    tries = np.zeros((B, K), np.int64)
    for rounds in range(max_rounds):
        kpts_B = torch.from_numpy(kB.astype(np.float32))
        bad = fragile_B_points(kpts_A, kpts_A_to_B, kpts_B, warp_B_to_A(kpts_B), margin).numpy()
        if not bad.any():
            return kpts_B, src, rounds
        for b, j in zip(*np.nonzero(bad)):
            tries[b, j] += 1
            p = draw_warped(b, src[b, j]) if src[b, j] >= 0 and tries[b, j] <= 5 else None
            if p is None:
                src[b, j] = -1
                p = rng.uniform(-0.95, 0.95, 2)
            kB[b, j] = p
    raise RuntimeError("could not make the pair decisions robust")


# ---------------------------------------------------------------------------------------------
def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repo", required=True, help="checkout of Parskatt/DeDoDe (commit 6d15618)")
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out", default=os.path.join(here, "..", "src", "dedode", "train", "testdata",
                                                  "descriptor_loss"))
    ap.add_argument("--margin", type=float, default=5e-4,
                    help="minimum distance of every pair decision from flipping")
    a = ap.parse_args()
    torch.set_num_threads(1)
    utils, descriptor_loss, stubbed = import_official(a.repo)
    os.makedirs(a.out, exist_ok=True)
    out = lambda name: os.path.join(a.out, name)
    save = lambda name, x: np.save(out(name), x.numpy() if torch.is_tensor(x) else x)
    meta = {"official_commit": COMMIT, "seeds": SEEDS, "stubbed_modules": stubbed,
            "dtype": "float32 everywhere; *_loss.npy are 0-d float32; *_pairs.npy int64 (n,3) = "
                     "(batch, index in A, index in B) in torch.nonzero (row-major) order",
            "shapes": {"B": B, "K": K, "descriptor_dim": D, "grid_hw": [GH, GW],
                       "image_hw": [IH, IW]},
            "keypoints": "normalised, pixel centre convention x_n = 2 * x_px / W - 1",
            "warped_share": WARPED_SHARE, "noise_std": NOISE_STD, "margin": a.margin,
            "notes": [
                "descriptor_dim is 16, not 32: four (4,32,32,32) float32 grids/grads alone are 2 MiB",
                "the official loss ignores mask_A_to_B and mask_B_to_A; pairs need only mutual nearest "
                "neighbours (D_B row-min, D_A column-min) with D_B < 0.01 and D_A < 0.01",
                "the loss is the mean over all pairs of all batch items pooled; with no pair it is NaN "
                "(mean of an empty tensor) and the gradient is all zeros",
                "a keypoint whose bilinear footprint lies outside the grid samples a zero descriptor; "
                "with normalize_descriptions it becomes NaN and poisons the whole loss",
                "torch.cdist (float32, > 25 points) uses the matrix-multiply path: distances off by up "
                "to ~1.5e-4 near zero; kpts_B are chosen so no decision is within `margin` of flipping",
                "warp_kpts' covisibility test is 0 < x_px < W - 1 (not W), and its projection divides "
                "by z + 1e-4; a zero depth sends every such A point to the epipole in B"],
            "variants": {}}

    # ---------------------------------------------------------------- depth
    rng = np.random.default_rng(SEEDS["depth"])
    geo, geo_info = make_depth_geometry(rng)
    grid = rng.standard_normal((2 * B, D, GH, GW)).astype(np.float32)
    kpts_A = torch.from_numpy(rng.uniform(-0.95, 0.95, (B, K, 2)).astype(np.float32))
    T_inv = geo["T_1to2"].inverse()
    valid_AB, warp_AB = utils.warp_kpts(kpts_A, geo["depth_A"], geo["depth_B"], geo["T_1to2"],
                                        geo["K1"], geo["K2"])
    warp_BA_fn = lambda kb: utils.warp_kpts(kb, geo["depth_B"], geo["depth_A"], T_inv,
                                            geo["K2"], geo["K1"])[1]
    kpts_B, src_B, rounds = make_kpts_B(rng, kpts_A, warp_AB, warp_BA_fn, a.margin)
    valid_BA, warp_BA = utils.warp_kpts(kpts_B, geo["depth_B"], geo["depth_A"], T_inv,
                                        geo["K2"], geo["K1"])
    batch = {"im_A_depth": geo["depth_A"], "im_B_depth": geo["depth_B"], "T_1to2": geo["T_1to2"],
             "K1": geo["K1"], "K2": geo["K2"]}
    loss, grad, seen = run_official(descriptor_loss, grid, kpts_A, kpts_B, batch, True, 20)
    inds = seen["inds"]
    assert torch.equal(seen["kpts_A_to_B"], warp_AB) and torch.equal(seen["mask_A_to_B"], valid_AB)
    assert torch.equal(seen["kpts_B_to_A"], warp_BA) and torch.equal(seen["mask_B_to_A"], valid_BA)
    assert torch.equal(inds, exact_pairs(kpts_A, warp_AB, kpts_B, warp_BA)), "fragile pairs"
    # why the A->B warps of the pairs are invalid (own bookkeeping, for the report only)
    depth_at_A = torch.nn.functional.grid_sample(geo["depth_A"][:, None], kpts_A[:, :, None],
                                                 mode="bilinear", align_corners=False)[:, 0, :, 0]
    rel_err, _ = utils.warp_kpts(kpts_A, geo["depth_A"], geo["depth_B"], geo["T_1to2"], geo["K1"],
                                 geo["K2"], return_relative_depth_error=True)
    px = torch.stack((IW * (warp_AB[..., 0] + 1) / 2, IH * (warp_AB[..., 1] + 1) / 2), -1)
    covis = (px[..., 0] > 0) & (px[..., 0] < IW - 1) & (px[..., 1] > 0) & (px[..., 1] < IH - 1)
    b_, i_, j_ = inds.unbind(-1)
    inv = ~valid_AB[b_, i_]
    reasons = {"zero_depth": int((inv & (depth_at_A[b_, i_] == 0)).sum()),
               "not_covisible": int((inv & (depth_at_A[b_, i_] != 0) & ~covis[b_, i_]).sum()),
               "depth_inconsistent": int((inv & (depth_at_A[b_, i_] != 0) & covis[b_, i_]
                                          & ~(rel_err[b_, i_] < 0.05)).sum())}
    for name, x in [("grid", grid), ("kpts_A", kpts_A), ("kpts_B", kpts_B),
                    ("depth_A", geo["depth_A"]), ("depth_B", geo["depth_B"]), ("K1", geo["K1"]),
                    ("K2", geo["K2"]), ("T_1to2", geo["T_1to2"]), ("loss", loss),
                    ("grad_grid", grad), ("pairs", inds.to(torch.int64)),
                    ("warp_A_to_B", warp_AB), ("valid_A_to_B", valid_AB.float()),
                    ("warp_B_to_A", warp_BA), ("valid_B_to_A", valid_BA.float())]:
        save("depth_" + name + ".npy", x)
    meta["variants"]["depth"] = {
        "normalize_descriptions": True, "inv_temp": 20, "loss": float(loss),
        "gt_pairs": int(inds.shape[0]),
        "gt_pairs_per_batch": [int((b_ == b).sum()) for b in range(B)],
        "gt_pairs_invalid_A_to_B": int(inv.sum()),
        "gt_pairs_invalid_A_to_B_by_reason": reasons,
        "gt_pairs_invalid_B_to_A": int((~valid_BA[b_, j_]).sum()),
        "gt_pairs_with_random_B": int((torch.from_numpy(src_B)[b_, j_] < 0).sum()),
        "kpts_A_invalid_A_to_B": int((~valid_AB).sum()),
        "kpts_A_zero_depth": int((depth_at_A == 0).sum()),
        "kpts_B_from_warps": int((src_B >= 0).sum()),
        "repair_rounds": rounds, "geometry": geo_info}

    # ---------------------------------------------------------------- homography
    rng = np.random.default_rng(SEEDS["homog"])
    H = make_homographies(rng)
    grid = rng.standard_normal((2 * B, D, GH, GW)).astype(np.float32)
    kpts_A = torch.from_numpy(rng.uniform(-0.95, 0.95, (B, K, 2)).astype(np.float32))
    H_inv = H.inverse()
    warp_AB = utils.homog_transform(H, kpts_A)
    kpts_B, src_B, rounds = make_kpts_B(rng, kpts_A, warp_AB, lambda kb: utils.homog_transform(H_inv, kb),
                                        a.margin)
    batch = {"Homog_A_to_B": H}
    loss, grad, seen = run_official(descriptor_loss, grid, kpts_A, kpts_B, batch, True, 20)
    inds = seen["inds"]
    assert torch.equal(inds, exact_pairs(kpts_A, warp_AB, kpts_B, utils.homog_transform(H_inv, kpts_B)))
    raw_loss, raw_grad, raw_seen = run_official(descriptor_loss, grid, kpts_A, kpts_B, batch, False, 1)
    assert torch.equal(raw_seen["inds"], inds)
    b_, i_, j_ = inds.unbind(-1)
    for name, x in [("grid", grid), ("kpts_A", kpts_A), ("kpts_B", kpts_B), ("H", H), ("loss", loss),
                    ("grad_grid", grad), ("pairs", inds.to(torch.int64)), ("raw_loss", raw_loss),
                    ("raw_grad_grid", raw_grad)]:
        save("homog_" + name + ".npy", x)
    meta["variants"]["homog"] = {
        "normalize_descriptions": True, "inv_temp": 20, "loss": float(loss),
        "raw": {"normalize_descriptions": False, "inv_temp": 1, "loss": float(raw_loss),
                "pairs": "same as homog_pairs.npy"},
        "gt_pairs": int(inds.shape[0]),
        "gt_pairs_per_batch": [int((b_ == b).sum()) for b in range(B)],
        "gt_pairs_with_random_B": int((torch.from_numpy(src_B)[b_, j_] < 0).sum()),
        "kpts_B_from_warps": int((src_B >= 0).sum()),
        "repair_rounds": rounds}

    with open(out("meta.json"), "w") as f:
        json.dump(meta, f, indent=1)
    total = 0
    for name in sorted(os.listdir(a.out)):
        size = os.path.getsize(out(name))
        total += size
        if name.endswith(".npy"):
            x = np.load(out(name))
            print(f"{name:28s} {str(x.dtype):8s} {str(x.shape):18s} {size:8d} B")
        else:
            print(f"{name:28s} {'':8s} {'':18s} {size:8d} B")
    print(f"total {total} B")
    for v, m in meta["variants"].items():
        print(v, {k: m[k] for k in m if k not in ("geometry",)})
    assert total < 1_500_000


if __name__ == "__main__":
    main()
