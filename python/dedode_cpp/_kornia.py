"""kornia's shape (kornia.feature.DeDoDe, kornia.feature.LightGlue), on dedode's engine.

DeDoDe.from_pretrained(detector_weights="L-C4-v2", descriptor_weights="G-upright") takes
kornia's weight names (and dedode's: paths, file names, S, auto); images are (B, 3, H, W)
floats in [0, 1] (ImageNet-normalised with apply_imagenet_normalization=False), run at their
own size as kornia does. Where H or W is not a multiple of 14, kornia zero-pads the image
for every network; dedode pads only for descriptor G (its DINOv2 needs it) and detects on
the image itself, so there kornia's keypoints near the right / bottom border can differ.
Outputs are torch tensors for torch inputs, numpy arrays otherwise."""
import numpy as np

from . import _core
from ._convert import dense_batch, is_torch, like, to_normalized_coords, to_numpy, to_pixel_coords

_MEAN = np.array([0.485, 0.456, 0.406], np.float32)[:, None, None]
_STD = np.array([0.229, 0.224, 0.225], np.float32)[:, None, None]


def _batch(images, apply_imagenet_normalization):
    a = to_numpy(images, np.float32)
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[1] != 3:
        raise ValueError("images: expected (B, 3, H, W), got shape %s" % (tuple(a.shape),))
    if apply_imagenet_normalization:
        a = (a - _MEAN) / _STD
    return np.ascontiguousarray(a, np.float32)


def _pad14(x):
    h, w = x.shape[2], x.shape[3]
    ph, pw = (-h) % 14, (-w) % 14
    return np.pad(x, ((0, 0), (0, 0), (0, ph), (0, pw))) if ph or pw else x


class DeDoDe:
    """kornia.feature.DeDoDe: __call__ (keypoints in pixels, scores, descriptions), detect
    (normalised keypoints, scores), describe (descriptions at normalised keypoints, or the
    dense (B, D, H, W) grid with keypoints=None)."""

    def __init__(self, detector_weights="L-C4-v2", descriptor_weights="G-upright", *, device="cpu", download=False,
                 dinov2="dinov2_vitl14_pretrain.pth", amp_dtype=None):
        # amp_dtype: accepted for kornia's signature; dedode runs fp32 (precision="bf16" on Extractor for less).
        self._detector = _core.Extractor(detector=detector_weights, descriptor=None, device=str(device),
                                         download=download)
        self._descriptor = _core.Extractor(detector=None, descriptor=descriptor_weights, device=str(device),
                                           download=download, dinov2=str(dinov2))
        self._pads_for_g = self._descriptor.descriptor_dim == 512  # G: DINOv2 patches of 14

    @classmethod
    def from_pretrained(cls, detector_weights="L-C4-v2", descriptor_weights="G-upright", amp_dtype=None, **kwargs):
        return cls(detector_weights, descriptor_weights, amp_dtype=amp_dtype, **kwargs)

    def __call__(self, images, n=10_000, apply_imagenet_normalization=True, pad_if_not_divisible=True):
        x = _batch(images, apply_imagenet_normalization)
        k, s = self._detect(x, n)
        d = self._describe(x, k, pad_if_not_divisible)
        px = to_pixel_coords(k, x.shape[2], x.shape[3])
        ref = images if is_torch(images) else None
        return like(px, ref), like(s, ref), like(d, ref)

    forward = __call__

    def detect(self, images, n=10_000, apply_imagenet_normalization=True, pad_if_not_divisible=True, crop_h=None,
               crop_w=None):
        x = _batch(images, apply_imagenet_normalization)
        if crop_h is not None and crop_w is not None:
            x = np.ascontiguousarray(x[:, :, :crop_h, :crop_w])
        k, s = self._detect(x, n)
        ref = images if is_torch(images) else None
        return like(k, ref), like(s, ref)

    def describe(self, images, keypoints=None, apply_imagenet_normalization=True, pad_if_not_divisible=True,
                 crop_h=None, crop_w=None):
        x = _batch(images, apply_imagenet_normalization)
        ref = images if is_torch(images) else None
        if keypoints is None:
            # The dense grid (B, D, H, W) as kornia computes it: of the zero-padded image (any
            # descriptor), then cut to the crop when one is given.
            grid = dense_batch(self._descriptor, _pad14(x) if pad_if_not_divisible else x, "descriptions")
            if crop_h is not None and crop_w is not None:
                grid = grid[..., :crop_h, :crop_w]
            return like(grid, ref)
        if crop_h is not None and crop_w is not None:
            x = np.ascontiguousarray(x[:, :, :crop_h, :crop_w])
        d = self._describe(x, to_numpy(keypoints, np.float32), pad_if_not_divisible)
        ref = images if is_torch(images) else None
        return like(d, ref)

    def _detect(self, x, n):
        h, w = x.shape[2], x.shape[3]
        ks, ss = [], []
        for b in range(x.shape[0]):
            r = self._detector.extract_tensor(x[b:b + 1], w, h, num_keypoints=int(n))
            ks.append(to_normalized_coords(r["keypoints"], h, w))
            ss.append(r["scores"])
        return np.stack(ks), np.stack(ss)

    def _describe(self, x, k, pad):
        if k.ndim != 3 or k.shape[0] != x.shape[0] or k.shape[2] != 2:
            raise ValueError("keypoints: expected (B, N, 2) with B = %d, got shape %s" % (x.shape[0], tuple(k.shape)))
        h, w = x.shape[2], x.shape[3]
        xp = _pad14(x) if (pad and self._pads_for_g) else x
        px = to_pixel_coords(k, h, w)
        # Padding on the right / bottom keeps pixel coordinates; the padded size is the frame.
        return np.stack([self._descriptor.describe_tensor(xp[b:b + 1], xp.shape[3], xp.shape[2], px[b])
                         for b in range(x.shape[0])])


class LightGlue:
    """kornia.feature.LightGlue(features) called on {"image0": {"keypoints" (B, N, 2) pixels,
    "descriptors" (B, N, D), "image_size" (B, 2) as (w, h) or "image" (B, C, H, W)}, "image1": ...}.
    features: "dedodeb", "dedodeg" (kornia's files), "S" (dedode's bundled), or a weights path.
    Returns matches0 / matches1 (B, N) with -1 for unmatched, matching_scores0 / 1, and per
    image pair lists "matches" (K, 2) and "scores" (K,), and "stop" (layers run)."""

    def __init__(self, features="dedodeb", *, depth_confidence=0.95, width_confidence=0.99, filter_threshold=0.1,
                 device="cpu", download=False):
        self._core = _core.Matcher(matcher="lightglue", lightglue=str(features), threshold=float(filter_threshold),
                                   depth_confidence=float(depth_confidence), width_confidence=float(width_confidence),
                                   steerer="none", device=str(device), download=download)

    @staticmethod
    def _side(d, name):
        if "keypoints" not in d or "descriptors" not in d:
            raise ValueError("%s: needs 'keypoints' and 'descriptors'" % name)
        k, desc = to_numpy(d["keypoints"], np.float32), to_numpy(d["descriptors"], np.float32)
        if k.ndim == 2:
            k, desc = k[None], desc[None]
        if "image_size" in d:
            size = to_numpy(d["image_size"]).reshape(-1, 2)
        elif "image" in d:
            s = to_numpy(d["image"]).shape
            size = np.array([[s[-1], s[-2]]] * k.shape[0])
        else:
            raise ValueError("%s: needs 'image_size' (w, h) or 'image' to normalise the keypoints" % name)
        return k, desc, size

    def __call__(self, data):
        ka, da, sa = self._side(data["image0"], "image0")
        kb, db, sb = self._side(data["image1"], "image1")
        ref = data["image0"]["keypoints"]
        ref = ref if is_torch(ref) else None
        m0 = np.full(ka.shape[:2], -1, np.int64)
        m1 = np.full(kb.shape[:2], -1, np.int64)
        s0 = np.zeros(ka.shape[:2], np.float32)
        s1 = np.zeros(kb.shape[:2], np.float32)
        matches, scores, stop = [], [], 0
        for b in range(ka.shape[0]):
            r = self._core.match(ka[b], da[b], int(sa[b][0]), int(sa[b][1]), kb[b], db[b], int(sb[b][0]),
                                 int(sb[b][1]))
            i, j = r["indices"][:, 0], r["indices"][:, 1]
            m0[b, i], m1[b, j] = j, i
            s0[b, i], s1[b, j] = r["scores"], r["scores"]
            matches.append(like(r["indices"], ref))
            scores.append(like(r["scores"], ref))
            stop = max(stop, r["layers_run"])
        return {"matches0": like(m0, ref), "matches1": like(m1, ref), "matching_scores0": like(s0, ref),
                "matching_scores1": like(s1, ref), "matches": matches, "scores": scores, "stop": stop}

    forward = __call__
