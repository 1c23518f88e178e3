"""The official package's shape against the official code's outputs (fixtures/reference:
random-weight L and B checkpoints, inputs, keypoints, descriptions, matches)."""
import numpy as np

import dedode_cpp


def test_detector_l_detect_equals_official(reference):
    det = dedode_cpp.dedode_detector_L(weights=str(reference / "detector_L_random.pth"))
    for side in "AB":
        x = np.load(reference / ("input_%s.npy" % side))
        out = det.detect({"image": x}, num_keypoints=2048)
        want_k = np.load(reference / ("detector_L_keypoints_%s.npy" % side))
        want_c = np.load(reference / ("detector_L_confidence_%s.npy" % side))
        assert out["keypoints"].shape == want_k.shape == (1, 2048, 2)
        assert out["confidence"].shape == want_c.shape
        # The same top-k pixels (>= 99%: the fp32 Winograd encoder reorders near-ties, as the
        # C++ FusedNetShared tests accept) with the same confidence at each of them.
        def pix(k):
            p = np.floor(dedode_cpp.to_pixel_coords(k[0], 256, 320)).astype(np.int64)
            return p[:, 1] * 320 + p[:, 0]
        got_p, want_p = pix(out["keypoints"]), pix(want_k)
        assert np.isin(want_p, got_p).mean() >= 0.99
        common, gi, wi = np.intersect1d(got_p, want_p, return_indices=True)
        np.testing.assert_allclose(out["confidence"][0][gi], want_c[0][wi], rtol=2e-3)
        assert (np.diff(out["confidence"][0]) <= 0).all()  # descending, as top-k


def test_descriptor_b_describe_equals_official(reference):
    desc = dedode_cpp.dedode_descriptor_B(weights=str(reference / "descriptor_B_random.pth"))
    for side in "AB":
        x = np.load(reference / ("input_%s.npy" % side))
        k = np.load(reference / ("detector_L_keypoints_%s.npy" % side))
        d = desc.describe_keypoints({"image": x}, k)["descriptions"]
        want = np.load(reference / ("descriptor_B_descriptions_%s.npy" % side))
        assert d.shape == want.shape == (1, 2048, 256)
        np.testing.assert_allclose(d, want, atol=2e-4, rtol=1e-3)


def test_dual_softmax_matcher_equals_official(reference):
    da, db = np.load(reference / "matcher_desc_A.npy"), np.load(reference / "matcher_desc_B.npy")
    # Keypoints that encode their own index, so matches_A / matches_B give back (i, j).
    ka = np.stack([np.arange(da.shape[1]), np.zeros(da.shape[1])], -1)[None].astype(np.float32)
    kb = np.stack([np.arange(db.shape[1]), np.zeros(db.shape[1])], -1)[None].astype(np.float32)
    m = dedode_cpp.DualSoftMaxMatcher()
    for inv_temp, thr, name in [(20, 0.01, "invtemp20_thr0.01"), (20, 0.1, "invtemp20_thr0.1"),
                                (5, 0.001, "invtemp5_thr0.001")]:
        want = np.load(reference / ("matcher_matches_%s.npy" % name))
        ma, mb, ids = m.match(ka, da, kb, db, normalize=True, inv_temp=inv_temp, threshold=thr)
        got = np.stack([ma[:, 0], mb[:, 0]], -1).astype(np.int64)
        np.testing.assert_array_equal(got.reshape(-1, 2), want.reshape(-1, 2))
        assert (ids == 0).all()


def test_to_pixel_coords_is_the_official_convention():
    x = np.array([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]], np.float32)
    np.testing.assert_allclose(dedode_cpp.to_pixel_coords(x, 100, 200), [[0, 0], [200, 100], [100, 50]])
    np.testing.assert_allclose(dedode_cpp.to_normalized_coords(dedode_cpp.to_pixel_coords(x, 100, 200), 100, 200), x)


def test_read_image_and_detect_from_path_agree(reference, image_a):
    det = dedode_cpp.dedode_detector_L(weights=str(reference / "detector_L_random.pth"))
    x = det.read_image(image_a, H=256, W=320)
    assert x.shape == (1, 3, 256, 320) and x.dtype == np.float32
    # read_image is the official preprocessing: the fixture input is im_A at 320x256.
    np.testing.assert_allclose(x, np.load(reference / "input_A.npy"), atol=1e-5)
    a = det.detect_from_path(image_a, num_keypoints=512, H=256, W=320)
    b = det.detect({"image": x}, num_keypoints=512)
    np.testing.assert_array_equal(a["keypoints"], b["keypoints"])


def test_dense_outputs_equal_official(reference):
    """detect_dense / forward (the logits) and the descriptor's forward (the grid) against the
    official code's dense outputs; the grid sampled at keypoints is describe_keypoints."""
    det = dedode_cpp.dedode_detector_L(weights=str(reference / "detector_L_random.pth"))
    x = np.concatenate([np.load(reference / "input_A.npy"), np.load(reference / "input_B.npy")])
    want = np.load(reference / "detector_L_logits.npy")
    logits = det.detect_dense({"image": x})["dense_keypoint_logits"]
    assert logits.shape == want.shape == (2, 1, 256, 320) and logits.dtype == np.float32
    np.testing.assert_allclose(logits, want, atol=1e-3)
    assert want.std() > 0.1
    np.testing.assert_array_equal(det({"image": x})["keypoint_logits"], logits)  # __call__ is forward
    # The official forward also takes a pair as {"im_A", "im_B"} (stacked A then B).
    np.testing.assert_array_equal(det.forward({"im_A": x[:1], "im_B": x[1:]})["keypoint_logits"], logits)
    desc = dedode_cpp.dedode_descriptor_B(weights=str(reference / "descriptor_B_random.pth"))
    grid = desc({"image": x[:1]})["description_grid"]
    assert grid.shape == (1, 256, 256, 320)
    np.testing.assert_allclose(grid[:, :, ::32, ::40], np.load(reference / "descriptor_B_grid_A_8x8.npy"), atol=1e-3)
    # Sampling the grid at the centre of pixel (i, j) reads that pixel exactly.
    k = np.load(reference / "detector_L_keypoints_A.npy")
    d = desc.describe_keypoints({"image": x[:1]}, k)["descriptions"][0]
    p = np.floor(dedode_cpp.to_pixel_coords(k[0], 256, 320)).astype(np.int64)
    np.testing.assert_allclose(d, grid[0][:, p[:, 1], p[:, 0]].T, atol=1e-4)


def test_detect_from_path_dense(reference, image_a):
    det = dedode_cpp.dedode_detector_L(weights=str(reference / "detector_L_random.pth"))
    out = det.detect_from_path(image_a, H=256, W=320, dense=True)
    np.testing.assert_allclose(out["dense_keypoint_logits"], np.load(reference / "detector_L_logits.npy")[:1],
                               atol=1e-3)
