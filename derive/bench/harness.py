"""Render, build and run the C side of the benchmark under build/bench/.

The harness (tests/bench/harness.c.j2) and its support unit (tests/bench/support.c.j2) are
rendered for the functions under test; every generator's code is its own translation unit,
compiled with the same flags, and linked with the harness into one executable per flag set
(timing) and one shared library (batches and agreement, through ctypes).
"""
from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import jinja2
import numpy as np

from ..backends.common import TEMPLATES
from ..kernels import Kernel

BENCH_TEMPLATES = TEMPLATES / "bench"
FLAG_SETS = {"-O2": ["-O2"], "-O3 -march=native": ["-O3", "-march=native"]}
COMMON_FLAGS = ["-std=c99", "-fno-lto"]
# what the harness times for each function, in this order within a pass (rotated pass by pass)
VARIANTS = ("ours", "casadi", "casadi_ir", "sympy", "empty", "empty_casadi")


@dataclass
class Sources:
    """The C files of one benchmark build, in ``folder``."""

    folder: Path
    kernel_units: dict        # generator -> list of .c files
    harness: Path
    support: Path
    inputs: Path
    include: Path


def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.FileSystemLoader(str(BENCH_TEMPLATES)), undefined=jinja2.StrictUndefined,
                              trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)


def _function_view(k: Kernel, casadi_sizes: dict) -> dict:
    inputs = [{"name": a.name, "size": a.size, "shape": a.shape} for a in k.inputs]
    outputs, offset = [], 0
    for a in k.outputs:
        outputs.append({"name": a.name, "size": a.size, "offset": offset})
        offset += a.size
    params = [f"const double {a.name}[{a.size}]" if a.shape else f"double {a.name}" for a in k.inputs]
    params += [f"double {a.name}[{a.size}]" for a in k.outputs]
    call = [f"in_{a.name} + {a.size} * i" if a.shape else f"in_{a.name}[i]" for a in k.inputs]
    call += [a.name for a in k.outputs]
    return {"name": k.name, "inputs": inputs, "outputs": outputs, "out_size": offset,
            "params": ", ".join(params), "call_args": ", ".join(call), "casadi": casadi_sizes}


def write_sources(folder: Path, prefix: str, generated_c: Path, kernels: list[Kernel], rivals: dict,
                  casadi_sizes: dict, inputs: dict) -> Sources:
    """rivals: {generator: {function: Rival}}; casadi_sizes: {(generator, function): work sizes};
    inputs: {arg name: (N, size) array}."""
    folder.mkdir(parents=True, exist_ok=True)
    include = folder / "include"
    include.mkdir(exist_ok=True)
    shutil.copy(generated_c / f"{prefix}.h", include / f"{prefix}.h")
    ours = folder / f"{prefix}.c"
    shutil.copy(generated_c / f"{prefix}.c", ours)
    units = {"ours": [ours], "casadi": [], "casadi_ir": [], "sympy": []}
    for gen in ("casadi", "casadi_ir"):
        for k in kernels:
            path = folder / f"{gen}_{k.name}.c"
            path.write_text(rivals[gen][k.name].source)
            units[gen].append(path)
    sym = folder / "sympy_kernels.c"
    sym.write_text("/* SymPy's plain route: cse + ccode, assembled by derive/bench/rivals.py */\n"
                   "#include <math.h>\n\n" + "\n".join(rivals["sympy"][k.name].source for k in kernels))
    units["sympy"].append(sym)
    views = [_function_view(k, {gen: casadi_sizes[(gen, k.name)] for gen in ("casadi", "casadi_ir")})
             for k in kernels]
    names = []
    for k in kernels:
        for a in k.inputs:
            if a.name not in names:
                names.append(a.name)
    arrays = [{"name": n, "size": int(np.prod(inputs[n].shape[1:], dtype=int))} for n in names]
    env = _env()
    ctx = {"prefix": prefix, "PREFIX": prefix.upper(), "functions": views, "arrays": arrays, "variants": VARIANTS}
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
    return Sources(folder, units, harness, support, blob, include)


def _gcc(args, cwd):
    res = subprocess.run(["gcc", *args], capture_output=True, text=True, cwd=cwd)
    if res.returncode != 0:
        raise RuntimeError(f"gcc {' '.join(args)} failed:\n{res.stderr}")


@dataclass
class Build:
    flags: str
    executable: Path
    objects: dict             # generator -> list of object files


def build(src: Sources, flags: str, shared: bool = False) -> Build:
    """Compile every unit with ``flags``; link the harness (or, with ``shared``, a library)."""
    tag = flags.replace(" ", "").replace("-", "_").strip("_") + ("_pic" if shared else "")
    out = src.folder / tag
    out.mkdir(exist_ok=True)
    opts = COMMON_FLAGS + FLAG_SETS[flags] + (["-fPIC"] if shared else []) + [f"-I{src.include}"]
    objects = {}
    for gen, files in src.kernel_units.items():
        objects[gen] = []
        for c in files:
            obj = out / (c.stem + ".o")
            _gcc([*opts, "-c", str(c), "-o", str(obj)], out)
            objects[gen].append(obj)
    support = out / "support.o"
    _gcc([*opts, "-c", str(src.support), "-o", str(support)], out)
    all_objs = [str(o) for objs in objects.values() for o in objs] + [str(support)]
    if shared:
        exe = out / "libbench.so"
        _gcc([*opts, "-shared", "-o", str(exe), *all_objs, "-lm"], out)
    else:
        harness = out / "harness.o"
        _gcc([*opts, "-D_POSIX_C_SOURCE=199309L", "-c", str(src.harness), "-o", str(harness)], out)
        exe = out / "harness"
        _gcc([*opts, "-o", str(exe), str(harness), *all_objs, "-lm"], out)
    return Build(flags, exe, objects)


def run_timing(b: Build, inputs: Path, passes: int, target_ms: float) -> dict:
    res = subprocess.run([str(b.executable), str(inputs), str(passes), str(target_ms)], capture_output=True,
                         text=True, check=True)
    return json.loads(res.stdout)


class BatchLibrary:
    """ctypes over the batch entry points: one call per array of poses."""

    def __init__(self, path: Path, kernels: list[Kernel]):
        self.lib = ctypes.CDLL(str(path))
        self.kernels = {k.name: k for k in kernels}

    def __call__(self, generator: str, fn: str, inputs: dict):
        """inputs: {arg name: (n, ...) float64 array}; returns ([(n, size) outputs], status)."""
        k = self.kernels[fn]
        n = next(iter(inputs.values())).shape[0]
        ins = [np.ascontiguousarray(inputs[a.name], dtype=np.float64) for a in k.inputs]
        outs = [np.empty((n, a.size)) for a in k.outputs]
        status = np.empty(n, dtype=np.int8)
        f = getattr(self.lib, f"batch_{generator}_{fn}")
        f(ctypes.c_size_t(n), *[x.ctypes.data_as(ctypes.c_void_p) for x in ins + outs],
          status.ctypes.data_as(ctypes.c_void_p))
        return outs, status
