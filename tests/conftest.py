import fcntl
import os
import pickle
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from derive import geometry, output, pipeline, runtime
from derive.machine import NumpyMachine

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"
SKEWED = Path(__file__).parent / "geometries" / "skewed.toml"
LARGE = Path(__file__).parent / "geometries" / "large.toml"  # equilateral, a = 800, b = 250 mm
COMPACT = Path(__file__).parent / "geometries" / "compact.toml"  # equilateral, asymmetric angle ranges
# the HP1's parallel part as the least geometry file says it, for tests that edit the text
HP1_TOML = """name = "tricept"
[base]
side = 600.0
[platform]
side = 173.0
[workspace]
r = [930.0, 1530.0]
alpha_deg = [-60.0, 60.0]
beta_deg = [-60.0, 60.0]
"""
# the whole machine: the two shipped wrists, a wrist with narrow limits, a rigid tool
TOOL_GEOMETRIES = {
    "wrist": ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml",
    "ac": ROOT / "derive" / "geometries" / "tricept_hp1_ac_head.toml",
    "limited": ROOT / "tests" / "geometries" / "limited_wrist.toml",
    "rigid": ROOT / "tests" / "geometries" / "rigid_tool.toml",
}


def run_cli(*args, cwd=ROOT, env=None):
    """Run `python -m derive ...` as a user would; returns the CompletedProcess."""
    return subprocess.run(
        [sys.executable, "-m", "derive", *map(str, args)], cwd=cwd, env=env, capture_output=True, text=True
    )


@pytest.fixture(scope="session")
def hp1():
    return geometry.load(geometry.DEFAULT_GEOMETRY)


@pytest.fixture(scope="session")
def hp1_generated(hp1):
    return pipeline.generate(hp1)


@pytest.fixture(scope="session")
def py_kernels():
    return runtime.import_python(GENERATED / "python" / "tricept.py")


@pytest.fixture(scope="session")
def c_build(tmp_path_factory):
    return tmp_path_factory.mktemp("c-build")


@pytest.fixture(scope="session")
def c_kernels(hp1_generated, c_build):
    """The committed generated C, compiled with the strict warning set, in double and float."""
    out = {}
    for prec in ("double", "float"):
        lib = runtime.compile_library(GENERATED / "c" / "tricept.c", prec, c_build)
        out[prec] = runtime.CLibrary(lib, "tricept", hp1_generated.kernels, prec)
    return out


@pytest.fixture(scope="session")
def skewed():
    return geometry.load(SKEWED)


def shared(tmp_path_factory, name: str, make):
    """``make(folder)``'s result, made once per test session however many xdist workers ask: the
    first makes it in a folder of the session's shared temporary root (under a lock) and pickles it
    there, the others wait for it and load it.  For what is read only: generated trees, libraries."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder, done = root / name, root / f"{name}.pickle"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            folder.mkdir()
            result = make(folder)
            tmp = done.with_suffix(".tmp")
            tmp.write_bytes(pickle.dumps(result))
            tmp.rename(done)
    return pickle.loads(done.read_bytes())


@pytest.fixture(scope="session")
def skewed_out(tmp_path_factory):
    """tests/geometries/skewed.toml regenerated once, kernels and figures, as a user would (into a
    folder that does not exist yet)."""

    def make(folder):
        out = folder / "generated"
        res = run_cli("regenerate", "--geometry", SKEWED, "--out", out)
        assert res.returncode == 0, res.stderr
        return out

    return shared(tmp_path_factory, "skewed", make)


@pytest.fixture(scope="session")
def skewed_kernels(skewed_out):
    return runtime.import_python(skewed_out / "python" / "skewed.py")


@dataclass
class Built:
    geo: geometry.Geometry
    gen: pipeline.Generated
    folder: Path
    c: dict
    py: object
    nm: NumpyMachine

    @property
    def name(self):
        return self.geo.name

    @property
    def kernels(self):
        return {k.name: k for k in self.gen.kernels}


def _build_tools(root: Path) -> dict:
    made = {}
    for key, path in TOOL_GEOMETRIES.items():
        geo = geometry.load(path)
        gen = pipeline.generate(geo)
        folder = root / f"tool-{key}" / "out"
        output.write_tree(gen.files, folder)
        libs = {
            prec: runtime.compile_library(folder / "c" / f"{geo.name}.c", prec, folder) for prec in ("double", "float")
        }
        made[key] = (geo, gen, folder, libs)
    return made


@pytest.fixture(scope="session")
def tool_built(tmp_path_factory):
    """Every geometry of TOOL_GEOMETRIES generated once per session (no figures) and compiled in
    double and float."""
    out = {}
    for key, (geo, gen, folder, libs) in shared(tmp_path_factory, "tool-built", _build_tools).items():
        c = {prec: runtime.CLibrary(lib, geo.name, gen.kernels, prec) for prec, lib in libs.items()}
        py = runtime.load_python(folder, geo.name)
        out[key] = Built(geo, gen, folder, c, py, NumpyMachine(geo, parallel=py))
    return out


def machine_poses(nm, n, seed, spill=0.0):
    """n random platform positions p inside the workspace box (widened by ``spill``, a fraction of
    each range) and wrist angles inside the limits of the numpy reference ``nm``'s geometry."""
    rng = np.random.default_rng(seed)
    g = nm.geo

    def span(lo, hi):
        w = (hi - lo) * spill
        return rng.uniform(lo - w, hi + w, n)

    r, al, be = span(*g.r_range), span(*g.alpha_range), span(*g.beta_range)
    p = np.stack([r * np.sin(al) * np.cos(be), r * np.sin(be), r * np.cos(al) * np.cos(be)], -1)
    theta = rng.uniform(nm.limits[:, 0], nm.limits[:, 1], (n, nm.n)) if nm.n else None
    return p, theta
