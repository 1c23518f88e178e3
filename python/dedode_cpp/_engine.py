"""dedode_cpp's own API: Extractor (detector + descriptor), Matcher (dual-softmax or
LightGlue, with the descriptor's rotation steerer), match_images, draw_matches.

Keypoints are in pixels of the original image with the first pixel's centre at (0.5, 0.5)
(x_pixel = W * (x_normalised + 1) / 2, the official to_pixel_coords); COLMAP uses the same
convention, OpenCV's cv::KeyPoint puts the first centre at (0, 0) (subtract 0.5)."""
import dataclasses
import warnings
from typing import Optional

import numpy as np

from . import _core
from ._convert import image_to_numpy, is_torch, like, to_numpy


@dataclasses.dataclass
class Features:
    """One image's features: keypoints (K, 2) float32 pixels, scores (K,) (descending),
    descriptions (K, D) float32 or None (detection only), the original width and height;
    keypoint_scales (K,) float32, the pyramid level of each row, for Extractor(scales=...)
    with more than one scale (the levels one after the other, each by descending score),
    else None."""

    keypoints: object
    scores: object
    descriptions: Optional[object]
    width: int
    height: int
    timing: dict = dataclasses.field(default_factory=dict, repr=False)  # C++ time: prepare_ms, extract_ms
    keypoint_scales: Optional[object] = None

    def __len__(self):
        return len(self.keypoints)


@dataclasses.dataclass
class DenseFeatures:
    """The networks' dense outputs at the inference size H x W (Extractor.dense): logits
    (H, W) and score_map (H, W) (the softmax of the logits over all pixels, as the official
    detect) of the detector, descriptions (D, H, W) of the descriptor (the official
    description_grid; a strided view of the C++ grid, channels-last in memory with the
    fused engine); None where the network is absent or was not asked for. Pixel (i, j) has
    its centre at normalised
    ((2 j + 1) / W - 1, (2 i + 1) / H - 1); in pixels of an original image of size w x h,
    at ((j + 0.5) w / W, (i + 0.5) h / H)."""

    logits: Optional[object]
    score_map: Optional[object]
    descriptions: Optional[object]

    @property
    def shape(self):
        """(H, W) of the maps."""
        m = self.logits if self.logits is not None else self.descriptions
        return tuple(m.shape[-2:])


@dataclasses.dataclass
class MatchResult:
    """Matches between two images: indices (M, 2) int64 into a's and b's keypoints (sorted
    by the first column), scores (M,), the matched points (M, 2) in each image, how many
    LightGlue layers ran (0 for dual-softmax), the steerer's turn of a (-1 when none) and,
    for multi-scale features, the pyramid levels (scale_a, scale_b) that were matched."""

    indices: object
    scores: object
    points_a: object
    points_b: object
    layers_run: int = 0
    steer_power: int = -1
    levels: Optional[tuple] = None

    def __len__(self):
        return len(self.indices)


def _dense_features(d, ref=None):
    """DenseFeatures from the core module's dense dict (views; torch tensors like ref)."""
    return DenseFeatures(*[None if d[k] is None else like(d[k], ref) for k in ("logits", "score_map", "descriptions")])


def _features(d, ref=None):
    desc = d["descriptions"]
    return Features(
        keypoints=like(d["keypoints"], ref),
        scores=like(d["scores"], ref),
        descriptions=None if desc is None else like(desc, ref),
        width=d["width"],
        height=d["height"],
        timing={k: d[k] for k in ("prepare_ms", "extract_ms") if k in d},
        keypoint_scales=like(d["keypoint_scales"], ref) if "keypoint_scales" in d else None,
    )


class Extractor:
    """DeDoDe keypoints and descriptions of images, as `dedode detect` / `dedode match` run them.

    detector / descriptor: a path, a file name looked up as the CLI does ($DEDODE_WEIGHTS_DIR,
    ~/.cache/dedode, the bundled folder), an alias (detector L / L-v1 / S, kornia's L-upright,
    L-C4, L-SO2, L-C4-v2; descriptor B / G / S, S-upright (S's upright, non-steerable
    variant), B-upright, G-upright, B-C4, B-SO2, G-C4, G-SO2) or "auto" (the official L v2 /
    B when found, else the bundled S, with a warning). None:
    no detector (describe only) or no descriptor (detect only). download=True fetches a
    missing official file into the cache. The GIL is released while the networks run; one
    Extractor may be shared by threads (their calls run one at a time, each on all cores).
    scales: an image pyramid, inference sizes relative to width x height with num_keypoints
    at each, e.g. (1, 0.71, 0.5) for scale changes up to ~2-3x (the CLI's --scales); a
    Matcher then matches one level of each image (docs/MODEL.md, *Scale changes*).
    """

    def __init__(self, detector="auto", descriptor="auto", *, num_keypoints=10_000, width=784, height=784,
                 keep_aspect=False, device="cpu", precision="fp32", download=False,
                 dinov2="dinov2_vitl14_pretrain.pth", increase_coverage=True, remove_borders=False, use_nms=False,
                 reference_engine=False, caching_allocator=True, scales=(1.0,)):
        self._core = _core.Extractor(
            detector=detector, descriptor=descriptor, num_keypoints=num_keypoints, width=width, height=height,
            keep_aspect=keep_aspect, device=str(device), precision=precision, increase_coverage=increase_coverage,
            remove_borders=remove_borders, use_nms=use_nms, download=download, dinov2=str(dinov2),
            reference_engine=reference_engine, caching_allocator=caching_allocator,
            scales=[float(x) for x in scales])
        if self._core.fallback_note:
            warnings.warn(self._core.fallback_note, stacklevel=2)

    def extract(self, image, num_keypoints=None, bgr=False):
        """Features of one image: a path, a numpy array H x W (grey) / H x W x 3 (RGB; BGR with
        bgr=True, e.g. cv2.imread) / H x W x 4 of uint8, uint16 or float in [0, 1], or a torch
        tensor (3, H, W) / (1, 3, H, W) / (H, W[, C]). Outputs are numpy arrays, or torch
        tensors on the input's device for a torch input."""
        out = self._core.extract(image_to_numpy(image), num_keypoints=num_keypoints, bgr=bgr)
        return _features(out, image if is_torch(image) else None)

    __call__ = extract

    def dense(self, image, bgr=False, detector=True, descriptor=True):
        """DenseFeatures of one image (inputs as extract) at the inference size (width x height;
        scales do not apply): the detector's logits and score map and the descriptor's grid,
        each computed when this extractor has the network and it is asked for. The grid is
        large: D x H x W x 4 bytes (630 MB for B at 784 x 784)."""
        d = self._core.dense(image_to_numpy(image), bgr=bgr, detector=detector, descriptor=descriptor)
        return _dense_features(d, image if is_torch(image) else None)

    def extract_dense(self, image, num_keypoints=None, bgr=False, detector=True, descriptor=True):
        """(Features, DenseFeatures) of one image from one pass of each network: extract's
        keypoints and scores and dense's maps (calling both runs the networks twice). With the
        grid (descriptor=True), the descriptions are sampled from it, within ~1e-4 of
        extract's. Single scale only (a ValueError with scales)."""
        f, d = self._core.extract_dense(image_to_numpy(image), num_keypoints=num_keypoints, bgr=bgr, detector=detector,
                                        descriptor=descriptor)
        ref = image if is_torch(image) else None
        return _features(f, ref), _dense_features(d, ref)

    def describe(self, image, keypoints, bgr=False):
        """Descriptions (K, D) of keypoints (K, 2) given in pixels of the original image."""
        d = self._core.describe(image_to_numpy(image), to_numpy(keypoints, np.float32), bgr=bgr)
        return like(d, keypoints if is_torch(keypoints) else (image if is_torch(image) else None))

    def matcher(self, matcher="auto", **kwargs):
        """A Matcher for this extractor's descriptor (its LightGlue and steerer under "auto")."""
        kwargs.setdefault("device", self.device)
        return Matcher(matcher, descriptor=self.descriptor_path or None, **kwargs)

    detector_path = property(lambda self: self._core.detector_path, doc="the detector file in use ('' for none)")
    descriptor_path = property(lambda self: self._core.descriptor_path, doc="the descriptor file in use ('' for none)")
    descriptor_dim = property(lambda self: self._core.descriptor_dim)
    num_keypoints = property(lambda self: self._core.num_keypoints)
    size = property(lambda self: self._core.size, doc="inference (width, height)")
    device = property(lambda self: self._core.device)
    engine_summary = property(lambda self: self._core.engine_summary)

    def __repr__(self):
        return "dedode_cpp.Extractor(detector=%r, descriptor=%r, num_keypoints=%d, size=%r, device=%r)" % (
            self.detector_path, self.descriptor_path, self.num_keypoints, self.size, self.device)


class Matcher:
    """Matches two images' Features as `dedode match` does.

    matcher: "dual-softmax", "lightglue" or "auto" (LightGlue where weights for the
    descriptor are known: the bundled S's, kornia's dedodeb / dedodeg when found; else
    dual-softmax). descriptor: the descriptor the features come from (a name or path, as
    for Extractor; decides "auto", the LightGlue weights and the steerer). lightglue:
    weights (path, file name, dedodeb, dedodeg, S) or "auto". threshold: None = the
    matcher's default (dual-softmax 0.01, LightGlue filter_threshold 0.1). steerer: "auto"
    (the descriptor's own, e.g. SO2:8 for S), "none", C4, SO2[:order] or a steerer file.
    """

    def __init__(self, matcher="auto", *, descriptor=None, lightglue="auto", threshold=None, inv_temp=20.0,
                 normalize=True, depth_confidence=0.95, width_confidence=0.99, lightglue_precision="fp32",
                 steerer="auto", steer_subset=0, device="cpu", download=False):
        self._core = _core.Matcher(
            matcher=matcher, descriptor=descriptor, lightglue=str(lightglue),
            threshold=-1.0 if threshold is None else float(threshold), inv_temp=float(inv_temp), normalize=normalize,
            depth_confidence=float(depth_confidence), width_confidence=float(width_confidence),
            lightglue_precision=lightglue_precision, steerer=steerer, steer_subset=steer_subset, device=str(device),
            download=download)

    def match(self, a, b):
        """MatchResult of Features a and b (each with descriptions)."""
        for name, f in (("a", a), ("b", b)):
            if not isinstance(f, Features):
                raise TypeError("%s: expected dedode_cpp.Features, got %s" % (name, type(f).__name__))
            if f.descriptions is None:
                raise ValueError("%s: has no descriptions (an Extractor with descriptor=None)" % name)
        ka, da = to_numpy(a.keypoints, np.float32), to_numpy(a.descriptions, np.float32)
        kb, db = to_numpy(b.keypoints, np.float32), to_numpy(b.descriptions, np.float32)
        sa = None if a.keypoint_scales is None else to_numpy(a.keypoint_scales, np.float32)
        sb = None if b.keypoint_scales is None else to_numpy(b.keypoint_scales, np.float32)
        r = self._core.match(ka, da, a.width, a.height, kb, db, b.width, b.height, sa, sb)
        idx = r["indices"]
        ref = a.keypoints if is_torch(a.keypoints) else None
        return MatchResult(indices=like(idx, ref), scores=like(r["scores"], ref), points_a=like(ka[idx[:, 0]], ref),
                           points_b=like(kb[idx[:, 1]], ref), layers_run=r["layers_run"],
                           steer_power=r["steer_power"], levels=r.get("levels"))

    __call__ = match
    summary = property(lambda self: self._core.summary)
    type = property(lambda self: self._core.type, doc='"dual-softmax" or "lightglue"')
    steerer = property(lambda self: self._core.steerer, doc="the steerer in use ('' for none)")

    def __repr__(self):
        return "dedode_cpp.Matcher(%s)" % self.summary


def match_images(image_a, image_b, *, detector="auto", descriptor="auto", matcher="auto", extractor=None, **kwargs):
    """Extract both images and match them: (Features a, Features b, MatchResult)."""
    ex = extractor or Extractor(detector, descriptor, **kwargs)
    fa, fb = ex.extract(image_a), ex.extract(image_b)
    return fa, fb, ex.matcher(matcher).match(fa, fb)


def draw_matches(image_a, points_a, image_b, points_b, *, height=600, max_lines=300, caption=""):
    """Both images side by side with lines between matched points (M, 2): H x W x 3 uint8 RGB."""
    return _core.draw_matches(image_to_numpy(image_a), to_numpy(points_a, np.float32), image_to_numpy(image_b),
                              to_numpy(points_b, np.float32), height=height, max_lines=max_lines, caption=caption)


def read_image(path):
    """An image file as H x W x 3 RGB (uint8; uint16 for 16-bit files)."""
    return _core.read_image(str(path))


def write_image(path, image):
    """Writes an RGB array (the format follows the extension)."""
    _core.write_image(str(path), to_numpy(image))
