"""C++ errors reach Python as exceptions with the C++ message, never as an abort."""
import io
import os
import pickle
import zipfile

import numpy as np
import pytest

import dedode_cpp


def test_missing_image_is_file_not_found(s_extractor, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.jpg: image file not found"):
        s_extractor.extract(str(tmp_path / "nope.jpg"))


def test_missing_official_weights_name_the_url(tmp_path, monkeypatch):
    monkeypatch.setenv("DEDODE_WEIGHTS_DIR", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="releases/download/v2/dedode_detector_L_v2.pth"):
        dedode_cpp.dedode_detector_L()
    with pytest.raises(FileNotFoundError, match="searched"):
        dedode_cpp.Extractor(str(tmp_path / "missing.pth"), None)


def test_bad_options_are_value_errors():
    with pytest.raises(ValueError, match="inference size"):
        dedode_cpp.Extractor("S", "S", width=4)
    with pytest.raises(ValueError, match="device"):
        dedode_cpp.Extractor("S", "S", device="tpu")
    with pytest.raises(ValueError, match="neither|both are None"):
        dedode_cpp.Extractor(None, None)
    with pytest.raises(ValueError, match="dual-softmax"):
        dedode_cpp.Matcher("nearest")
    with pytest.raises(ValueError, match=r"threshold must be in \[0, 1\)"):
        dedode_cpp.Matcher("dual-softmax", threshold=1.5)


def test_num_keypoints_beyond_the_image(s_extractor):
    with pytest.raises(ValueError, match="exceeds"):
        s_extractor.extract(np.zeros((64, 64), np.uint8), num_keypoints=10**7)


def test_wrong_network_file(reference):
    # A descriptor checkpoint given as a detector: the strict loader names the keys.
    with pytest.raises(RuntimeError):
        dedode_cpp.Extractor(str(reference / "descriptor_B_random.pth"), None)


def _torch_zip(path, payload):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("archive/data.pkl", payload)
        z.writestr("archive/version", "3\n")


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch /tmp/dedode_cpp_pwned",))


def test_hostile_checkpoint_is_refused_not_run(tmp_path):
    evil = tmp_path / "evil.pth"
    _torch_zip(evil, pickle.dumps({"x": _Evil()}, protocol=2))
    if os.path.exists("/tmp/dedode_cpp_pwned"):
        os.remove("/tmp/dedode_cpp_pwned")
    with pytest.raises(RuntimeError, match="posix|system|refused|not allowed|GLOBAL"):
        dedode_cpp.Extractor(str(evil), None)
    assert not os.path.exists("/tmp/dedode_cpp_pwned")
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"\x00" * 100)
    with pytest.raises(RuntimeError):
        dedode_cpp.Extractor(str(junk), None)
    broken = tmp_path / "broken.pth"
    buf = io.BytesIO()
    _torch_zip(buf, b"\x80\x02}q\x00(X\x01")  # truncated pickle
    broken.write_bytes(buf.getvalue())
    with pytest.raises(RuntimeError):
        dedode_cpp.Extractor(str(broken), None)


def test_matcher_input_checks(s_extractor, image_a):
    f = s_extractor.extract(image_a, num_keypoints=100)
    m = dedode_cpp.Matcher("dual-softmax")
    bad = dedode_cpp.Features(f.keypoints[:50], f.scores, f.descriptions, f.width, f.height)
    with pytest.raises(ValueError, match="rows"):
        m.match(bad, f)
    other_dim = dedode_cpp.Features(f.keypoints, f.scores, f.descriptions[:, :64], f.width, f.height)
    with pytest.raises(ValueError, match="dimensions"):
        m.match(other_dim, f)
    nan = dedode_cpp.Features(f.keypoints.copy(), f.scores, f.descriptions, f.width, f.height)
    nan.keypoints[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        m.match(nan, f)
    with pytest.raises(TypeError):
        m.match({"keypoints": f.keypoints}, f)
    lg = s_extractor.matcher("lightglue")
    with pytest.raises(ValueError):
        lg.match(other_dim, other_dim)  # LightGlue-S takes 128-d descriptions


def test_a_bad_steerer_is_refused_when_the_matcher_is_made():
    with pytest.raises(ValueError, match="C5"):
        dedode_cpp.Matcher("dual-softmax", steerer="C5")


def test_a_zero_description_row_leaves_the_other_matches(s_extractor, image_a):
    # describe() at a point outside the image gives a zero row; the official x / x.norm()
    # made it NaN, which emptied the whole match.
    f = s_extractor.extract(image_a, num_keypoints=300)
    m = dedode_cpp.Matcher("dual-softmax")
    n = len(m.match(f, f))
    d = f.descriptions.copy()
    d[5] = 0
    zero = dedode_cpp.Features(f.keypoints, f.scores, d, f.width, f.height)
    assert len(m.match(zero, f)) >= n - 2
    d[6, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or infinit"):
        m.match(dedode_cpp.Features(f.keypoints, f.scores, d, f.width, f.height), f)
