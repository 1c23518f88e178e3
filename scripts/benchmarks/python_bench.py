"""dedode_cpp against the official DeDoDe Python package (in a child process) on the same CPU
threads (docs/BENCHMARKS.md "Python"): detect + describe at 784x784 with 10k keypoints on
the fixture image and random-weight L + B checkpoints, through the official package's calls
(detect_from_path, describe_keypoints_from_path) on both sides, and the binding's own cost
(Python call time minus the C++ time of the same call: argument and result conversion, the
copy of a numpy image).

    /usr/bin/python3 scripts/benchmarks/python_bench.py --repo /path/to/Parskatt/DeDoDe \\
        --reference ../shared/fixtures/reference [--threads 2] [--runs 3]

The official code runs in a child process by default (`--official-process same`: first in
this one, as before 2026-12-21). Needs Debian's python3-torch and python3-torchvision for the official code, and dedode_cpp
importable (installed, or PYTHONPATH=build/python)."""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def official(repo, ref, runs):
    import torch

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_official import use_official_checkout

    use_official_checkout(repo)
    from DeDoDe import dedode_descriptor_B, dedode_detector_L

    det = dedode_detector_L(device="cpu", weights=torch.load(ref + "detector_L_random.pth", map_location="cpu"))
    desc = dedode_descriptor_B(device="cpu", weights=torch.load(ref + "descriptor_B_random.pth", map_location="cpu"))
    im, times = ref + "im_A.jpg", []
    for run in range(runs + 1):  # the first run warms up
        t0 = time.perf_counter()
        k = det.detect_from_path(im, num_keypoints=10_000)["keypoints"]
        desc.describe_keypoints_from_path(im, k)
        if run:
            times.append(time.perf_counter() - t0)
        print("official run %d: %.2f s" % (run, time.perf_counter() - t0), flush=True)
    return statistics.median(times)


def ours(ref, runs):
    import numpy as np

    import dedode_cpp

    det = dedode_cpp.dedode_detector_L(weights=ref + "detector_L_random.pth")
    desc = dedode_cpp.dedode_descriptor_B(weights=ref + "descriptor_B_random.pth")
    im = ref + "im_A.jpg"
    shaped = []
    for run in range(runs + 1):
        t0 = time.perf_counter()
        k = det.detect_from_path(im, num_keypoints=10_000)["keypoints"]
        desc.describe_keypoints_from_path(im, k)
        if run:
            shaped.append(time.perf_counter() - t0)
    # dedode's own API: one Extractor (detector + descriptor on one prepared image), from a
    # path and from a numpy array; overhead = Python wall time - C++ time of the call.
    ex = dedode_cpp.Extractor(ref + "detector_L_random.pth", ref + "descriptor_B_random.pth")
    rgb = dedode_cpp.read_image(im)
    res = {}
    for name, arg in (("path", im), ("numpy", rgb)):
        walls, overheads = [], []
        for run in range(runs + 1):
            t0 = time.perf_counter()
            f = ex.extract(arg)
            wall = time.perf_counter() - t0
            cpp = (f.timing["prepare_ms"] + f.timing["extract_ms"]) / 1000
            if run:
                walls.append(wall)
                overheads.append(wall - cpp)
        res[name] = (statistics.median(walls), statistics.median(overheads))
    assert f.descriptions.shape == (10_000, 256) and np.isfinite(f.descriptions).all()
    bf16 = dedode_cpp.Extractor(ref + "detector_L_random.pth", ref + "descriptor_B_random.pth", precision="bf16")
    walls = []
    for run in range(runs + 1):
        t0 = time.perf_counter()
        bf16.extract(im)
        if run:
            walls.append(time.perf_counter() - t0)
    res["bf16"] = (statistics.median(walls), None)
    return statistics.median(shaped), res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repo", required=True, help="checkout of Parskatt/DeDoDe (commit 6d15618)")
    ap.add_argument("--reference", required=True, help="../shared/fixtures/reference")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--skip-official", action="store_true", help="only dedode_cpp (the overhead numbers)")
    ap.add_argument("--json", help="also write the numbers here")
    ap.add_argument("--official-process", choices=("separate", "same"), default="separate",
                    help="run the official code in a child process (default: neither side inherits the other's "
                         "allocator, thread pool or page-cache state) or first in this one")
    ap.add_argument("--only-official", action="store_true", help=argparse.SUPPRESS)  # the child's mode
    a = ap.parse_args()
    ref = a.reference.rstrip("/") + "/"
    import torch

    torch.set_num_threads(a.threads)
    if a.only_official:
        print("OFFICIAL_S %.6f" % official(a.repo, ref, a.runs), flush=True)
        return
    off = None
    if not a.skip_official and a.official_process == "separate":
        child = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--repo", a.repo, "--reference", ref,
                                  "--threads", str(a.threads), "--runs", str(a.runs), "--only-official"],
                                 stdout=subprocess.PIPE, text=True)
        for line in child.stdout:  # its progress as it comes
            sys.stdout.write(line)
            if line.startswith("OFFICIAL_S "):
                off = float(line.split()[1])
        if child.wait() != 0 or off is None:
            sys.exit("the official code's child process failed (exit %d)" % child.returncode)
    elif not a.skip_official:
        off = official(a.repo, ref, a.runs)  # first: before dedode's allocator
    import dedode_cpp

    dedode_cpp.set_num_threads(a.threads)
    assert torch.get_num_threads() == a.threads  # one libtorch, one setting
    shaped, res = ours(ref, a.runs)
    out = {"threads": a.threads, "runs": a.runs, "official_s": off,
           "official_process": None if a.skip_official else a.official_process, "dedode_cpp_official_shape_s": shaped,
           "extractor_path_s": res["path"][0], "extractor_path_overhead_s": res["path"][1],
           "extractor_numpy_s": res["numpy"][0], "extractor_numpy_overhead_s": res["numpy"][1]}
    print("detect + describe, 784x784, 10k keypoints, %d threads, median of %d runs:" % (a.threads, a.runs))
    if off:
        print("  official package (detect_from_path + describe_keypoints_from_path): %.2f s" % off)
    print("  dedode_cpp, the same two calls: %.3f s%s" % (shaped, " (%.1fx)" % (off / shaped) if off else ""))
    for name in ("path", "numpy"):
        wall, over = res[name]
        print("  dedode_cpp Extractor.extract(%s): %.3f s%s; binding overhead %.2f ms (%.2f%% of the call)" % (
            name, wall, " (%.1fx)" % (off / wall) if off else "", over * 1000, 100 * over / wall))
    wall = res["bf16"][0]
    out["extractor_path_bf16_s"] = wall
    print("  dedode_cpp Extractor(precision='bf16').extract(path): %.3f s%s" % (
        wall, " (%.1fx)" % (off / wall) if off else ""))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
