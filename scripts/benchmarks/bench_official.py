"""Times the official DeDoDe Python code on the fixture image and checkpoints, for the
side-by-side in docs/BENCHMARKS.md. The official code is not part of this repository:
pass a checkout of https://github.com/Parskatt/DeDoDe with --repo."""
import argparse
import os
import resource
import sys
import tempfile
import time


def use_official_checkout(repo):
    """Makes `import DeDoDe` load the official checkout at `repo` (einops, used only by the
    official training utilities, is stubbed when it is not installed)."""
    sys.path.insert(0, repo)
    try:
        import einops  # noqa: F401
    except ImportError:
        stub = tempfile.mkdtemp()
        with open(os.path.join(stub, "einops.py"), "w") as f:
            f.write("def rearrange(*a, **k):\n    raise NotImplementedError('einops is not installed')\n")
        sys.path.insert(0, stub)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repo", required=True, help="checkout of Parskatt/DeDoDe")
    ap.add_argument("--reference", required=True, help="../shared/fixtures/reference")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=2)
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    use_official_checkout(a.repo)
    from DeDoDe import dedode_descriptor_B, dedode_detector_L
    from DeDoDe.matchers.dual_softmax_matcher import DualSoftMaxMatcher

    R = a.reference.rstrip("/") + "/"
    det = dedode_detector_L(device="cpu", weights=torch.load(R + "detector_L_random.pth", map_location="cpu"))
    desc = dedode_descriptor_B(device="cpu", weights=torch.load(R + "descriptor_B_random.pth", map_location="cpu"))
    im = R + "im_A.jpg"
    for run in range(a.runs):
        t0 = time.perf_counter()
        k = det.detect_from_path(im, num_keypoints=10_000)["keypoints"]
        t1 = time.perf_counter()
        desc.describe_keypoints_from_path(im, k)
        t2 = time.perf_counter()
        print(f"run {run}: detect_from_path {t1 - t0:.2f} s, describe_keypoints_from_path {t2 - t1:.2f} s, "
              f"total {t2 - t0:.2f} s", flush=True)
    m = DualSoftMaxMatcher()
    da = torch.randn(1, 10000, 256)
    db = da[:, torch.randperm(10000)] + 0.3 * torch.randn(1, 10000, 256)
    for run in range(a.runs):
        t0 = time.perf_counter()
        m.match(k, da, k, db, normalize=True, inv_temp=20, threshold=0.01)
        print(f"match 10k x 10k: {time.perf_counter() - t0:.2f} s", flush=True)
    print("peak RSS MiB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


if __name__ == "__main__":
    main()
