"""The official DeDoDe package's shape (Parskatt/DeDoDe: DeDoDe/model_zoo, detectors,
descriptors, matchers), on dedode's engine: dedode_detector_L(weights=...).detect(batch,
num_keypoints) / .detect_from_path(...), dedode_descriptor_B(...).describe_keypoints(...),
DualSoftMaxMatcher().match(...), to_pixel_coords.

As in the official code, images in `batch["image"]` are ImageNet-normalised (B, 3, H, W)
float tensors (what read_image returns) and keypoints are normalised to [-1, 1] (pixel
corners at -1 and 1). Outputs are torch tensors on the input's device for torch inputs,
numpy arrays otherwise (detect_from_path and friends: numpy).

Differences, by design: weights=None looks the official file up as the CLI does
(models folder, cache, download=True to fetch) instead of downloading it silently; a
state_dict is accepted too. `device` picks the engine's device ("cpu" or "cuda[:N]")."""
import os

import numpy as np

from . import _core
from ._convert import dense_batch, is_torch, like, to_normalized_coords, to_numpy, to_pixel_coords, weights_arg


def _images(batch):
    """(the input, for the output type; a (B, 3, H, W) float32 array) of batch["image"], or of
    batch["im_A"] and batch["im_B"] stacked, as the official forward takes them."""
    if isinstance(batch, dict) and "image" not in batch and "im_A" in batch:
        x = batch["im_A"]
        a = np.concatenate([to_numpy(batch["im_A"], np.float32), to_numpy(batch["im_B"], np.float32)])
    else:
        x = batch["image"] if isinstance(batch, dict) else batch
        a = to_numpy(x, np.float32)
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[1] != 3 or a.shape[0] < 1:
        raise ValueError("batch['image']: expected an ImageNet-normalised (B, 3, H, W) tensor with B >= 1, got "
                         "shape %s" % (tuple(a.shape),))
    return x, a


def _extractor(detector, descriptor, weights, default, device, download, **kw):
    name, tmp = weights_arg(weights, default)
    try:
        return _core.Extractor(detector=name if detector else None, descriptor=name if descriptor else None,
                               device=str(device or "cpu"), download=download, **kw)
    finally:
        if tmp:
            os.remove(tmp)


class _ReadImage:
    def read_image(self, im_path, H=784, W=784, device=None):
        """(1, 3, H, W) float32, PIL-bicubic resized and ImageNet-normalised (the official read_image)."""
        return _core.prepare_image(os.fspath(im_path), width=W, height=H)[0]

    def to_pixel_coords(self, x, H, W):
        return to_pixel_coords(x, H, W)

    def to_normalized_coords(self, x, H, W):
        return to_normalized_coords(x, H, W)


class DeDoDeDetector(_ReadImage):
    """The official DeDoDeDetector's inference API (detect, detect_from_path, read_image)."""

    def __init__(self, weights, default, device=None, remove_borders=False, download=False):
        self._core = _extractor(True, False, weights, default, device, download, remove_borders=remove_borders)
        self.remove_borders = remove_borders

    def detect(self, batch, num_keypoints=10_000):
        """{"keypoints": (B, N, 2) normalised, "confidence": (B, N)} of batch["image"]."""
        ref, a = _images(batch)
        kpts, conf = [], []
        for b in range(a.shape[0]):
            h, w = a.shape[2], a.shape[3]
            r = self._core.extract_tensor(a[b:b + 1], w, h, num_keypoints=int(num_keypoints))
            kpts.append(to_normalized_coords(r["keypoints"], h, w))
            conf.append(r["scores"])
        ref = ref if is_torch(ref) else None
        return {"keypoints": like(np.stack(kpts), ref), "confidence": like(np.stack(conf), ref)}

    def forward(self, batch):
        """{"keypoint_logits": (B, 1, H, W)} of batch["image"] (the official module's forward)."""
        ref, a = _images(batch)
        return {"keypoint_logits": like(dense_batch(self._core, a, "logits")[:, None], ref if is_torch(ref) else None)}

    def detect_dense(self, batch):
        """{"dense_keypoint_logits": (B, 1, H, W)} of batch["image"]."""
        return {"dense_keypoint_logits": self.forward(batch)["keypoint_logits"]}

    def detect_from_path(self, im_path, num_keypoints=30_000, H=784, W=784, dense=False):
        batch = {"image": self.read_image(im_path, H=H, W=W)}
        if dense:
            return self.detect_dense(batch)
        return self.detect(batch, num_keypoints=num_keypoints)

    # As torch.nn.Module: calling the detector runs forward (the logits).
    __call__ = forward


class DeDoDeDescriptor(_ReadImage):
    """The official DeDoDeDescriptor's inference API (describe_keypoints, ..._from_path)."""

    def __init__(self, weights, default, device=None, download=False, dinov2_weights=None):
        kw = {}
        if dinov2_weights is not None:
            if not isinstance(dinov2_weights, (str, os.PathLike)):
                raise TypeError("dinov2_weights: expected a path or file name")
            kw["dinov2"] = os.fspath(dinov2_weights)
        self._core = _extractor(False, True, weights, default, device, download, **kw)

    def describe_keypoints(self, batch, keypoints):
        """{"descriptions": (B, N, D)} at normalised keypoints (B, N, 2) of batch["image"]."""
        ref, a = _images(batch)
        k = to_numpy(keypoints, np.float32)
        if k.ndim == 2:
            k = k[None]
        if k.ndim != 3 or k.shape[0] != a.shape[0] or k.shape[2] != 2:
            raise ValueError("keypoints: expected (B, N, 2) with B = %d, got shape %s" % (a.shape[0], tuple(k.shape)))
        h, w = a.shape[2], a.shape[3]
        out = [self._core.describe_tensor(a[b:b + 1], w, h, to_pixel_coords(k[b], h, w)) for b in range(a.shape[0])]
        ref = ref if is_torch(ref) else (keypoints if is_torch(keypoints) else None)
        return {"descriptions": like(np.stack(out), ref)}

    def describe_keypoints_from_path(self, im_path, keypoints, H=784, W=784):
        return self.describe_keypoints({"image": self.read_image(im_path, H=H, W=W)}, keypoints)

    def forward(self, batch):
        """{"description_grid": (B, D, H, W)} of batch["image"] (the official module's forward;
        D x H x W x 4 bytes per image, 630 MB for B at 784 x 784)."""
        ref, a = _images(batch)
        return {"description_grid": like(dense_batch(self._core, a, "descriptions"), ref if is_torch(ref) else None)}

    # As torch.nn.Module: calling the descriptor runs forward (the dense grid).
    __call__ = forward


def dedode_detector_L(device=None, weights=None, remove_borders=False, download=False):
    """The DeDoDe L detector: weights None = the official v2 file (dedode_detector_L_v2.pth)."""
    return DeDoDeDetector(weights, "L", device, remove_borders, download)


def dedode_detector_S(device=None, weights=None, remove_borders=False):
    """dedode's bundled compact detector S (docs/MODEL.md)."""
    return DeDoDeDetector(weights, "S", device, remove_borders)


def dedode_descriptor_B(device=None, weights=None, download=False):
    """The DeDoDe B descriptor (256-d): weights None = dedode_descriptor_B.pth."""
    return DeDoDeDescriptor(weights, "B", device, download)


def dedode_descriptor_G(device=None, weights=None, dinov2_weights=None, download=False):
    """The DeDoDe G descriptor (VGG + DINOv2 ViT-L/14): weights None = dedode_descriptor_G.pth;
    dinov2_weights: path or file name of dinov2_vitl14_pretrain.pth (looked up by default)."""
    return DeDoDeDescriptor(weights, "G", device, download, dinov2_weights)


def dedode_descriptor_S(device=None, weights=None, upright=False):
    """dedode's bundled 128-d descriptor S (SO2-steerable, docs/MODEL.md); upright=True: its
    upright variant (S-upright, better on upright images, not steerable)."""
    if upright and weights is not None:
        raise ValueError("dedode_descriptor_S: give weights or upright=True, not both")
    return DeDoDeDescriptor(weights, "S-upright" if upright else "S", device)


class DualSoftMaxMatcher:
    """The official DualSoftMaxMatcher: mutual argmax of the dual softmax, P > threshold."""

    def match(self, keypoints_A, descriptions_A, keypoints_B, descriptions_B, P_A=None, P_B=None, normalize=False,
              inv_temp=1, threshold=0.0):
        """(matches_A (M, 2), matches_B (M, 2), batch_ids (M,)) for (B, N, 2) keypoints and
        (B, N, D) descriptions (or lists of per-image (N, 2) / (N, D))."""
        if isinstance(descriptions_A, (list, tuple)):
            parts = [self.match(ka[None], da[None], kb[None], db[None], normalize=normalize, inv_temp=inv_temp,
                                threshold=threshold)
                     for ka, da, kb, db in zip(keypoints_A, descriptions_A, keypoints_B, descriptions_B)]
            ma = [to_numpy(p[0]) for p in parts]
            mb = [to_numpy(p[1]) for p in parts]
            ids = [to_numpy(p[2]) + b for b, p in enumerate(parts)]
            ref = descriptions_A[0] if descriptions_A and is_torch(descriptions_A[0]) else None
            return (like(np.concatenate(ma), ref), like(np.concatenate(mb), ref), like(np.concatenate(ids), ref))
        ka, kb = to_numpy(keypoints_A, np.float32), to_numpy(keypoints_B, np.float32)
        da, db = to_numpy(descriptions_A, np.float32), to_numpy(descriptions_B, np.float32)
        if da.ndim == 2:
            ka, kb, da, db = ka[None], kb[None], da[None], db[None]
        if da.ndim != 3 or db.ndim != 3 or da.shape[0] != db.shape[0] or ka.shape[:2] != da.shape[:2] \
                or kb.shape[:2] != db.shape[:2]:
            raise ValueError("expected keypoints (B, N, 2) / (B, M, 2) and descriptions (B, N, D) / (B, M, D), got "
                             "%s, %s, %s, %s" % (ka.shape, da.shape, kb.shape, db.shape))
        ma, mb, ids = [], [], []
        for b in range(da.shape[0]):
            idx, _ = _core.dual_softmax_match(da[b], db[b], inv_temp=float(inv_temp), threshold=float(threshold),
                                              normalize=bool(normalize))
            ma.append(ka[b][idx[:, 0]])
            mb.append(kb[b][idx[:, 1]])
            ids.append(np.full(len(idx), b, dtype=np.int64))
        ref = keypoints_A if is_torch(keypoints_A) else None
        return like(np.concatenate(ma), ref), like(np.concatenate(mb), ref), like(np.concatenate(ids), ref)

    __call__ = match

    def to_pixel_coords(self, x_A, x_B, H_A, W_A, H_B, W_B):
        return to_pixel_coords(x_A, H_A, W_A), to_pixel_coords(x_B, H_B, W_B)

    def to_normalized_coords(self, x_A, x_B, H_A, W_A, H_B, W_B):
        return to_normalized_coords(x_A, H_A, W_A), to_normalized_coords(x_B, H_B, W_B)


DualSoftmaxMatcher = DualSoftMaxMatcher
