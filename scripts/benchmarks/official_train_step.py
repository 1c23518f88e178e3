"""Peak memory and time of one training forward + backward of the official DeDoDe detector L
on the CPU, for the side-by-side with `dedode train detector` in docs/BENCHMARKS.md
(*Training, CPU*). The official code is not part of this repository: pass a checkout of
https://github.com/Parskatt/DeDoDe with --repo. The loss is a stand-in (a log-softmax over
the pixels, as the keypoint loss's): the activations kept for the backward pass are what
costs memory, and they are the networks', not the loss's."""
import argparse
import os
import resource
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_official import use_official_checkout  # noqa: E402


def peak_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repo", required=True, help="checkout of Parskatt/DeDoDe")
    ap.add_argument("--reference", required=True, help="../shared/fixtures/reference")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--size", type=int, default=512, help="square training size")
    ap.add_argument("--images", type=int, default=2, help="images in the batch (2 per pair)")
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    use_official_checkout(a.repo)
    from DeDoDe import dedode_detector_L

    weights = torch.load(os.path.join(a.reference, "detector_L_random.pth"), map_location="cpu")
    det = dedode_detector_L(device="cpu", weights=weights)
    det.train()
    x = torch.randn(a.images, 3, a.size, a.size)
    t0 = time.perf_counter()
    logits = det({"image": x})["keypoint_logits"]
    print(f"forward: peak RSS {peak_mib():.0f} MiB", flush=True)
    loss = -logits.flatten(1).log_softmax(-1)[:, :1000].mean()
    loss.backward()
    print(f"forward + backward of {a.images} images at {a.size}x{a.size}: {time.perf_counter() - t0:.1f} s, "
          f"peak RSS {peak_mib():.0f} MiB")


if __name__ == "__main__":
    main()
