#!/usr/bin/env python3
"""Writes src/dedode/feature/testdata/steerers/: the OFFICIAL rotation-steerer code
(georg-bn/rotation-steerers, commit b2becd5; its matchers import DeDoDe.utils from
Parskatt/DeDoDe) run on random descriptions, for feature/steered_matcher_test.cc.

  /usr/bin/python3 scripts/make_steerer_fixture.py --steerers /tmp/rotation-steerers --dedode /tmp/DeDoDe

The generators are built as the official setting-C experiments build them (C4 "Perm":
block_diag of 4x4 cyclic permutations; SO2 "Spread": zeros + 2x2 blocks [[0, j], [-j, 0]],
j = 1..6, discretised by torch.matrix_exp(2 pi / 8 * G)). B is A's descriptions steered by a
known power plus noise, shuffled, so the matchers have a rotation to find. Keypoints passed to
the official matchers are (index, 0), so their returned keypoints give the match indices.
The top-level imports the official modules need and never use here (cv2, torchvision, PIL,
einops) are stubbed. Files: .npy (float32 / int64); meta.json.
"""
import argparse
import json
import math
import os
import sys
import tempfile
import types

import numpy as np
import torch

N, M, D, SEED = 240, 200, 64, 7


def stub_modules():
    files = {
        "cv2.py": "",
        "einops.py": "def rearrange(*a, **k):\n    raise NotImplementedError\n",
        "PIL/__init__.py": "",
        "PIL/Image.py": "def open(*a, **k):\n    raise NotImplementedError\n",
        "torchvision/__init__.py": "",
        "torchvision/transforms/__init__.py": "class _X:\n    pass\nResize = Normalize = ToTensor = Compose = _X\n",
        "torchvision/transforms/functional.py": "class InterpolationMode:\n    BICUBIC = 'bicubic'\n    BILINEAR = 'bilinear'\n",
    }
    d = tempfile.mkdtemp(prefix="steerer_stubs_")
    stubbed = []
    for rel, text in files.items():
        top = rel.split("/")[0].replace(".py", "")
        try:
            __import__(top)
            continue
        except ImportError:
            pass
        if top not in stubbed:
            stubbed.append(top)
        p = os.path.join(d, rel)
        os.makedirs(os.path.dirname(p), exist_ok=True)
        open(p, "w").write(text)
    sys.path.insert(0, d)
    return stubbed


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steerers", required=True)
    ap.add_argument("--dedode", required=True)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..",
                                                  "src/dedode/feature/testdata/steerers"))
    a = ap.parse_args()
    stubbed = stub_modules()
    pkg = types.ModuleType("DeDoDe")  # skip DeDoDe/__init__ (model zoo)
    pkg.__path__ = [os.path.join(os.path.abspath(a.dedode), "DeDoDe")]
    sys.modules["DeDoDe"] = pkg
    sys.path.insert(0, os.path.abspath(a.steerers))
    from rotation_steerers.steerers import DiscreteSteerer
    from rotation_steerers.matchers.max_similarity import MaxSimilarityMatcher
    from rotation_steerers.matchers.max_matches import MaxMatchesMatcher, SubsetMatcher

    torch.manual_seed(SEED)
    np.random.seed(SEED)
    c4 = torch.block_diag(*(torch.tensor([[0., 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]])
                            for _ in range(D // 4)))
    q = D // 14
    so2_lie = torch.block_diag(torch.zeros([D - 12 * q, D - 12 * q]),
                               *(torch.tensor([[0., j], [-j, 0]]) for j in range(1, 7) for _ in range(q)))
    so2 = torch.matrix_exp(2 * math.pi / 8 * so2_lie)
    out = {}
    base = torch.randn(N, D)
    kA = torch.stack([torch.arange(N, dtype=torch.float32), torch.zeros(N)], -1)[None]
    kB = torch.stack([torch.arange(M, dtype=torch.float32), torch.zeros(M)], -1)[None]
    out["A"] = base
    out["c4_step"], out["so2_step"] = c4, so2
    out["c4_steered_3"] = DiscreteSteerer(c4).steer_descriptions(base[None], steerer_power=3)[0]
    for name, gen, order, power in (("c4", c4, 4, 2), ("so2", so2, 8, 3)):
        steerer = DiscreteSteerer(gen)
        perm = torch.randperm(M)
        B = steerer.steer_descriptions(base[N - M:][None], steerer_power=power)[0]
        B = (B + 2.5 * torch.randn(M, D))[perm]
        out[name + "_B"] = B
        kw = dict(normalize=True, inv_temp=20, threshold=0.01)
        mA, mB, _ = MaxSimilarityMatcher(steerer_order=order, steerer=steerer).match(kA, base[None], kB, B[None], **kw)
        out[name + "_maxsim"] = torch.stack([mA[:, 0], mB[:, 0]], -1).long()
        mm = MaxMatchesMatcher(steerer_order=order, steerer=steerer)
        out[name + "_maxmatches_power"] = torch.tensor([mm.match(kA, base[None], kB, B[None], rot_est=True, **kw)])
        mA, mB, _ = mm.match(kA, base[None], kB, B[None], **kw)
        out[name + "_maxmatches"] = torch.stack([mA[:, 0], mB[:, 0]], -1).long()
        # subset: record the draws (np.random.choice) so the port can replay them.
        draws = []
        choice = np.random.choice

        def recording_choice(*args, **kwargs):
            r = choice(*args, **kwargs)
            draws.append(r)
            return r
        np.random.choice = recording_choice
        sub = SubsetMatcher(steerer_order=order, steerer=steerer, subset_size=60)
        mA, mB, _ = sub.match(kA, base[None], kB, B[None], **kw)
        np.random.choice = choice
        out[name + "_subset_a"] = torch.from_numpy(draws[0]).long()
        out[name + "_subset_b"] = torch.from_numpy(draws[1]).long()
        out[name + "_subset"] = torch.stack([mA[:, 0], mB[:, 0]], -1).long()
    os.makedirs(a.out, exist_ok=True)
    for k, v in out.items():
        np.save(os.path.join(a.out, k + ".npy"), v.detach().numpy())
    meta = {"rotation_steerers_commit": "b2becd5", "dedode_commit": "6d15618", "N": N, "M": M, "D": D,
            "seed": SEED, "stubbed_modules": stubbed, "torch": torch.__version__,
            "counts": {k: list(v.shape) for k, v in out.items()}}
    json.dump(meta, open(os.path.join(a.out, "meta.json"), "w"), indent=1)
    print(json.dumps(meta["counts"]))


if __name__ == "__main__":
    main()
