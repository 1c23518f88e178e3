"""torch tensors in, torch tensors out (when torch is importable), the kornia shape, and
official-shaped objects from a state_dict."""
import numpy as np
import pytest

import dedode_cpp

torch = pytest.importorskip("torch")


def test_torch_images_give_torch_features(s_extractor, image_a):
    rgb = dedode_cpp.read_image(image_a)
    chw = torch.from_numpy(rgb).permute(2, 0, 1).float() / 255  # torchvision's layout
    f = s_extractor.extract(chw, num_keypoints=1000)
    assert isinstance(f.keypoints, torch.Tensor) and f.keypoints.dtype == torch.float32
    g = s_extractor.extract(rgb.astype(np.float32) / 255, num_keypoints=1000)
    np.testing.assert_array_equal(f.keypoints.numpy(), g.keypoints)
    h = s_extractor.extract(chw[None], num_keypoints=1000)  # (1, 3, H, W)
    np.testing.assert_array_equal(h.descriptions.numpy(), g.descriptions)
    r = s_extractor.matcher("dual-softmax").match(f, s_extractor.extract(chw, num_keypoints=1000))
    assert isinstance(r.indices, torch.Tensor) and len(r) > 900  # an image against itself


def test_tensor_subclasses_are_tensors(s_extractor, image_a):
    # torchvision's tv_tensors.Image and the like live in other modules: still tensors.
    class Image(torch.Tensor):
        pass

    Image.__module__ = "torchvision.tv_tensors._image"
    rgb = dedode_cpp.read_image(image_a)
    chw = (torch.from_numpy(rgb).permute(2, 0, 1).float() / 255).as_subclass(Image)
    f = s_extractor.extract(chw, num_keypoints=500)
    g = s_extractor.extract(rgb.astype(np.float32) / 255, num_keypoints=500)
    assert isinstance(f.keypoints, torch.Tensor)
    np.testing.assert_array_equal(f.keypoints.numpy(), g.keypoints)


def test_official_shape_with_torch_and_a_state_dict(reference):
    sd = torch.load(reference / "detector_L_random.pth", map_location="cpu")
    det = dedode_cpp.dedode_detector_L(weights=sd)
    x = torch.from_numpy(np.load(reference / "input_A.npy"))
    out = det.detect({"image": x}, num_keypoints=256)
    assert isinstance(out["keypoints"], torch.Tensor) and out["keypoints"].shape == (1, 256, 2)
    by_path = dedode_cpp.dedode_detector_L(weights=str(reference / "detector_L_random.pth"))
    np.testing.assert_array_equal(out["keypoints"].numpy(), by_path.detect({"image": x.numpy()}, 256)["keypoints"])
    desc = dedode_cpp.dedode_descriptor_B(weights=str(reference / "descriptor_B_random.pth"))
    d = desc.describe_keypoints({"image": x}, out["keypoints"])["descriptions"]
    assert isinstance(d, torch.Tensor) and d.shape == (1, 256, 256)
    ma, mb, ids = dedode_cpp.DualSoftMaxMatcher().match(out["keypoints"], d, out["keypoints"], d, normalize=True,
                                                        inv_temp=20, threshold=0.01)
    assert isinstance(ma, torch.Tensor) and len(ma) == 256  # every point matches itself
    torch.testing.assert_close(ma, mb)


def test_kornia_shape(image_a, image_b):
    dd = dedode_cpp.DeDoDe.from_pretrained(detector_weights="S", descriptor_weights="S")
    ims = [dedode_cpp.read_image(p)[:560, :700] for p in (image_a, image_b)]
    batch = torch.from_numpy(np.stack(ims)).permute(0, 3, 1, 2).float() / 255  # (2, 3, 560, 700)
    k, s, d = dd(batch, n=2000)
    assert k.shape == (2, 2000, 2) and s.shape == (2, 2000) and d.shape == (2, 2000, 128)
    assert isinstance(k, torch.Tensor)
    assert float(k[..., 0].max()) <= 700 and float(k[..., 1].max()) <= 560
    kn, sn = dd.detect(batch, n=2000)
    torch.testing.assert_close(dd.describe(batch, kn), d)
    torch.testing.assert_close(dedode_cpp.to_pixel_coords(kn, 560, 700), k)
    # keypoints=None: the dense grid, whose pixel under each keypoint holds its description.
    grid = dd.describe(batch[:1])
    assert isinstance(grid, torch.Tensor) and grid.shape == (1, 128, 560, 700)
    p = torch.floor(k[0]).long()
    torch.testing.assert_close(grid[0][:, p[:, 1], p[:, 0]].T, d[0], atol=5e-4, rtol=1e-3)
    # The same as the Extractor on the normalised tensor at its own size.
    ex = dedode_cpp.Extractor("S", "S", width=700, height=560)
    f = ex.extract(ims[0], num_keypoints=2000)
    assert np.isin(np.round(f.keypoints).astype(int)[:, 0], np.round(k[0].numpy()).astype(int)[:, 0]).mean() > 0.9
    lg = dedode_cpp.LightGlue("S")
    out = lg({"image0": {"keypoints": k[:1], "descriptors": d[:1], "image_size": torch.tensor([[700, 560]])},
              "image1": {"keypoints": k[1:], "descriptors": d[1:], "image": batch[1:]}})
    m = out["matches"][0]
    assert m.shape[1] == 2 and len(m) > 0 and out["stop"] >= 1
    assert (out["matches0"][0][m[:, 0]] == m[:, 1]).all() and (out["matches1"][0][m[:, 1]] == m[:, 0]).all()
    feats = [dedode_cpp.Features(k[i].numpy(), s[i].numpy(), d[i].numpy(), 700, 560) for i in range(2)]
    direct = dedode_cpp.Matcher("lightglue", lightglue="S", steerer="none").match(*feats)
    np.testing.assert_array_equal(m.numpy(), direct.indices)
