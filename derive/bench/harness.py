"""Render, build and run the C side of the benchmark.

The harness (templates/bench/harness.c.j2) and its support unit (templates/bench/support.c.j2)
are rendered for the functions under test; every generator's code is its own translation unit
(SymForce's a C++ one), compiled with the same optimisation flags, and linked with the harness
into one executable per flag set (timing) and one shared library (batches and agreement,
through ctypes).
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import jinja2
import numpy as np

from . import pipeline_access as pa

FLAG_SETS = {"-O2": ["-O2"], "-O3 -march=native": ["-O3", "-march=native"]}
# every unit: no LTO (a kernel is never inlined into the harness), NDEBUG (Eigen's assertions off,
# as in a release build; our C and CasADi's have none)
COMMON_FLAGS = ["-fno-lto", "-DNDEBUG"]
C_FLAGS = ["-std=c99"]
CXX_FLAGS = ["-std=c++17"]
EIGEN_INCLUDE = Path("/usr/include/eigen3")


def environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(pa.TEMPLATES)),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


@dataclass
class Variant:
    """One thing the harness times for one function."""

    key: str  # ours, ours_nochecks, casadi, casadi_ad_adj, symforce_inv, sympy, empty, ...
    conv: str  # ours (status), plain (int, our argument order), casadi (arg, res, iw, w, mem)
    unit: str | None = None  # the unit (a key of Sources.units) that defines it; None for the floors
    sizes: dict = field(default_factory=dict)

    @property
    def symbol(self) -> str:
        return self.key


@dataclass
class Sources:
    """The source files of one benchmark build, in ``folder``."""

    folder: Path
    units: dict  # unit name -> list of source files (.c or .cc)
    variants: dict  # function -> [Variant]
    harness: Path
    support: Path
    inputs: Path
    include: list


def _function_view(k: pa.Kernel, variants: list) -> dict:
    inputs = [{"name": a.name, "size": a.size, "shape": a.shape} for a in k.inputs]
    outputs, offset = [], 0
    for a in k.outputs:
        outputs.append({"name": a.name, "size": a.size, "offset": offset})
        offset += a.size
    params = [f"const double {a.name}[{a.size}]" if a.shape else f"double {a.name}" for a in k.inputs]
    params += [f"double {a.name}[{a.size}]" for a in k.outputs]
    call = [f"in_{a.name} + {a.size} * i" if a.shape else f"in_{a.name}[i]" for a in k.inputs]
    call += [a.name for a in k.outputs]
    return {
        "name": k.name,
        "inputs": inputs,
        "outputs": outputs,
        "out_size": offset,
        "params": ", ".join(params),
        "call_args": ", ".join(call),
        "variants": [{"key": v.key, "conv": v.conv, "sizes": v.sizes} for v in variants],
    }


def write_sources(
    folder: Path,
    prefix: str,
    generated_c: Path,
    kernels: list,
    rivals: dict,
    nochecks: str,
    symforce: dict | None,
    inputs: dict,
) -> Sources:
    """rivals: {function: [Rival]} (CasADi, SymPy, wrenfold; each its own unit but SymPy's plain route,
    with the headers it includes put in the include folder); nochecks: the C of ours without checks;
    symforce: the summary of :mod:`derive.bench.symforce_rival` (its unit, variants per function)
    or None; inputs: {arg name: (N, size) array}."""
    folder.mkdir(parents=True, exist_ok=True)
    include = folder / "include"
    include.mkdir(exist_ok=True)
    shutil.copy(generated_c / f"{prefix}.h", include / f"{prefix}.h")
    ours = folder / f"{prefix}.c"
    shutil.copy(generated_c / f"{prefix}.c", ours)
    units = {"ours": [ours]}
    (folder / "ours_nochecks.c").write_text(nochecks)
    units["ours_nochecks"] = [folder / "ours_nochecks.c"]
    sympy_parts = []
    variants = {}
    for k in kernels:
        vs = [Variant("ours", "ours", "ours"), Variant("ours_nochecks", "plain", "ours_nochecks")]
        for rv in rivals[k.name]:
            if rv.variant == "sympy":
                sympy_parts.append(rv.source)
                vs.append(Variant("sympy", "plain", "sympy"))
                continue
            path = folder / f"{rv.variant}_{k.name}{rv.suffix}"
            path.write_text(rv.source)
            for rel, text in rv.headers.items():
                (include / rel).parent.mkdir(parents=True, exist_ok=True)
                (include / rel).write_text(text)
            units.setdefault(rv.variant, []).append(path)
            vs.append(Variant(rv.variant, rv.convention, rv.variant, rv.sizes))
        if symforce:
            for made in symforce["functions"].get(k.name, []):
                vs.append(Variant(made["variant"], "plain", "symforce"))
        casadi_sizes = next(v.sizes for v in vs if v.conv == "casadi")
        vs += [Variant("empty", "ours"), Variant("empty_casadi", "casadi", None, casadi_sizes)]
        variants[k.name] = vs
    sym = folder / "sympy_kernels.c"
    sym.write_text(
        "/* SymPy's plain route: cse + ccode, assembled by derive/bench/rivals.py */\n"
        "#include <math.h>\n\n" + "\n".join(sympy_parts)
    )
    units["sympy"] = [sym]
    if symforce:
        units["symforce"] = [Path(symforce["unit"])]
    views = [_function_view(k, variants[k.name]) for k in kernels]
    names = []
    for k in kernels:
        for a in k.inputs:
            if a.name not in names:
                names.append(a.name)
    arrays = [{"name": n, "size": int(np.prod(inputs[n].shape[1:], dtype=int))} for n in names]
    env = environment()
    ctx = {"prefix": prefix, "PREFIX": prefix.upper(), "functions": views, "arrays": arrays}
    harness = folder / "harness.c"
    harness.write_text(env.get_template("harness.c.j2").render(**ctx))
    support = folder / "support.c"
    support.write_text(env.get_template("support.c.j2").render(**ctx))
    blob = folder / "inputs.bin"
    n = next(iter(inputs.values())).shape[0]
    with open(blob, "wb") as f:
        np.array([n], dtype=np.float64).tofile(f)
        for a in arrays:
            np.ascontiguousarray(inputs[a["name"]], dtype=np.float64).reshape(n, -1).tofile(f)
    return Sources(folder, units, variants, harness, support, blob, [include, EIGEN_INCLUDE])


def compile_unit(source: Path, obj: Path, flags: list, include: list, cwd: Path) -> None:
    cxx = source.suffix == ".cc"
    cmd = [
        "g++" if cxx else "gcc",
        *(CXX_FLAGS if cxx else C_FLAGS),
        *COMMON_FLAGS,
        *flags,
        *[f"-I{d}" for d in include],
        "-c",
        str(source),
        "-o",
        str(obj),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr}")


def _link(args, cwd):
    res = subprocess.run(["g++", *args], capture_output=True, text=True, cwd=cwd)
    if res.returncode != 0:
        raise RuntimeError(f"g++ {' '.join(args)} failed:\n{res.stderr}")


@dataclass
class Build:
    flags: str
    executable: Path
    objects: dict  # unit name -> list of object files


def build(src: Sources, flags: str, shared: bool = False) -> Build:
    """Compile every unit with ``flags``; link the harness (or, with ``shared``, a library).
    The link is g++'s (SymForce's unit is C++)."""
    tag = flags.replace(" ", "").replace("-", "_").strip("_") + ("_pic" if shared else "")
    out = src.folder / tag
    out.mkdir(exist_ok=True)
    opts = FLAG_SETS[flags] + (["-fPIC"] if shared else [])
    objects = {}
    for unit, files in src.units.items():
        objects[unit] = []
        for c in files:
            obj = out / (c.stem + ".o")
            compile_unit(c, obj, opts, src.include, out)
            objects[unit].append(obj)
    support = out / "support.o"
    compile_unit(src.support, support, opts, src.include, out)
    all_objs = [str(o) for objs in objects.values() for o in objs] + [str(support)]
    if shared:
        exe = out / "libbench.so"
        _link([*opts, "-shared", "-o", str(exe), *all_objs, "-lm"], out)
    else:
        harness = out / "harness.o"
        compile_unit(src.harness, harness, [*opts, "-D_POSIX_C_SOURCE=199309L"], src.include, out)
        exe = out / "harness"
        _link([*opts, "-o", str(exe), str(harness), *all_objs, "-lm"], out)
    return Build(flags, exe, objects)


def object_of(b: Build, src: Sources, variant: Variant, fn: str) -> Path:
    objs = b.objects[variant.unit]
    if len(objs) == 1:
        return objs[0]
    return next(o for o in objs if o.stem == f"{variant.key}_{fn}")


def run_timing(b: Build, inputs: Path, passes: int, target_ms: float) -> dict:
    res = subprocess.run(
        [str(b.executable), str(inputs), str(passes), str(target_ms)], capture_output=True, text=True, check=True
    )
    return json.loads(res.stdout)


class BatchLibrary:
    """ctypes over the batch entry points: one call per array of poses."""

    def __init__(self, path: Path, kernels: list):
        self.lib = ctypes.CDLL(str(path))
        self.kernels = {k.name: k for k in kernels}

    def __call__(self, variant: str, fn: str, inputs: dict):
        """inputs: {arg name: (n, ...) float64 array}; returns ([(n, size) outputs], status)."""
        k = self.kernels[fn]
        n = next(iter(inputs.values())).shape[0]
        ins = [np.ascontiguousarray(inputs[a.name], dtype=np.float64) for a in k.inputs]
        outs = [np.empty((n, a.size)) for a in k.outputs]
        status = np.empty(n, dtype=np.int8)
        f = getattr(self.lib, f"batch_{variant}_{fn}")
        f(
            ctypes.c_size_t(n),
            *[x.ctypes.data_as(ctypes.c_void_p) for x in ins + outs],
            status.ctypes.data_as(ctypes.c_void_p),
        )
        return outs, status
