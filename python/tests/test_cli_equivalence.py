"""dedode_cpp gives what the `dedode` CLI gives on the same image (bundled S)."""
import subprocess

import numpy as np
import pytest

import dedode_cpp


def test_extract_equals_cli_detect(cli, image_a, s_extractor, tmp_path):
    out, desc = tmp_path / "k.npy", tmp_path / "d.npy"
    subprocess.run([cli, "detect", image_a, "--detector", "S", "--descriptor", "S", "-o", str(out),
                    "--descriptions-out", str(desc)], check=True, capture_output=True)
    want = np.load(out)
    f = s_extractor.extract(image_a)
    assert f.keypoints.shape == (10000, 2) and f.descriptions.shape == (10000, 128)
    assert f.keypoints.dtype == np.float32 and f.descriptions.dtype == np.float32
    np.testing.assert_array_equal(f.keypoints, want[:, :2])
    np.testing.assert_array_equal(f.scores, want[:, 2])
    np.testing.assert_array_equal(f.descriptions, np.load(desc))


def test_match_equals_cli_match(cli, image_a, image_b, s_extractor, tmp_path):
    for matcher in ("dual-softmax", "lightglue"):
        out = tmp_path / ("m_%s.npy" % matcher)
        subprocess.run([cli, "match", image_a, image_b, "--detector", "S", "--descriptor", "S", "--matcher", matcher,
                        "-o", str(out)], check=True, capture_output=True)
        want = np.load(out)  # K x 5: x_a, y_a, x_b, y_b, score
        fa, fb = s_extractor.extract(image_a), s_extractor.extract(image_b)
        r = s_extractor.matcher(matcher).match(fa, fb)
        assert len(r) == len(want) > 0, matcher
        np.testing.assert_array_equal(r.points_a, want[:, 0:2])
        np.testing.assert_array_equal(r.points_b, want[:, 2:4])
        np.testing.assert_allclose(r.scores, want[:, 4], rtol=1e-6)


def test_match_images_runs_the_default_pipeline(image_a, image_b):
    fa, fb, r = dedode_cpp.match_images(image_a, image_b, detector="S", descriptor="S", num_keypoints=2000)
    assert len(fa) == len(fb) == 2000
    assert r.indices.dtype == np.int64 and r.indices.shape[1] == 2 and len(r) > 50
    assert (np.diff(r.indices[:, 0]) > 0).all()  # one match per keypoint of a, sorted
    np.testing.assert_array_equal(r.points_a, fa.keypoints[r.indices[:, 0]])


def test_pyramid_match_equals_cli_match(cli, image_a, image_b, tmp_path):
    """Extractor(scales=...) + Matcher give `dedode match --scales` (levels chosen the same)."""
    out = tmp_path / "m.json"
    subprocess.run([cli, "match", image_a, image_b, "--detector", "S", "--descriptor", "S", "--matcher",
                    "dual-softmax", "--steerer", "none", "-n", "2000", "--scales", "1,0.5", "-o", str(out)],
                   check=True, capture_output=True)
    import json

    want = json.loads(out.read_text())
    ex = dedode_cpp.Extractor("S", "S", num_keypoints=2000, scales=(1, 0.5))
    fa, fb = ex.extract(image_a), ex.extract(image_b)
    assert fa.keypoint_scales is not None and len(fa) == 4000
    np.testing.assert_array_equal(np.unique(fa.keypoint_scales), np.array([0.5, 1.0], np.float32))
    r = ex.matcher("dual-softmax", steerer="none").match(fa, fb)
    assert r.levels == tuple(want["levels"])
    assert len(r) == want["num_matches"] > 0
    np.testing.assert_array_equal(r.indices, np.array(want["indices"], np.int64))
    # Single-scale features have no levels.
    assert dedode_cpp.Extractor("S", "S", num_keypoints=100).extract(image_a).keypoint_scales is None


def test_match_pairs_reads_the_steerer_an_h5py_user_wrote(cli, image_a, image_b, tmp_path):
    """features.h5's steerer record (docs/INTEROP.md): extract writes a fixed-length string;
    match-pairs --steerer auto also reads h5py's variable-length str and never loads a path."""
    h5py = pytest.importorskip("h5py")
    import shutil
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    shutil.copy(image_a, imgs / "a.jpg")
    shutil.copy(image_b, imgs / "b.jpg")
    feats = tmp_path / "f.h5"
    subprocess.run([cli, "extract", str(imgs), "-o", str(feats), "--detector", "S", "--descriptor", "S",
                    "--size", "160x128", "-n", "200"], check=True, capture_output=True)
    with h5py.File(feats, "r") as f:
        assert f["a.jpg/descriptors"].attrs["steerer"] == b"SO2:8"

    def run(*extra):
        return subprocess.run([cli, "match-pairs", "--features", str(feats), "--pairs", "exhaustive",
                               "-o", str(tmp_path / "m.h5"), *extra], capture_output=True, text=True)

    def record(value):  # on both images: a file whose images record different steerers is refused
        with h5py.File(feats, "r+") as f:
            for name in ("a.jpg", "b.jpg"):
                f[name + "/descriptors"].attrs["steerer"] = value  # h5py: a variable-length UTF-8 string

    with h5py.File(feats, "r+") as f:
        f["a.jpg/descriptors"].attrs["steerer"] = "C4"
    r = run("--steerer", "auto")
    assert r.returncode != 0 and "mixes descriptors" in r.stderr, r.stderr
    record("C4")
    r = run("--steerer", "auto")
    assert r.returncode == 0 and "steerer C4" in r.stderr, r.stderr
    record(str(tmp_path / "evil.pth"))
    r = run("--steerer", "auto")
    assert r.returncode != 0 and "not C4, SO2[:order] or none" in r.stderr, r.stderr
    r = run("--steerer", "none")  # a bad record does not stop a run that names its steerer
    assert r.returncode == 0 and "ignored: --steerer none is named" in r.stderr, r.stderr
