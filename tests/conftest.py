import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from derive import geometry, output, pipeline, runtime
from derive.machine import NumpyMachine

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"
SKEWED = Path(__file__).parent / "geometries" / "skewed.toml"
LARGE = Path(__file__).parent / "geometries" / "large.toml"         # equilateral, a = 800, b = 250 mm
COMPACT = Path(__file__).parent / "geometries" / "compact.toml"     # equilateral, asymmetric angle ranges
# the whole machine: the two shipped wrists, a wrist with narrow limits, a rigid tool
TOOL_GEOMETRIES = {
    "wrist": ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml",
    "ac": ROOT / "derive" / "geometries" / "tricept_hp1_ac_head.toml",
    "limited": ROOT / "tests" / "geometries" / "limited_wrist.toml",
    "rigid": ROOT / "tests" / "geometries" / "rigid_tool.toml",
}


def run_cli(*args, cwd=ROOT, env=None):
    """Run `python -m derive ...` as a user would; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "derive", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True)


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


@pytest.fixture(scope="session")
def skewed_out(tmp_path_factory):
    """tests/geometries/skewed.toml regenerated once, kernels and figures, as a user would (into a
    folder that does not exist yet)."""
    out = tmp_path_factory.mktemp("skewed") / "generated"
    res = run_cli("regenerate", "--geometry", SKEWED, "--out", out)
    assert res.returncode == 0, res.stderr
    return out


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


@pytest.fixture(scope="session")
def tool_built(tmp_path_factory):
    """Every geometry of TOOL_GEOMETRIES generated once (no figures) and compiled in double and float."""
    out = {}
    for key, path in TOOL_GEOMETRIES.items():
        geo = geometry.load(path)
        gen = pipeline.generate(geo)
        folder = tmp_path_factory.mktemp(f"tool-{key}")
        output.write_tree(gen.files, folder / "out")
        folder = folder / "out"
        c = {prec: runtime.CLibrary(runtime.compile_library(folder / "c" / f"{geo.name}.c", prec, folder),
                                    geo.name, gen.kernels, prec) for prec in ("double", "float")}
        py = runtime.load_python(folder, geo.name)
        out[key] = Built(geo, gen, folder, c, py, NumpyMachine(geo, parallel=py))
    return out
