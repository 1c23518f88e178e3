"""dedode_cpp: DeDoDe v2 local features (Edstedt et al.) on dedode-cpp's C++ engine.

Three ways in (docs/PYTHON.md):
  * dedode_cpp.Extractor / Matcher / match_images: dedode's own API (as the `dedode` CLI);
  * the official package's shape: dedode_detector_L, dedode_descriptor_B / G,
    DualSoftMaxMatcher, to_pixel_coords;
  * kornia's shape: DeDoDe.from_pretrained(...), LightGlue("dedodeb").
Inputs: paths, numpy arrays, torch tensors (torch is optional); outputs: numpy arrays, or
torch tensors for torch inputs. Errors: FileNotFoundError, ValueError, TypeError,
RuntimeError with the C++ message.

The bundled compact model S is found next to this package (models/); set
DEDODE_MODELS_DIR to use another folder."""
import os as _os

_here = _os.path.dirname(_os.path.abspath(__file__))
if _os.path.isdir(_os.path.join(_here, "models")) and not _os.environ.get("DEDODE_MODELS_DIR"):
    # An installed wheel carries S in dedode_cpp/models (BundledModelDirs reads this first).
    _os.environ["DEDODE_MODELS_DIR"] = _os.path.join(_here, "models")

from . import _core  # noqa: E402
from ._engine import (DenseFeatures, Extractor, Features, Matcher, MatchResult, draw_matches, match_images,  # noqa: E402
                      read_image, write_image)
from ._kornia import DeDoDe, LightGlue  # noqa: E402
from ._official import (DeDoDeDescriptor, DeDoDeDetector, DualSoftmaxMatcher, DualSoftMaxMatcher,  # noqa: E402
                        dedode_descriptor_B, dedode_descriptor_G, dedode_descriptor_S, dedode_detector_L,
                        dedode_detector_S, to_normalized_coords, to_pixel_coords)

# All the cores this process may use, as the CLI (--threads 0): libtorch's own default here
# can be 1. OMP_NUM_THREADS, when set, is left to libtorch; set_num_threads changes it later
# (it is libtorch's setting, shared with torch when both are imported).
if not _os.environ.get("OMP_NUM_THREADS"):
    _core.set_num_threads(max(1, len(_os.sched_getaffinity(0)) if hasattr(_os, "sched_getaffinity")
                              else (_os.cpu_count() or 1)))
set_num_threads = _core.set_num_threads
get_num_threads = _core.get_num_threads
resolve_model = _core.resolve_model
official_weights = _core.official_weights
bundled_model_dirs = _core.bundled_model_dirs
prepare_image = _core.prepare_image
__version__ = "0.1.0"

__all__ = ["Extractor", "Features", "DenseFeatures", "Matcher", "MatchResult", "match_images", "draw_matches", "read_image",
           "write_image", "DeDoDe", "LightGlue", "DeDoDeDetector", "DeDoDeDescriptor", "DualSoftMaxMatcher",
           "DualSoftmaxMatcher", "dedode_detector_L", "dedode_detector_S", "dedode_descriptor_B",
           "dedode_descriptor_G", "dedode_descriptor_S", "to_pixel_coords", "to_normalized_coords", "resolve_model",
           "official_weights", "bundled_model_dirs", "prepare_image", "set_num_threads", "get_num_threads"]
