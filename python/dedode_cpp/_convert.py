"""numpy / torch conversions. torch is never imported here unless the caller passed a
torch tensor (so it is importable); dedode_cpp itself needs only numpy."""
import sys

import numpy as np


def is_torch(x):
    """True for a torch.Tensor or a subclass of it (torchvision's tv_tensors.Image, ...),
    without importing torch: a tensor exists only once torch is imported."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def to_numpy(x, dtype=None):
    """A numpy array of x (a torch tensor is detached and moved to the CPU; bf16 / fp16 as float32)."""
    if is_torch(x):
        t = x.detach()
        if str(t.dtype) in ("torch.bfloat16", "torch.float16"):
            t = t.float()
        x = t.cpu().numpy()
    a = np.asarray(x)
    return a if dtype is None else a.astype(dtype, copy=False)


def like(array, ref):
    """`array` as a torch tensor on ref's device when ref is a torch tensor, else as is."""
    if ref is not None and is_torch(ref):
        import torch  # importable: ref is a torch tensor

        a = np.asarray(array)
        if any(st < 0 or st % a.itemsize for st in a.strides):  # torch takes non-negative element strides only
            a = np.ascontiguousarray(a)
        return torch.from_numpy(a).to(ref.device)  # a CPU view of the array's memory (no copy)
    return array


def dense_batch(core, a, key):
    """(B, ...) numpy array of one dense output ("logits" or "descriptions") of a C++
    Extractor for each image of a (B, 3, H, W) batch: for B = 1 a view of the C++ map, else
    one array filled image by image (one grid in flight, not B plus their stack)."""
    want_detector = key != "descriptions"
    out = None
    for b in range(a.shape[0]):
        m = core.dense_tensor(a[b:b + 1], detector=want_detector, descriptor=not want_detector)[key]
        if a.shape[0] == 1:
            return m[None]
        if out is None:
            out = np.empty((a.shape[0],) + m.shape, m.dtype)
        out[b] = m
    return out


def image_to_numpy(image):
    """A path stays a path; a torch image (3, H, W) / (1, 3, H, W) (torchvision's layout) or
    (H, W[, C]) becomes an H x W [x C] numpy array (a view where the memory allows)."""
    if not is_torch(image):
        return image
    a = to_numpy(image)
    if a.ndim == 4 and a.shape[0] == 1:
        a = a[0]
    if a.ndim == 3 and a.shape[0] in (1, 3, 4) and a.shape[2] not in (1, 3, 4):
        a = a.transpose(1, 2, 0)
    return a


def weights_arg(weights, default):
    """A weights argument as a name or path: None -> default; an os.PathLike -> its path; a
    state_dict (what torch.load returns) -> a temporary .pth file that the C++ loader reads
    with its usual checks (strict keys and shapes)."""
    import os

    if weights is None:
        return default, None
    if isinstance(weights, (str, os.PathLike)):
        return os.fspath(weights), None
    if isinstance(weights, dict):
        import tempfile

        import torch  # a state_dict of tensors: torch is importable

        fd, path = tempfile.mkstemp(suffix=".pth", prefix="dedode_cpp_")
        os.close(fd)
        torch.save(weights, path)
        return path, path
    raise TypeError("weights: expected None, a name or path, or a state_dict, got %s" % type(weights).__name__)


def to_pixel_coords(flow, h1, w1):
    """Normalised [-1, 1] -> pixels: (w1 (x + 1) / 2, h1 (y + 1) / 2) (the official to_pixel_coords)."""
    f = to_numpy(flow, np.float32)
    out = np.stack((w1 * (f[..., 0] + 1) / 2, h1 * (f[..., 1] + 1) / 2), axis=-1).astype(np.float32)
    return like(out, flow)


def to_normalized_coords(flow, h1, w1):
    """Pixels -> normalised: (2 x / w1 - 1, 2 y / h1 - 1) (the official to_normalized_coords)."""
    f = to_numpy(flow, np.float32)
    out = np.stack((2 * (f[..., 0] / w1) - 1, 2 * (f[..., 1] / h1) - 1), axis=-1).astype(np.float32)
    return like(out, flow)
