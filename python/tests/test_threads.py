"""One Extractor from several threads: the GIL is released and the results are the same."""
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import dedode_cpp


def test_threads_share_one_extractor(s_extractor, image_a, image_b):
    images = [image_a, image_b] * 3
    want = [s_extractor.extract(p, num_keypoints=2000) for p in images[:2]]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda p: s_extractor.extract(p, num_keypoints=2000), images))
    for i, g in enumerate(got):
        np.testing.assert_array_equal(g.keypoints, want[i % 2].keypoints)
        np.testing.assert_array_equal(g.descriptions, want[i % 2].descriptions)


def test_the_gil_is_released_while_networks_run(s_extractor, image_a):
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    t0 = time.perf_counter()
    s_extractor.extract(image_a)
    t1 = time.perf_counter()
    stop.set()
    t.join()
    during = [x for x in ticks if t0 < x < t1]
    # With the GIL held the counter would stall for the whole call; released, it ticks on.
    assert len(during) > 0.3 * (t1 - t0) / 0.0015, (len(during), t1 - t0)


def test_matcher_from_threads(s_extractor, image_a, image_b):
    fa, fb = s_extractor.extract(image_a, num_keypoints=1500), s_extractor.extract(image_b, num_keypoints=1500)
    m = dedode_cpp.Matcher("dual-softmax", descriptor="S")
    want = m.match(fa, fb)
    with ThreadPoolExecutor(3) as pool:
        for r in pool.map(lambda _: m.match(fa, fb), range(6)):
            np.testing.assert_array_equal(r.indices, want.indices)
