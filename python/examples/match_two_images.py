#!/usr/bin/env python3
"""Match two images with dedode_cpp and draw the matches.

    python3 python/examples/match_two_images.py image_a.jpg image_b.jpg -o matches.png

Uses the official L v2 + B weights when they are found ($DEDODE_WEIGHTS_DIR, ~/.cache/dedode),
else the bundled model S with its LightGlue (a warning says so); --detector / --descriptor
pick others (paths, file names or aliases such as L, B, G, S, L-C4-v2, B-upright)."""
import argparse
import time

import numpy as np

import dedode_cpp


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("image_a")
    ap.add_argument("image_b")
    ap.add_argument("-o", "--output", default="matches.png", help="drawing (PNG / JPEG)")
    ap.add_argument("--detector", default="auto")
    ap.add_argument("--descriptor", default="auto")
    ap.add_argument("--matcher", default="auto", help="auto | dual-softmax | lightglue")
    ap.add_argument("-n", "--num-keypoints", type=int, default=10_000)
    ap.add_argument("--device", default="cpu", help="cpu | cuda[:N]")
    a = ap.parse_args()

    t0 = time.perf_counter()
    extractor = dedode_cpp.Extractor(a.detector, a.descriptor, num_keypoints=a.num_keypoints, device=a.device)
    matcher = extractor.matcher(a.matcher)
    t1 = time.perf_counter()
    fa, fb = extractor.extract(a.image_a), extractor.extract(a.image_b)
    t2 = time.perf_counter()
    m = matcher.match(fa, fb)
    t3 = time.perf_counter()
    print("%s\n%s" % (extractor, matcher))
    print("keypoints: %d (A), %d (B); matches: %d" % (len(fa), len(fb), len(m)))
    print("time [s]: load %.2f, extract both %.2f, match %.2f" % (t1 - t0, t2 - t1, t3 - t2))
    drawing = dedode_cpp.draw_matches(a.image_a, m.points_a, a.image_b, m.points_b,
                                      caption="%d matches (%s)" % (len(m), matcher.type))
    dedode_cpp.write_image(a.output, drawing)
    print("drawing: %s (%dx%d)" % (a.output, drawing.shape[1], drawing.shape[0]))
    np.save(a.output.rsplit(".", 1)[0] + "_matches.npy", np.hstack([m.points_a, m.points_b, m.scores[:, None]]))


if __name__ == "__main__":
    main()
