"""`pip install --no-build-isolation .` (docs/PYTHON.md): builds the Python package dedode_cpp
with this CMake tree (nothing is fetched: Debian's pybind11-dev, python3-dev, libtorch-dev)
and packs it with the library it needs and the bundled model S.

The build folder is ./build (the one scripts/build.sh makes) or $DEDODE_BUILD_DIR; only the
module's target and what it depends on are built."""
import glob
import os
import shutil
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution

ROOT = os.path.dirname(os.path.abspath(__file__))
BUILD = os.path.abspath(os.environ.get("DEDODE_BUILD_DIR", os.path.join(ROOT, "build")))
STAGE = os.path.join(BUILD, "python", "wheel", "dedode_cpp")
os.makedirs(STAGE, exist_ok=True)


class BinaryDistribution(Distribution):
    def has_ext_modules(self):  # a platform wheel: the package holds compiled code
        return True


class BuildWithCMake(build_py):
    def run(self):
        flags = ["-DDEDODE_BUILD_PYTHON=ON", "-DPython_EXECUTABLE=" + sys.executable]
        if not os.path.exists(os.path.join(BUILD, "CMakeCache.txt")):
            gen = ["-G", "Ninja"] if shutil.which("ninja") else []
            subprocess.check_call(["cmake", "-S", ROOT, "-B", BUILD, *gen, "-DCMAKE_BUILD_TYPE=Release", *flags])
        else:
            subprocess.check_call(["cmake", BUILD, *flags])
        jobs = os.environ.get("JOBS", str(len(os.sched_getaffinity(0))))
        subprocess.check_call(["cmake", "--build", BUILD, "--target", "dedode_python", "-j", jobs])
        built = os.path.join(BUILD, "python", "dedode_cpp")
        shutil.rmtree(STAGE)
        os.makedirs(os.path.join(STAGE, "models"))
        for f in glob.glob(os.path.join(built, "*.py")) + glob.glob(os.path.join(built, "_core*.so")):
            shutil.copy2(f, STAGE)
        # _core finds libdedode_core through $ORIGIN: the library under its soname.
        libs = sorted(glob.glob(os.path.join(BUILD, "src", "dedode", "libdedode_core.so.*")), key=len)
        if not libs:
            sys.exit("setup.py: libdedode_core.so was not built in " + BUILD)
        soname = os.path.basename(libs[0])
        shutil.copy2(os.path.realpath(libs[0]), os.path.join(STAGE, soname))
        for m in glob.glob(os.path.join(ROOT, "models", "dedode_*_S*.pth")):
            shutil.copy2(m, os.path.join(STAGE, "models"))
        super().run()


setup(
    name="dedode_cpp",
    version="0.1.0",
    description="DeDoDe v2 local features (detector, descriptors, LightGlue) on a fast C++ engine",
    license="MIT",
    python_requires=">=3.9",
    install_requires=[],  # numpy comes from Debian (python3-numpy); torch is optional
    packages=["dedode_cpp"],
    package_dir={"dedode_cpp": STAGE},
    package_data={"dedode_cpp": ["_core*.so", "libdedode_core.so*", "models/*.pth"]},
    distclass=BinaryDistribution,
    cmdclass={"build_py": BuildWithCMake},
    zip_safe=False,
)
