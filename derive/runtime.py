"""Building and loading generated code at run time: the C through ctypes, the Python by import.

One binder (:class:`CLibrary`) serves every user of the generated C: the verification, the
simulator, the figures, the harnesses and the benchmark.  A library is compiled with the strict
warning set into a cache folder keyed by the hash of the generated files, the host driver and
the flags (``$DERIVE_CACHE``, else ``$XDG_CACHE_HOME/tricept-derive``, else
``~/.cache/tricept-derive``): a regenerated kernel gets a fresh build, an unchanged one is loaded
as is.  Builds go to a temporary name and are renamed into place, so a crash or a concurrent
build never leaves half a library.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from .backends.common import environment
from .conventions.status import DEFINED

STRICT_FLAGS = [
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Wconversion",
    "-Wdouble-promotion",
    "-Wshadow",
    "-Werror",
]
LAWS = ("inverse", "transpose")
DRIVER_TEMPLATE = "c/cldk_run.c.j2"  # the host-side CLDK loop (not part of the generated API)


def cache_dir() -> Path:
    if os.environ.get("DERIVE_CACHE"):
        return Path(os.environ["DERIVE_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "tricept-derive"


def compile_library(
    c_file: Path, precision: str, out_dir: Path, extra_sources=(), lib_name: str | None = None, defines=()
) -> Path:
    """Compile the generated C (and ``extra_sources``, with its folder on the include path) into a
    shared library, with the strict warning set; RuntimeError with gcc's message on failure."""
    name = Path(c_file).stem
    lib = Path(out_dir) / (lib_name or f"lib{name}_{precision}.so")
    flags = STRICT_FLAGS + ["-O2", "-fPIC", "-shared", f"-I{Path(c_file).parent}", *defines]
    if precision == "float":
        flags.append(f"-D{name.upper()}_USE_FLOAT")
    cmd = ["gcc", *flags, "-o", str(lib), str(c_file), *map(str, extra_sources), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"gcc failed on {c_file}:\n{res.stderr}")
    return lib


def cached_library(generated: Path, name: str, precision: str = "double", cache: Path | None = None) -> Path:
    """The shared library of ``generated/c/<name>.c`` with the CLDK driver, built unless cached."""
    c_file = Path(generated) / "c" / f"{name}.c"
    header = c_file.with_suffix(".h")
    driver = environment().get_template(DRIVER_TEMPLATE).render(name=name, NAME=name.upper())
    digest = hashlib.sha256()
    for part in (
        c_file.read_bytes(),
        header.read_bytes(),
        driver.encode(),
        " ".join(STRICT_FLAGS + [precision]).encode(),
    ):
        digest.update(hashlib.sha256(part).digest())
    folder = Path(cache or cache_dir()) / f"c-{name}-{precision}-{digest.hexdigest()[:16]}"
    lib = folder / f"lib{name}_{precision}.so"
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        src = Path(tmp) / f"{name}_cldk_run.c"
        src.write_text(driver, encoding="utf-8")
        os.replace(compile_library(c_file, precision, Path(tmp), extra_sources=[src]), lib)
    return lib


class CLibrary:
    """ctypes calls into a compiled library of generated C: every kernel of ``kernels`` (the
    Kernel list), ``dk_newton``, and the driver loop ``<name>_cldk_run`` when it is linked in."""

    def __init__(self, lib_path: Path, name: str, kernels=(), precision: str = "double"):
        self.path, self.name, self.precision = Path(lib_path), name, precision
        self.lib = ctypes.CDLL(str(lib_path))
        self.real = ctypes.c_float if precision == "float" else ctypes.c_double
        self.np_real = np.float32 if precision == "float" else np.float64
        self.kernels = {k.name: k for k in kernels}
        for k in kernels:
            f = getattr(self.lib, f"{name}_{k.name}")
            f.restype = ctypes.c_int
            f.argtypes = [self.real if not a.shape else ctypes.POINTER(self.real) for a in k.inputs] + [
                ctypes.POINTER(self.real)
            ] * len(k.outputs)
        ptr = ctypes.POINTER(self.real)
        self._dk = self._bind(
            "dk_newton", ctypes.c_int, [ptr, ptr, ctypes.c_int, self.real, ptr, ctypes.POINTER(ctypes.c_int)]
        )
        self._run = self._bind(
            "cldk_run",
            ctypes.c_long,
            [ctypes.c_int, ctypes.c_long, ptr, ptr, ptr, ptr, self.real, ptr, ptr, ptr, ctypes.POINTER(ctypes.c_byte)],
        )
        self._tool_fk = self._bind("tool_fk", ctypes.c_int, [ptr, ptr, ptr, ctypes.POINTER(ctypes.c_int)])

    def _bind(self, fn: str, restype, argtypes):
        f = getattr(self.lib, f"{self.name}_{fn}", None)
        if f is not None:
            f.restype, f.argtypes = restype, argtypes
        return f

    def _ptr(self, arr):
        return arr.ctypes.data_as(ctypes.POINTER(self.real))

    def call(self, fn: str, args: dict, sentinel: float = 12345.0):
        """(status, outputs as float64 arrays) of one call; outputs start filled with ``sentinel``."""
        k = self.kernels[fn]
        cargs = []
        for a in k.inputs:
            if a.optional and args.get(a.name) is None:
                cargs.append(None)  # NULL
            elif a.shape:
                cargs.append((self.real * a.size)(*[self.real(v) for v in np.ravel(args[a.name]).astype(self.np_real)]))
            else:
                cargs.append(self.real(float(self.np_real(args[a.name]))))
        outs = [(self.real * a.size)(*([sentinel] * a.size)) for a in k.outputs]
        status = getattr(self.lib, f"{self.name}_{fn}")(*cargs, *outs)
        return status, [np.array(o[:], dtype=np.float64) for o in outs]

    def dk_newton(self, q, p_seed=None, max_iter: int = 50, tol: float = 1e-9):
        """(status, p or None, iterations) of one call; ``p_seed`` None passes NULL."""
        qa = np.ascontiguousarray(q, dtype=self.np_real)
        seed = None if p_seed is None else np.ascontiguousarray(p_seed, dtype=self.np_real)
        out = np.full(3, np.nan, dtype=self.np_real)
        iters = ctypes.c_int(-1)
        status = self._dk(
            self._ptr(qa),
            None if seed is None else self._ptr(seed),
            int(max_iter),
            self.real(tol),
            self._ptr(out),
            ctypes.byref(iters),
        )
        return status, (out.astype(np.float64) if status in DEFINED else None), iters.value

    def tool_fk(self, joints, p_seed=None):
        """(status, T or None, iterations) of one call of tool_fk; ``p_seed`` None passes NULL."""
        ja = np.ascontiguousarray(joints, dtype=self.np_real)
        seed = None if p_seed is None else np.ascontiguousarray(p_seed, dtype=self.np_real)
        out = np.full(12, np.nan, dtype=self.np_real)
        iters = ctypes.c_int(-1)
        status = self._tool_fk(
            self._ptr(ja), None if seed is None else self._ptr(seed), self._ptr(out), ctypes.byref(iters)
        )
        return status, (out.astype(np.float64) if status in DEFINED else None), iters.value

    def cldk_run(self, law: str, p0, qd, qd_dot, K, dt: float):
        """Every step of a sampled run: (rows completed, p, v, e, status) with n rows each."""
        if self._run is None:
            raise RuntimeError(f"{self.path} has no CLDK driver (load it with load_c)")
        qd = np.ascontiguousarray(qd, dtype=self.np_real)
        qdd = np.ascontiguousarray(qd_dot, dtype=self.np_real)
        n = qd.shape[0]
        p0 = np.ascontiguousarray(p0, dtype=self.np_real)
        Kc = np.ascontiguousarray(np.reshape(K, 9), dtype=self.np_real)
        p, v, e = (np.full((n, 3), np.nan, dtype=self.np_real) for _ in range(3))
        status = np.full(n, -1, dtype=np.int8)
        done = self._run(
            LAWS.index(law),
            n,
            self._ptr(p0),
            self._ptr(qd),
            self._ptr(qdd),
            self._ptr(Kc),
            self.real(dt),
            self._ptr(p),
            self._ptr(v),
            self._ptr(e),
            status.ctypes.data_as(ctypes.POINTER(ctypes.c_byte)),
        )
        return int(done), p.astype(np.float64), v.astype(np.float64), e.astype(np.float64), status


def load_c(generated: Path, name: str, precision: str = "double", kernels=(), cache: Path | None = None) -> CLibrary:
    """The generated C of ``generated`` with the CLDK driver, from the build cache."""
    return CLibrary(cached_library(generated, name, precision, cache), name, kernels, precision)


def import_python(py_file: Path):
    """A generated Python module, imported from its file (not from sys.path)."""
    spec = importlib.util.spec_from_file_location(f"_generated_{Path(py_file).stem}", py_file)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def load_python(generated: Path, name: str):
    return import_python(Path(generated) / "python" / f"{name}.py")
