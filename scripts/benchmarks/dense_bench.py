"""Times dedode_cpp's dense outputs against extract on the random-weight L + B fixtures
(docs/BENCHMARKS.md *Dense outputs*): extract, extract + dense, and extract_dense (the
features and the maps from one pass of each network). Median of --runs after one warm-up."""
import argparse
import os
import statistics
import time

import dedode_cpp


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reference", required=True, help="../shared/fixtures/reference")
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    r = a.reference
    ex = dedode_cpp.Extractor(os.path.join(r, "detector_L_random.pth"), os.path.join(r, "descriptor_B_random.pth"))
    im = os.path.join(r, "im_A.jpg")
    ex.extract(im)

    def median_s(fn):
        times = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return statistics.median(times)

    rows = [
        ("extract", lambda: ex.extract(im)),
        ("extract + dense(descriptor=False)", lambda: (ex.extract(im), ex.dense(im, descriptor=False))),
        ("extract_dense(descriptor=False)", lambda: ex.extract_dense(im, descriptor=False)),
        ("extract + dense()", lambda: (ex.extract(im), ex.dense(im))),
        ("extract_dense()", lambda: ex.extract_dense(im)),
    ]
    for name, fn in rows:
        print("%-36s %.2f s" % (name, median_s(fn)), flush=True)


if __name__ == "__main__":
    main()
