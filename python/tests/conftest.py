"""Shared helpers of the dedode_cpp pytest suite (run by CTest as python.pytest with
PYTHONPATH=<build>/python, DEDODE_CLI, DEDODE_SHARED_DIR and DEDODE_SOURCE_DIR set)."""
import os
import pathlib

import pytest

SOURCE = pathlib.Path(os.environ.get("DEDODE_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))
SHARED = pathlib.Path(os.environ.get("DEDODE_SHARED_DIR", SOURCE.parent / "shared"))
REFERENCE = SHARED / "fixtures" / "reference"


def _cli():
    c = os.environ.get("DEDODE_CLI")
    if c:
        return c
    for p in (SOURCE / "build" / "src" / "dedode" / "dedode",):
        if p.exists():
            return str(p)
    return None


@pytest.fixture(scope="session")
def reference():
    if not (REFERENCE / "detector_L_random.pth").exists():
        pytest.skip("the official fixtures (%s) are not here" % REFERENCE)
    return REFERENCE


@pytest.fixture(scope="session")
def cli():
    c = _cli()
    if not c:
        pytest.skip("the dedode CLI is not built (set DEDODE_CLI)")
    return c


@pytest.fixture(scope="session")
def image_a(reference):
    return str(reference / "im_A.jpg")


@pytest.fixture(scope="session")
def image_b(reference):
    return str(reference / "im_B.jpg")


@pytest.fixture(scope="session")
def s_extractor():
    import dedode_cpp

    return dedode_cpp.Extractor("S", "S")
