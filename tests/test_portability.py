"""The tests whose numbers come from BLAS pass with OpenBLAS forced to another kernel.

numpy's bundled OpenBLAS is built with DYNAMIC_ARCH: it picks a kernel per CPU at load time and
honours OPENBLAS_CORETYPE.  Another kernel sums in another order (with or without fused
multiply-adds), so its least-squares results differ from this machine's in their last bits, as on
another CPU.  The calibration's tests (least squares, SVD, the written files), the optimiser's and
the workspace analysis's (an SVD or a condition number per pose) run again in a subprocess with a
kernel other than the one this CPU gets, and must pass there too: they compare numbers with
tolerances, never text or bits.
"""

import ctypes
import glob
import os
import platform
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.thorough

BLAS_TESTS = ["tests/test_calibration.py", "tests/test_design.py", "tests/test_manipulability.py"]
# kernels every CPU of the architecture runs (Prescott: SSE3, OpenBLAS's generic x86-64 kernels;
# Nehalem: SSE4.2; ARMV8: the generic AArch64 kernels)
KERNELS = {"x86_64": ("Prescott", "Nehalem"), "aarch64": ("ARMV8", "CORTEXA57")}

GETTERS = ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename")
# the kernel numpy's OpenBLAS runs in a fresh process (the library is loaded with numpy)
CORENAME = f"""
import ctypes, glob, os
import numpy
lib = ctypes.CDLL(glob.glob(os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs",
                                         "libscipy_openblas*.so"))[0])
get = next(getattr(lib, n) for n in {GETTERS!r} if hasattr(lib, n))
get.restype = ctypes.c_char_p
print(get().decode())
"""


def _bundled_openblas() -> bool:
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "libscipy_openblas*.so"))
    return bool(libs) and any(hasattr(ctypes.CDLL(libs[0]), n) for n in GETTERS)


def _core(kernel: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    if kernel is not None:
        env["OPENBLAS_CORETYPE"] = kernel
    return subprocess.run(
        [sys.executable, "-c", CORENAME], env=env, capture_output=True, text=True, check=True
    ).stdout.strip()


def test_blas_dependent_tests_pass_on_another_openblas_kernel(tmp_path):
    if platform.machine() not in KERNELS or not _bundled_openblas():
        pytest.skip(f"numpy's BLAS is not the bundled OpenBLAS on {platform.machine()}: no kernel to force")
    own = _core(None)
    kernel = next((k for k in KERNELS[platform.machine()] if _core(k) != own), None)
    assert kernel is not None, f"OPENBLAS_CORETYPE is not honoured: every kernel reads {own}"
    forced = _core(kernel)
    env = {**os.environ, "OPENBLAS_CORETYPE": kernel}
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-n",
            "0",
            "-p",
            "no:cacheprovider",
            "-m",
            "not thorough",
            "--basetemp",
            str(tmp_path / "t"),
            *BLAS_TESTS,
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=3600,
    )
    tail = "\n".join(res.stdout.splitlines()[-15:])
    assert res.returncode == 0, f"with OPENBLAS_CORETYPE={kernel} (kernel {forced}, this CPU's: {own}):\n{tail}"
    assert " passed" in tail and " failed" not in tail, tail
