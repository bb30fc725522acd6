"""The generated C, compiled on first use into a cache under build/, and bound with ctypes.

The library holds the generated ``<name>.c`` and the simulation driver rendered from
``templates/c/cldk_run.c.j2`` (a loop over the CLDK step, so that a 4001-step run is one
ctypes call).  It lives in ``build/c-<hash>/``, where the hash covers the generated C and
header, the driver and the compiler flags: a regenerated kernel gets a fresh build, an
unchanged one is loaded as is.  The build goes to a temporary name and is renamed into place,
so that a crash or a concurrent build never leaves half a library.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from . import emit, verify

BUILD = emit.ROOT / "build"
LAWS = ("inverse", "transpose")


def _real(precision: str):
    return (ctypes.c_float, np.float32) if precision == "float" else (ctypes.c_double, np.float64)


def build(generated: Path, name: str, precision: str = "double", cache: Path = BUILD) -> Path:
    """The shared library for ``generated/c/<name>.c``, built unless the cache has it."""
    c_file = Path(generated) / "c" / f"{name}.c"
    header = c_file.with_suffix(".h")
    driver = emit.environment().get_template("c/cldk_run.c.j2").render(name=name, NAME=name.upper())
    digest = hashlib.sha256()
    for part in (c_file.read_bytes(), header.read_bytes(), driver.encode(),
                 " ".join(verify.STRICT_FLAGS + [precision]).encode()):
        digest.update(hashlib.sha256(part).digest())
    folder = Path(cache) / f"c-{name}-{precision}-{digest.hexdigest()[:16]}"
    lib = folder / f"lib{name}_{precision}.so"
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        src = Path(tmp) / f"{name}_cldk_run.c"
        src.write_text(driver, encoding="utf-8")
        built = verify.build_c(c_file, precision, Path(tmp), extra_sources=[src])
        os.replace(built, lib)
    return lib


class CBackend:
    """The generated C API through ctypes, plus the driver loop ``<name>_cldk_run``."""

    def __init__(self, generated: Path, name: str, precision: str = "double", kernels: list | None = None,
                 cache: Path = BUILD):
        """``kernels`` (the Kernel list) also binds every kernel, as ``self.kernels.call``."""
        self.lib_path = build(generated, name, precision, cache)
        self.lib, self.name = ctypes.CDLL(str(self.lib_path)), name
        self.kernels = verify.CKernels(self.lib_path, name, kernels, precision) if kernels else None
        self.real, self.np_real = _real(precision)
        ptr = ctypes.POINTER(self.real)
        f = getattr(self.lib, f"{name}_dk_newton")
        f.restype = ctypes.c_int
        f.argtypes = [ptr, ptr, ctypes.c_int, self.real, ptr, ctypes.POINTER(ctypes.c_int)]
        self._dk = f
        f = getattr(self.lib, f"{name}_cldk_run")
        f.restype = ctypes.c_long
        f.argtypes = [ctypes.c_int, ctypes.c_long, ptr, ptr, ptr, ptr, self.real, ptr, ptr, ptr,
                      ctypes.POINTER(ctypes.c_byte)]
        self._run = f

    def _ptr(self, arr):
        return arr.ctypes.data_as(ctypes.POINTER(self.real))

    def dk_newton(self, q, p_seed=None, max_iter: int = 50, tol: float = 1e-9):
        """(status, p or None, iterations) of one call; ``p_seed`` None passes NULL."""
        qa = np.ascontiguousarray(q, dtype=self.np_real)
        seed = None if p_seed is None else np.ascontiguousarray(p_seed, dtype=self.np_real)
        out = np.full(3, np.nan, dtype=self.np_real)
        iters = ctypes.c_int(-1)
        status = self._dk(self._ptr(qa), None if seed is None else self._ptr(seed), int(max_iter),
                          self.real(tol), self._ptr(out), ctypes.byref(iters))
        good = status in (0, 1)
        return status, (out.astype(np.float64) if good else None), iters.value

    def cldk_run(self, law: str, p0, qd, qd_dot, K, dt: float):
        """Every step of a sampled run: (rows completed, p, v, e, status) with n rows each."""
        qd = np.ascontiguousarray(qd, dtype=self.np_real)
        qdd = np.ascontiguousarray(qd_dot, dtype=self.np_real)
        n = qd.shape[0]
        p0 = np.ascontiguousarray(p0, dtype=self.np_real)
        Kc = np.ascontiguousarray(np.reshape(K, 9), dtype=self.np_real)
        p, v, e = (np.full((n, 3), np.nan, dtype=self.np_real) for _ in range(3))
        status = np.full(n, -1, dtype=np.int8)
        done = self._run(LAWS.index(law), n, self._ptr(p0), self._ptr(qd), self._ptr(qdd), self._ptr(Kc),
                         self.real(dt), self._ptr(p), self._ptr(v), self._ptr(e),
                         status.ctypes.data_as(ctypes.POINTER(ctypes.c_byte)))
        return int(done), p.astype(np.float64), v.astype(np.float64), e.astype(np.float64), status
