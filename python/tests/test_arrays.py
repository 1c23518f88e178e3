"""numpy inputs: dtypes, layouts and channel counts give the same features as the file."""
import numpy as np
import pytest

import dedode_cpp


@pytest.fixture(scope="module")
def rgb(image_a):
    return dedode_cpp.read_image(image_a)


@pytest.fixture(scope="module")
def from_file(s_extractor, image_a):
    return s_extractor.extract(image_a, num_keypoints=3000)


def _same(f, g):
    np.testing.assert_array_equal(f.keypoints, g.keypoints)
    np.testing.assert_array_equal(f.descriptions, g.descriptions)
    assert (f.width, f.height) == (g.width, g.height)


def test_read_image_is_rgb_uint8(rgb):
    assert rgb.dtype == np.uint8 and rgb.shape == (1185, 1600, 3) and rgb.flags.c_contiguous


def test_uint8_rgb_array_equals_the_file(s_extractor, rgb, from_file):
    _same(s_extractor.extract(rgb, num_keypoints=3000), from_file)


def test_non_contiguous_and_bgr_views(s_extractor, rgb, from_file):
    bgr_view = rgb[:, :, ::-1]  # negative stride, as cv2.imread(...)[..., ::-1] would be
    assert not bgr_view.flags.c_contiguous
    _same(s_extractor.extract(bgr_view, num_keypoints=3000, bgr=True), from_file)
    fortran = np.asfortranarray(rgb)
    _same(s_extractor.extract(fortran, num_keypoints=3000), from_file)
    padded = np.zeros((rgb.shape[0], rgb.shape[1] * 2, 3), np.uint8)
    padded[:, ::2] = rgb
    _same(s_extractor.extract(padded[:, ::2], num_keypoints=3000), from_file)


def test_rgba_and_grey(s_extractor, rgb, from_file):
    rgba = np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 7, np.uint8)], -1)
    _same(s_extractor.extract(rgba, num_keypoints=3000), from_file)
    grey = rgb[:, :, 1].copy()
    g2 = s_extractor.extract(grey, num_keypoints=3000)
    g3 = s_extractor.extract(np.repeat(grey[:, :, None], 3, -1), num_keypoints=3000)
    _same(g2, g3)
    _same(s_extractor.extract(grey[:, :, None], num_keypoints=3000), g2)


def test_sixteen_bit_and_float(s_extractor, rgb, from_file):
    # uint16 and float images are resampled in double precision (io/image.h), 8-bit with
    # PIL's fixed point: the same image gives nearly the same features.
    def overlap(f):
        a = {tuple(p) for p in np.round(from_file.keypoints).astype(int)}
        return np.mean([tuple(p) in a for p in np.round(f.keypoints).astype(int)])

    f16 = s_extractor.extract(rgb.astype(np.uint16) * 257, num_keypoints=3000)
    ff = s_extractor.extract(rgb.astype(np.float32) / 255, num_keypoints=3000)
    fd = s_extractor.extract(rgb.astype(np.float64) / 255, num_keypoints=3000)
    assert overlap(f16) > 0.9 and overlap(ff) > 0.9
    _same(ff, fd)
    _same(f16, s_extractor.extract(rgb.astype(np.uint16) * 257, num_keypoints=3000))


def test_bad_arrays(s_extractor, rgb):
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        s_extractor.extract(rgb.astype(np.float32))  # 0-255 floats
    nan = rgb.astype(np.float32) / 255
    nan[3, 3, 0] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        s_extractor.extract(nan)
    with pytest.raises(TypeError, match="int32"):
        s_extractor.extract(rgb.astype(np.int32))
    with pytest.raises(ValueError, match="shape"):
        s_extractor.extract(np.zeros((32, 32, 2), np.uint8))
    with pytest.raises(ValueError, match="shape"):
        s_extractor.extract(np.zeros((2, 32, 32, 3), np.uint8))
    with pytest.raises(ValueError, match="minimum side"):
        s_extractor.extract(np.zeros((4, 32, 3), np.uint8))
    with pytest.raises(TypeError):
        s_extractor.extract(object())
    with pytest.raises(TypeError):
        s_extractor.extract(12)


def test_equal_dtypes_of_other_objects_and_byte_orders(s_extractor, rgb, from_file):
    # An array that went through pickle (multiprocessing, DataLoader workers) carries a dtype
    # equal to numpy's uint8 but another object; big-endian 16-bit arrays (PIL's I;16B) have
    # an equal kind and size. Both are images like any other.
    import pickle

    unpickled = pickle.loads(pickle.dumps(rgb))
    _same(s_extractor.extract(unpickled, num_keypoints=3000), from_file)
    little = rgb.astype(np.uint16) * 257
    _same(s_extractor.extract(little.astype(">u2"), num_keypoints=3000),
          s_extractor.extract(little, num_keypoints=3000))


def test_float_images_out_of_range_are_refused_when_drawn_or_written(rgb, tmp_path):
    small = np.ascontiguousarray(rgb[:64, :64])
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        dedode_cpp.write_image(str(tmp_path / "o.png"), small.astype(np.float32))  # 0-255 floats
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        k = np.zeros((1, 2), np.float32)
        dedode_cpp.draw_matches(small.astype(np.float32), k, small, k)
    dedode_cpp.write_image(str(tmp_path / "o.png"), small.astype(np.float32) / 255)
    np.testing.assert_array_equal(dedode_cpp.read_image(str(tmp_path / "o.png")), small)


def test_outputs_are_zero_copy_views_that_own_their_memory(s_extractor, rgb):
    f = s_extractor.extract(rgb, num_keypoints=500)
    k = f.keypoints
    assert k.flags.c_contiguous and not k.flags.owndata  # a view of the C++ tensor
    del f
    assert np.isfinite(k).all() and k.shape == (500, 2)  # still valid: the array holds the tensor


def test_describe_given_keypoints(s_extractor, image_a, from_file):
    d = s_extractor.describe(image_a, from_file.keypoints[:100])
    np.testing.assert_allclose(d, from_file.descriptions[:100], atol=1e-3)  # px -> normalised round trip
    assert s_extractor.describe(image_a, np.zeros((0, 2), np.float32)).shape == (0, 128)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        s_extractor.describe(image_a, np.zeros((5, 3), np.float32))


def test_dense_outputs(s_extractor, image_a):
    """Extractor.dense: the maps at the inference size, the score map their softmax, the
    grid a zero-copy strided view whose samples at keypoints are extract's descriptions."""
    ex = dedode_cpp.Extractor("S", "S", width=320, height=256, num_keypoints=500)
    d = ex.dense(image_a)
    assert d.shape == (256, 320) and d.logits.shape == d.score_map.shape == (256, 320)
    assert d.descriptions.shape == (128, 256, 320) and d.descriptions.dtype == np.float32
    assert d.descriptions.strides == (4, 320 * 128 * 4, 128 * 4)  # a view of the channels-last C++ grid
    z = d.logits.astype(np.float64)
    np.testing.assert_allclose(d.score_map, np.exp(z - z.max()) / np.exp(z - z.max()).sum(), rtol=1e-4, atol=1e-12)
    f = ex.extract(image_a)
    # Top keypoints sit at score-map maxima after the coverage reweighting: the best one is
    # among the highest-scoring pixels of the raw map too.
    w, h = f.width, f.height
    px = np.floor(f.keypoints[:, 0] * 320 / w).astype(int), np.floor(f.keypoints[:, 1] * 256 / h).astype(int)
    assert d.score_map[px[1], px[0]].mean() > 5 * d.score_map.mean()
    only = ex.dense(image_a, descriptor=False)
    assert only.descriptions is None
    np.testing.assert_array_equal(only.logits, d.logits)
    with pytest.raises(ValueError, match="nothing to compute"):
        dedode_cpp.Extractor("S", None, width=64, height=64).dense(image_a, detector=False)


def test_extract_dense_is_extract_and_dense_in_one_pass(image_a):
    """Extractor.extract_dense: extract's keypoints and scores, dense's maps and grid, and
    descriptions sampled from that grid (within 1e-4 of extract's); single scale only."""
    ex = dedode_cpp.Extractor("S", "S", width=320, height=256, num_keypoints=500)
    f, d = ex.extract_dense(image_a)
    f0, d0 = ex.extract(image_a), ex.dense(image_a)
    np.testing.assert_array_equal(f.keypoints, f0.keypoints)
    np.testing.assert_array_equal(f.scores, f0.scores)
    np.testing.assert_allclose(f.descriptions, f0.descriptions, atol=1e-4)
    for k in ("logits", "score_map", "descriptions"):
        np.testing.assert_array_equal(getattr(d, k), getattr(d0, k))
    f100, _ = ex.extract_dense(image_a, num_keypoints=100, detector=False)
    np.testing.assert_array_equal(f100.keypoints, ex.extract(image_a, num_keypoints=100).keypoints)
    f1, d1 = ex.extract_dense(image_a, descriptor=False)
    assert d1.descriptions is None
    np.testing.assert_array_equal(f1.descriptions, f0.descriptions)  # sampled inside the engine, as extract
    with pytest.raises(ValueError, match="single-scale"):
        dedode_cpp.Extractor("S", "S", width=64, height=64, num_keypoints=50, scales=(1, 0.5)).extract_dense(image_a)
