"""The LinuxCNC backend (derive/backends/linuxcnc/): the files it writes, the limits it computes, and
LinuxCNC 2.9 itself running the generated module and configuration, for the HP1 and the skewed
geometry.

The tests that need LinuxCNC (halcompile, the `linuxcnc` and `hal` Python modules of
/usr/bin/python3, root for the private worlds of derive/headless/world.py) skip with the reason where it is missing,
but fail under CI=true (.ci/run installs it).  Their measurements go to
build/linuxcnc/results.json, which docs/linuxcnc.md quotes.
"""

import configparser
import copy
import ctypes
import fcntl
import hashlib
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import threading
import tomllib
from pathlib import Path

import numpy as np
import pytest

from derive import geometry, output, pipeline, runtime
from derive.backends import linuxcnc
from derive.envelope import parallel as envelope_parallel
from derive.envelope import whole as envelope
from derive.headless import world
from tests import docs_facts
from tests.conftest import GENERATED, ROOT, SKEWED, run_cli, shared

sys.path.insert(0, str(Path(__file__).parent / "linuxcnc"))
import lcnc  # noqa: E402  (tests/linuxcnc/lcnc.py)

HERE = Path(__file__).parent / "linuxcnc"
PATH_PROGRAM = HERE / "path.ngc"
OUTSIDE_PROGRAM = HERE / "outside.ngc"
OUTSIDE_ARC_PROGRAM = HERE / "outside_arc.ngc"
RESULTS = ROOT / "build" / "linuxcnc" / "results.json"
NAMES = ("tricept", "skewed")
TOL_MM = 1e-6


# --- the generated folders (no LinuxCNC needed) ---------------------------------------------------


class Config:
    def __init__(self, geo, out: Path):
        self.geo, self.out, self.source = geo, out, out
        self.name = geo.name
        self.module = f"{geo.name}kins"
        self.folder = out / linuxcnc.FOLDER
        self.files = output.read_tree(self.folder)
        self.py = runtime.load_python(out, geo.name)
        self.ini = _ini(self.folder / f"{geo.name}.ini")

    def axis_box(self):
        lo = np.array([float(self.ini[f"AXIS_{a}"]["MIN_LIMIT"]) for a in "XYZ"])
        hi = np.array([float(self.ini[f"AXIS_{a}"]["MAX_LIMIT"]) for a in "XYZ"])
        return lo, hi

    def joint_limits(self):
        lo = np.array([float(self.ini[f"JOINT_{j}"]["MIN_LIMIT"]) for j in range(3)])
        hi = np.array([float(self.ini[f"JOINT_{j}"]["MAX_LIMIT"]) for j in range(3)])
        return lo, hi

    def home(self):
        return np.array([float(v) for v in self.ini["TRAJ"]["HOME"].split()])


# the margin every joint keeps from its speed limit: its step in one servo cycle is at most
# (1 - STEP_MARGIN) x MAX_VELOCITY x SERVO_PERIOD in every program the LinuxCNC runs command (the
# rounding of the difference of two joint commands, ~1e-13 mm or deg, is far below it)
STEP_MARGIN = 0.1


def _step_limits(ini, joints):
    """Each joint's MAX_VELOCITY x the servo period: its largest step in one servo cycle."""
    period = float(ini["EMCMOT"]["SERVO_PERIOD"]) * 1e-9
    return np.array([float(ini[f"JOINT_{j}"]["MAX_VELOCITY"]) * period for j in range(joints)])


def _ini(path):
    ini = configparser.ConfigParser(strict=False, interpolation=None, comment_prefixes=("#", ";"))
    ini.optionxform = str
    ini.read(path)
    return ini


@pytest.fixture(scope="module")
def configs(skewed_out):
    """OUT/linuxcnc for the HP1 (the committed generated/) and the skewed geometry (the session's
    regeneration, conftest.skewed_out): regenerate writes it with the kernels."""
    return {
        "tricept": Config(geometry.load(geometry.DEFAULT_GEOMETRY), GENERATED),
        "skewed": Config(geometry.load(SKEWED), skewed_out),
    }


def _record(name: str, key: str, value) -> None:
    """Merge one measurement into build/linuxcnc/results.json (under a lock: xdist-safe)."""
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    with open(RESULTS.with_suffix(".lock"), "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            data = json.loads(RESULTS.read_text())
        except (OSError, ValueError):
            data = {}
        data.setdefault("geometries", {}).setdefault(name, {})[key] = value
        data["environment"] = _environment()
        RESULTS.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def _environment():
    version = (
        subprocess.run(
            ["dpkg-query", "-W", "-f=${Version}", "linuxcnc-uspace"], capture_output=True, text=True
        ).stdout.strip()
        if shutil.which("dpkg-query")
        else ""
    )
    cpu = ""
    try:
        cpu = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        cpu = platform.processor()
    return {"linuxcnc-uspace": version, "cpu": cpu, "cores": os.cpu_count()}


def test_folder_holds_the_module_the_configuration_and_the_kernels_verbatim(configs):
    for cfg in configs.values():
        n = cfg.name
        assert sorted(cfg.files) == sorted(
            [
                f"{n}kins.c",
                f"{n}.h",
                f"{n}.c",
                f"{n}.ini",
                f"{n}.hal",
                f"{n}.tbl",
                f"{n}.var",
                "README.md",
                "manifest.json",
            ]
        )
        assert output.read_tree(cfg.folder) == {p: output.as_bytes(t) for p, t in cfg.files.items()}
        for ext in ("h", "c"):
            assert (cfg.folder / f"{n}.{ext}").read_bytes() == (cfg.source / "c" / f"{n}.{ext}").read_bytes()
        man = json.loads(cfg.files["manifest.json"])
        assert man["made_by"] == output.MARKER and man["geometry"]["sha256"] == cfg.geo.sha256
        assert man["files"] == {p: hashlib.sha256(t).hexdigest() for p, t in cfg.files.items() if p != "manifest.json"}
        assert man["kernels"] == {
            f"c/{n}.{e}": hashlib.sha256((cfg.source / "c" / f"{n}.{e}").read_bytes()).hexdigest() for e in ("h", "c")
        }
        for rel, data in cfg.files.items():
            if rel in (f"{n}.h", f"{n}.c", "manifest.json"):
                continue
            head = data.decode()[:600]
            assert "Generated by derive" in head, rel
            assert "(python -m derive regenerate or linuxcnc): DO NOT EDIT." in head, rel
            assert cfg.geo.sha256 in head and man["kernels"][f"c/{n}.c"] in head, rel


def test_cli_writes_the_same_bytes_in_another_process(configs, tmp_path):
    """`python -m derive linuxcnc --out OUT` under another hash seed gives byte-identical files."""
    cfg = configs["skewed"]
    out = tmp_path / "out"
    shutil.copytree(cfg.out, out)
    shutil.rmtree(out / linuxcnc.FOLDER)
    res = run_cli("linuxcnc", "--geometry", SKEWED, "--out", out, env={**os.environ, "PYTHONHASHSEED": "7"})
    assert res.returncode == 0, res.stderr
    assert f"to {out / 'linuxcnc'}/" in res.stdout
    assert output.read_tree(out / linuxcnc.FOLDER) == output.read_tree(cfg.folder)


def test_linuxcnc_is_an_owned_subfolder_and_nothing_else_is_overwritten(configs, tmp_path):
    cfg = configs["skewed"]
    out = tmp_path / "out"
    shutil.copytree(cfg.out, out)
    assert output.foreign_entries(out) == []  # regenerate may still replace OUT whole
    assert run_cli("linuxcnc", "--geometry", SKEWED, "--out", out).returncode == 0  # ours: replaced
    (out / "linuxcnc" / "notes.txt").write_text("mine")
    before = output.read_tree(out)
    for args, words in (
        ((SKEWED, out), "notes.txt"),
        ((geometry.DEFAULT_GEOMETRY, out), "another geometry"),
        ((SKEWED, tmp_path / "empty"), "no generated output"),
    ):
        res = run_cli("linuxcnc", "--geometry", args[0], "--out", args[1])
        assert res.returncode == 2 and words in res.stderr, res.stderr
    assert output.read_tree(out) == before


def test_makefile_target_and_cli_help():
    res = subprocess.run(
        ["make", "-n", "linuxcnc", "GEOMETRY=g.toml", "OUT=o"], cwd=ROOT, capture_output=True, text=True
    )
    assert res.returncode == 0 and "-m derive linuxcnc --geometry g.toml --out o" in res.stdout, res.stdout + res.stderr
    assert "make linuxcnc" in subprocess.run(["make", "help"], cwd=ROOT, capture_output=True, text=True).stdout
    res = run_cli("linuxcnc", "--help")
    assert res.returncode == 0 and "--out DIR" in res.stdout
    assert "linuxcnc/tricept.ini" in output.read_tree(GENERATED)  # regenerate writes it


def test_ini_and_hal_agree_with_the_machine(configs):
    for cfg in configs.values():
        ini, n = cfg.ini, cfg.name
        assert ini["KINS"]["KINEMATICS"] == cfg.module and ini["KINS"]["JOINTS"] == "3"
        assert ini["TRAJ"]["COORDINATES"] == "X Y Z" and ini["TRAJ"]["LINEAR_UNITS"] == "mm"
        for key, section in (("HALFILE", "HAL"), ("TOOL_TABLE", "EMCIO"), ("PARAMETER_FILE", "RS274NGC")):
            assert (cfg.folder / ini[section][key]).is_file()
        home = cfg.home()
        np.testing.assert_array_equal(home, linuxcnc.dk_newton.centre(cfg.geo))
        q_home = cfg.py.ik_p(home)
        lo, hi = cfg.joint_limits()
        for j in range(3):
            sec = ini[f"JOINT_{j}"]
            assert float(sec["HOME"]) == float(sec["HOME_OFFSET"]) == q_home[j]  # exactly
            assert sec["HOME_SEARCH_VEL"] == "0.0" and lo[j] < q_home[j] < hi[j]
        # the home pose is away from the parallel singularity (the configuration refuses it else)
        _, inv_cond, st = cfg.py.manipulability(home, return_status=True)
        assert st == 0 and inv_cond >= envelope_parallel.HOME_PARALLEL_MIN
        if n == "tricept":
            docs_facts.check("linuxcnc.hp1_home_inv_cond", float(inv_cond), ".3g")
            docs_facts.check("linuxcnc.home_parallel_min", envelope_parallel.HOME_PARALLEL_MIN, "g")
        hal = (cfg.folder / f"{n}.hal").read_text()
        assert "loadrt [KINS]KINEMATICS" in hal
        for j in range(3):
            assert re.search(rf"^net \S+ joint\.{j}\.motor-pos-cmd => joint\.{j}\.motor-pos-fb$", hal, re.M)


def test_joint_limits_hold_every_leg_length_of_the_workspace(configs):
    """Leg lengths at 100,000 random poses of the (r, alpha, beta) box and on a 31 x 61 x 61 grid
    with its bounds (the extremes lie on edges) are within the limits minus the margin, and the
    limits are no more than 0.05 mm wider than that."""
    rng = np.random.default_rng(5)
    for cfg in configs.values():
        geo = cfg.geo
        lo_x = np.array([geo.r_range[0], geo.alpha_range[0], geo.beta_range[0]])
        hi_x = np.array([geo.r_range[1], geo.alpha_range[1], geo.beta_range[1]])
        grid = np.stack(
            np.meshgrid(*(np.linspace(a, b, n) for a, b, n in zip(lo_x, hi_x, (31, 61, 61))), indexing="ij"), axis=-1
        ).reshape(-1, 3)
        x = np.vstack([lo_x + (hi_x - lo_x) * rng.random((100_000, 3)), grid])
        q = cfg.py.ik_x(x)
        lo, hi = cfg.joint_limits()
        m = linuxcnc.JOINT_MARGIN_MM
        assert np.all(lo <= q.min(axis=0) - m) and np.all(q.max(axis=0) + m <= hi), cfg.name
        assert np.all(q.min(axis=0) - m - lo < 0.05) and np.all(hi - (q.max(axis=0) + m) < 0.05), cfg.name


def _faces(lo, hi, n=41):
    """Points on the six faces of the box, n x n each."""
    t = np.linspace(0.0, 1.0, n)
    u, v = (g.ravel() for g in np.meshgrid(t, t, indexing="ij"))
    pts = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        for side in (lo[k], hi[k]):
            p = np.empty((u.size, 3))
            p[:, k], p[:, i], p[:, j] = side, lo[i] + u * (hi[i] - lo[i]), lo[j] + v * (hi[j] - lo[j])
            pts.append(p)
    return np.vstack(pts)


def test_axis_box_lies_inside_the_workspace_around_the_home_pose(configs):
    for cfg in configs.values():
        lo, hi = cfg.axis_box()
        grown_lo, grown_hi = lo - linuxcnc.AXIS_CHECK_MM, hi + linuxcnc.AXIS_CHECK_MM
        _, status = cfg.py.ik_p(_faces(grown_lo, grown_hi), return_status=True)
        assert np.all(status == 0), cfg.name
        rng = np.random.default_rng(3)
        _, status = cfg.py.ik_p(lo + (hi - lo) * rng.random((20_000, 3)), return_status=True)
        assert np.all(status == 0), cfg.name
        home = cfg.home()
        assert np.all(lo + linuxcnc.HOME_CLEARANCE_MM <= home) and np.all(home <= hi - linuxcnc.HOME_CLEARANCE_MM)
        # as large as the margins allow: grown past them, the box leaves the workspace
        slack = linuxcnc.AXIS_MARGIN_MM + linuxcnc.AXIS_ROUND_MM + 0.5
        assert not linuxcnc.box_inside(cfg.py, lo - slack, hi + slack), cfg.name


def test_box_test_is_sound_and_not_conservative(configs):
    """box_inside (27 points per box) over 150 random boxes near the workspace's boundary: when
    it says inside, 6 x 31 x 31 points on the faces and 2000 within are all inside; when those
    points of the box grown by 1 mm are all inside, it says inside."""
    rng = np.random.default_rng(11)
    for cfg in configs.values():
        lo, hi = cfg.axis_box()
        centre, half = (lo + hi) / 2, (hi - lo) / 2
        counts = {True: 0, False: 0}
        for _ in range(150):
            c = centre + half * rng.uniform(-1.6, 1.6, 3)
            h = half * rng.uniform(0.05, 0.8, 3)
            exact = bool(linuxcnc.box_inside(cfg.py, c - h, c + h))
            counts[exact] += 1
            pts = np.vstack([_faces(c - h, c + h, 31), c - h + 2 * h * rng.random((2000, 3))])
            _, status = cfg.py.ik_p(pts, return_status=True)
            if exact:
                assert np.all(status == 0), (cfg.name, c - h, c + h)
            _, grown = cfg.py.ik_p(_faces(c - h - 1.0, c + h + 1.0, 31), return_status=True)
            if np.all(grown == 0):
                assert exact, (cfg.name, c - h, c + h)
        assert min(counts.values()) > 10, counts


# --- the built module, called directly -----------------------------------------------------------


def _need_linuxcnc():
    reason = lcnc.missing()
    if reason:
        assert os.environ.get("CI", "").lower() != "true", f"LinuxCNC tests may not be skipped under CI: {reason}"
        pytest.skip(reason)


@pytest.fixture(scope="module")
def installed(configs, tmp_path_factory):
    """Both modules built with halcompile --compile into private folders: name -> (its output, its
    time, the .so, for ctypes and the headless runs)."""
    _need_linuxcnc()
    return {
        name: lcnc.build(cfg.folder, cfg.module, tmp_path_factory.mktemp(f"so-{name}")) for name, cfg in configs.items()
    }


def test_module_builds_with_halcompile_without_warnings(installed, configs, tmp_path):
    for name, (res, seconds, private) in installed.items():
        cfg = configs[name]
        text = res.stdout + res.stderr
        assert res.returncode == 0, text
        assert "warning" not in text.lower() and "error" not in text.lower(), text
        assert private.is_file()
        _builds_strictly(cfg.folder, cfg.module, tmp_path)
        _record(name, "build", {"halcompile_seconds": round(seconds, 2)})


STRICT = ["-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Wdouble-promotion", "-Wstrict-prototypes", "-Werror"]


def _builds_strictly(folder: Path, module: str, tmp_path: Path) -> None:
    """The module compiles with halcompile's own flags and a strict warning set on top."""
    cc = subprocess.run(
        [
            "gcc",
            *lcnc.modinc_flags(tmp_path),
            f"-I{folder}",
            *STRICT,
            "-c",
            str(folder / f"{module}.c"),
            "-o",
            str(tmp_path / f"{module}.o"),
        ],
        capture_output=True,
        text=True,
    )
    assert cc.returncode == 0, cc.stderr


class EmcPose(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("x", "y", "z", "a", "b", "c", "u", "v", "w")]


class Module:
    """kinematicsForward / kinematicsInverse of a built .so, through ctypes."""

    def __init__(self, path: Path):
        self.lib = ctypes.CDLL(str(path), mode=os.RTLD_LAZY)
        self.fwd, self.inv = self.lib.kinematicsForward, self.lib.kinematicsInverse
        self.fwd.restype = self.inv.restype = ctypes.c_int
        flags = ctypes.POINTER(ctypes.c_ulong)
        self.fwd.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.POINTER(EmcPose), flags, flags]
        self.inv.argtypes = [ctypes.POINTER(EmcPose), ctypes.POINTER(ctypes.c_double), flags, flags]
        self.lib.kinematicsType.restype = ctypes.c_int
        self.flags = (ctypes.c_ulong(0), ctypes.c_ulong(0))

    def inverse(self, p, fill=-7.0):
        q = (ctypes.c_double * 9)(*([fill] * 9))
        r = self.inv(
            ctypes.byref(EmcPose(*p, 0, 0, 0, 0, 0, 0)), q, ctypes.byref(self.flags[0]), ctypes.byref(self.flags[1])
        )
        return r, np.array(q[:3])

    def forward(self, q, seed):
        w = EmcPose(*seed, 1, 2, 3, 4, 5, 6)
        joints = (ctypes.c_double * 9)(*q, 0, 0, 0, 0, 0, 0)
        r = self.fwd(joints, ctypes.byref(w), ctypes.byref(self.flags[0]), ctypes.byref(self.flags[1]))
        return r, np.array([w.x, w.y, w.z]), (w.a, w.b, w.c, w.u, w.v, w.w)


def _poses(cfg, n, rng):
    """Random poses of the workspace box (through p_of_x), half of them widened by 10 %."""
    geo = cfg.geo
    lo = np.array([geo.r_range[0], geo.alpha_range[0], geo.beta_range[0]])
    hi = np.array([geo.r_range[1], geo.alpha_range[1], geo.beta_range[1]])
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    x = mid + half * rng.uniform(-1.0, 1.0, (n, 3)) * np.where(np.arange(n)[:, None] % 2, 1.1, 1.0)
    return cfg.py.p_of_x(x)


def test_module_matches_the_python_kernels(installed, configs):
    """kinematicsInverse = ik_p where ik_p says OK, else -1 with the joints untouched;
    kinematicsForward from a seed 1 mm off, from an unusable seed and from a far one gives the
    pose back (<= 1e-6 mm) with the leg lengths met to 1e-9 mm; impossible joints give -1 and
    leave the pose as it was."""
    rng = np.random.default_rng(2)
    for name, cfg in configs.items():
        mod = Module(installed[name][2])
        assert mod.lib.kinematicsType() == 4  # KINEMATICS_BOTH
        poses = _poses(cfg, 2000, rng)
        q_py, st = cfg.py.ik_p(poses, return_status=True)
        inside, q_c = [], []
        for i, p in enumerate(poses):
            r, q = mod.inverse(p)
            if st[i] != 0:
                assert r == -1 and np.all(q == -7.0), (name, p, st[i])
            else:
                assert r == 0
                inside.append(i)
                q_c.append(q)
        inside, q_c = np.array(inside), np.array(q_c)
        worst = {"inverse": float(np.max(np.abs(q_c - q_py[inside])))}
        seeds = {
            "near": poses[inside] + rng.normal(0, 1.0 / np.sqrt(3), (len(inside), 3)),
            "cold": np.zeros((len(inside), 3)),
            "far": poses[np.roll(inside, 1)],
        }
        for kind, seed in seeds.items():
            got = []
            for q, s0 in zip(q_c, seed):
                r, p, rest = mod.forward(q, s0)
                assert r == 0 and rest == (0, 0, 0, 0, 0, 0), (name, kind, q, s0)
                got.append(p)
            got = np.array(got)
            assert np.max(np.abs(cfg.py.ik_p(got) - q_c)) <= 1e-9, (name, kind)
            worst[kind] = float(np.max(np.abs(got - poses[inside])))
        n_ok = len(inside)
        assert n_ok > 1000
        assert worst["inverse"] <= 1e-9 and max(worst.values()) <= TOL_MM, (name, worst)
        for bad in ([0.0, 0.0, 0.0], [1500.0, -1.0, 1500.0], [np.nan, 1500.0, 1500.0], [1.0, 1.0, 1.0]):
            r, got, rest = mod.forward(bad, (11.0, 12.0, 13.0))
            assert r == -1 and list(got) == [11.0, 12.0, 13.0] and rest == (1, 2, 3, 4, 5, 6), (name, bad)
        for bad in ([np.nan, 0.0, 1000.0], [0.0, 500.0, 0.0], [0.0, 0.0, 1e6]):
            r, q = mod.inverse(bad)
            assert r == -1 and np.all(q == -7.0), (name, bad)
        _record(
            name,
            "direct_calls",
            {"poses": len(poses), "inside": n_ok, "max_deviation_mm": {k: float(f"{v:.3g}") for k, v in worst.items()}},
        )


@pytest.mark.thorough
def test_time_per_call(installed, configs, tmp_path):
    """ns per call of the built module (tests/linuxcnc/timing.c, dlopen): inverse, forward
    warm-started along a helix at the configuration's top speed (one servo cycle per step), from
    an unusable seed, and on unreachable joints (every attempt runs)."""
    exe = tmp_path / "timing"
    cc = subprocess.run(
        ["gcc", "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", str(HERE / "timing.c"), "-o", str(exe), "-ldl"],
        capture_output=True,
        text=True,
    )
    assert cc.returncode == 0, cc.stderr
    rng = np.random.default_rng(4)
    for name, cfg in configs.items():
        lo, hi = cfg.axis_box()
        (lo + (hi - lo) * rng.random((2000, 3))).astype("<f8").tofile(tmp_path / "random.bin")
        v, dt = float(cfg.ini["TRAJ"]["MAX_LINEAR_VELOCITY"]), float(cfg.ini["EMCMOT"]["SERVO_PERIOD"]) * 1e-9
        c, half = (lo + hi) / 2, (hi - lo) / 2
        radius = 0.8 * min(half[0], half[1])
        t = np.arange(5000) * dt
        path = np.stack(
            [
                c[0] + radius * np.cos(v * t / radius),
                c[1] + radius * np.sin(v * t / radius),
                c[2] + 0.8 * half[2] * np.sin(2 * np.pi * t / t[-1]),
            ],
            axis=-1,
        )
        path.astype("<f8").tofile(tmp_path / "path.bin")
        res = subprocess.run(
            [str(exe), str(installed[name][2]), str(tmp_path / "random.bin"), str(tmp_path / "path.bin")],
            capture_output=True,
            text=True,
        )
        assert res.returncode == 0, res.stdout + res.stderr
        timing = json.loads(res.stdout)
        assert timing["ok"] is True
        # recorded for docs/linuxcnc.md, never judged here (make bench is where speed is measured)
        assert all(math.isfinite(v) and v > 0 for k, v in timing.items() if k.endswith("_ns")), timing
        del timing["sink"], timing["ok"]
        _record(name, "time_per_call_ns", timing)


# --- LinuxCNC itself -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def runs(installed, configs, tmp_path_factory):
    """One headless LinuxCNC run per geometry: home, then the path, the program leaving the
    axis box, and the arc leaving the workspace."""
    out = {}
    for name, cfg in configs.items():
        scratch = tmp_path_factory.mktemp(f"run-{name}")
        data, facts = lcnc.run(
            cfg.folder, name, [PATH_PROGRAM, OUTSIDE_PROGRAM, OUTSIDE_ARC_PROGRAM], scratch, installed[name][2]
        )
        assert facts["returncode"] == 0 and "driver_error" not in data, (
            facts["stdout"][-3000:],
            facts["stderr"][-3000:],
            data.get("driver_error"),
        )
        out[name] = (data, facts)
    return out


def _table(program: dict) -> dict:
    s = np.array(program["samples"], dtype=float)
    return {col: s[:, i] for i, col in enumerate(program["columns"])}


def _stack(t, fmt, keys):
    return np.stack([t[fmt.format(k)] for k in keys], axis=-1)


def _motion_lines(path: Path) -> set[int]:
    lines = path.read_text().splitlines()
    return {i + 1 for i, line in enumerate(lines) if re.match(r"^(G18 )?G[0-3] ", line)}


@pytest.mark.parametrize("name", NAMES)
def test_headless_linuxcnc_follows_the_inverse_kinematics_along_the_path(name, runs, configs):
    """Every servo cycle of the committed path: the joints' coarse commands are the generated
    ik_p of the commanded point, the joint commands are LinuxCNC's cubic smoothing of them, the
    forward kinematics gives back the pose of the fed-back joints, all within 1e-6 mm; and at rest
    the reported position equals the command and the program's end point."""
    cfg = configs[name]
    data, facts = runs[name]
    prog = data["programs"][0]
    assert prog["errors"] == [] and prog["overruns"] == 0
    t = _table(prog)
    assert np.all(np.diff(t["sampleno"]) == 1), "samples lost"
    kins = cfg.module
    assert np.all(np.diff(t[f"{kins}.fwd-calls"]) == 1), "one forward call per servo cycle"
    p = _stack(t, "axis.{}.pos-cmd", "xyz")
    coarse = _stack(t, "joint.{}.coarse-pos-cmd", range(3))
    cmd = _stack(t, "joint.{}.pos-cmd", range(3))
    fb = _stack(t, "joint.{}.pos-fb", range(3))
    fwd = _stack(t, kins + ".fwd-{}", "xyz")
    q, st = cfg.py.ik_p(p, return_status=True)
    assert np.all(st == 0)
    dev = {"coarse_cmd_vs_ik": float(np.max(np.abs(coarse - q)))}
    # motion's cubic interpolator at one trajectory point per servo cycle:
    # pos-cmd(k) = (c(k-3) + 4 c(k-2) + c(k-1)) / 6, c the coarse points
    smooth = (q[:-3] + 4 * q[1:-2] + q[2:-1]) / 6
    dev["cmd_vs_smoothed_ik"] = float(np.max(np.abs(cmd[3:] - smooth)))
    dev["cmd_vs_ik_two_cycles_before"] = float(np.max(np.abs(cmd[2:] - q[:-2])))
    dev["fb_vs_cmd_one_cycle_before"] = float(np.max(np.abs(fb[1:] - cmd[:-1])))
    p_true, _, st_true = cfg.py.dk_newton(fb, return_status=True)
    assert np.all(st_true == 0)
    dev["forward_vs_python_dk"] = float(np.max(np.abs(fwd - p_true)))
    final = prog["final"]
    lo, hi = cfg.axis_box()
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    end = np.array([mid[0], mid[1], mid[2] + 0.5 * half[2]])
    at_rest = np.subtract(final["actual_position"], final["position"])
    dev["reported_vs_commanded_at_rest"] = float(np.max(np.abs(at_rest)))
    dev["commanded_vs_program_end"] = float(np.max(np.abs(np.subtract(final["position"], end))))
    assert max(v for k, v in dev.items() if k != "cmd_vs_ik_two_cycles_before") <= TOL_MM, dev
    assert dev["cmd_vs_ik_two_cycles_before"] < 0.05, dev
    assert np.all(t[kins + ".fwd-status"] == 0) and np.ptp(t[kins + ".fwd-failures"]) == 0
    assert final["pins"]["fwd-fallbacks"] == data["home"]["after"]["pins"]["fwd-fallbacks"]
    # the path: every motion line ran, inside the axis box and the joint limits, spread over the box
    assert _motion_lines(PATH_PROGRAM) <= set(int(v) for v in t["motion.program-line"])
    assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)
    jlo, jhi = cfg.joint_limits()
    assert np.all(cmd >= jlo) and np.all(cmd <= jhi)
    spread = (p.max(axis=0) - p.min(axis=0)) / (hi - lo)
    assert np.all(spread >= 0.75), spread
    # Newton steps per call while moving (the pin, sampled every cycle)
    moving = np.any(np.abs(np.diff(fb, axis=0)) > 0, axis=1)
    it = t[kins + ".fwd-iterations"][1:][moving].astype(int)
    assert it.max() <= 3, np.unique(it, return_counts=True)  # as the module's documentation says
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / 1e-3
    # every program of the run (the path, the refused line, the arc stopped at the workspace's
    # boundary): no leg steps by more than (1 - STEP_MARGIN) x MAX_VELOCITY x the servo period in one cycle
    limit = _step_limits(cfg.ini, 3)
    worst = np.zeros(3)
    for run in data["programs"]:
        c = _stack(_table(run), "joint.{}.coarse-pos-cmd", range(3))
        worst = np.maximum(worst, np.abs(np.diff(c, axis=0)).max(axis=0, initial=0.0))
    assert np.all(worst <= limit * (1.0 - STEP_MARGIN)), (worst, limit)
    _record(
        name,
        "linuxcnc_path",
        {
            "step_per_cycle_over_limit": [round(float(v), 3) for v in worst / limit],
            "samples": len(p),
            "motion_seconds": round(prog["seconds"], 2),
            "max_speed_mm_s": round(float(speed.max()), 1),
            "iterations_while_moving": {str(k): int(np.sum(it == k)) for k in range(it.max() + 1)},
            "iterations_max": int(it.max()),
            "iterations_mean": round(float(it.mean()), 3),
            "fallbacks": final["pins"]["fwd-fallbacks"],
            "failures_before_homing": data["home"]["after"]["pins"]["fwd-failures"],
            "max_deviation_mm": {k: float(f"{v:.3g}") for k, v in dev.items()},
            "linuxcnc_run_seconds": round(facts["seconds"], 2),
        },
    )


@pytest.mark.parametrize("name", NAMES)
def test_a_move_leaving_the_axis_box_is_refused_before_any_motion_towards_it(name, runs, configs):
    cfg = configs[name]
    data, _ = runs[name]
    prog = data["programs"][1]
    assert any("would exceed Z's positive limit" in e for e in prog["errors"]), prog["errors"]
    t = _table(prog)
    p = _stack(t, "axis.{}.pos-cmd", "xyz")
    lo, hi = cfg.axis_box()
    assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)
    mid = (lo + hi) / 2
    assert np.max(np.abs(np.subtract(prog["final"]["position"], mid))) <= TOL_MM  # where the first move ended
    assert np.max(np.abs(np.subtract(prog["final"]["actual_position"], mid))) <= TOL_MM
    _record(name, "linuxcnc_outside_line", {"errors": prog["errors"]})


@pytest.mark.parametrize("name", NAMES)
def test_an_arc_leaving_the_workspace_is_stopped_at_its_boundary(name, runs, configs):
    """LinuxCNC 2.9 checks only an arc's end points; the module refuses the first pose outside
    the workspace box and LinuxCNC stops: no joint command ever belongs to a pose outside."""
    cfg = configs[name]
    data, _ = runs[name]
    prog = data["programs"][2]
    assert "kinematicsInverse failed" in prog["errors"], prog["errors"]
    t = _table(prog)
    p = _stack(t, "axis.{}.pos-cmd", "xyz")
    coarse = _stack(t, "joint.{}.coarse-pos-cmd", range(3))
    cmd = _stack(t, "joint.{}.pos-cmd", range(3))
    _, st = cfg.py.ik_p(p, return_status=True)
    first = int(np.argmax(st != 0))
    assert st[first] == 1 and np.all(st[:first] == 0)
    assert np.all(coarse[first:] == coarse[first - 1]), "the joints hold from the refused cycle on"
    for joints in (coarse, cmd):
        _, _, st_j = cfg.py.dk_newton(joints, return_status=True)
        assert np.all(st_j == 0), "a joint command outside the workspace"
    lo, hi = cfg.axis_box()
    assert np.max(p[:first, 1]) > hi[1] + 10, "the arc did leave the axis box before leaving the workspace"
    _, st_final = cfg.py.ik_p(np.array(prog["final"]["position"]), return_status=True)
    assert st_final == 0
    _record(
        name,
        "linuxcnc_outside_arc",
        {
            "errors": prog["errors"],
            "max_y_commanded_mm": round(float(np.max(p[:first, 1])), 3),
            "axis_y_max_mm": float(hi[1]),
        },
    )


# --- the private worlds: a LinuxCNC beside the suite, the system's module folder ----------------


def test_a_private_world_has_its_own_tmp_and_module_folder(installed, tmp_path):
    """Inside a world: /tmp is empty but for the shared folder (seen and written at its own path)
    and the world's own entries, the module folder holds the system's modules and the one given,
    the PID namespace holds only the world's processes, and rtapi_app's fallback uid is set;
    outside, the module folder and /tmp's listing are as before."""
    so = installed["tricept"][2]
    share = tmp_path / "share"
    share.mkdir()
    (share / "in.txt").write_text("from outside")
    script = (
        'ls -A /tmp > "$1/tmp.txt"; ls -A /usr/lib/linuxcnc/modules > "$1/modules.txt"; '
        'cmp -s "$1/in.txt" "$1/in.txt" && cat "$1/in.txt" > "$1/seen.txt"; '
        'ls /proc | grep -c "^[0-9]" > "$1/pids.txt"; echo "$RTAPI_UID" > "$1/uid.txt"; '
        'sha256sum /usr/lib/linuxcnc/modules/triceptkins.so > "$1/sha.txt"'
    )
    before, tmp_before = world.folder_digest(), set(os.listdir("/tmp"))
    res = world.run(["sh", "-c", script, "sh", str(share)], share=[share], modules=[so], timeout=60)
    assert res.returncode == 0, res.stderr
    inside_tmp = set((share / "tmp.txt").read_text().split())
    # the ways in of the shared folder and of the package's display programs (a clone under /tmp)
    top = {p.parts[2] for p in (share, world.HEADLESS) if p.parts[1] == "tmp"}
    assert inside_tmp == {".derive-modules", ".derive-rtapi", ".derive-home"} | top, inside_tmp
    assert set((share / "modules.txt").read_text().split()) == {k for k in before if "/" not in k} | {so.name}
    assert (share / "seen.txt").read_text() == "from outside"
    assert (share / "sha.txt").read_text().split()[0] == hashlib.sha256(so.read_bytes()).hexdigest()
    assert int((share / "pids.txt").read_text()) <= 3  # sh, and ls | grep's two
    assert (share / "uid.txt").read_text().strip() == str(world.NOBODY)
    assert world.folder_digest() == before
    assert not {".derive-modules", ".derive-rtapi", ".derive-home"} & (set(os.listdir("/tmp")) - tmp_before)


def _path_end(cfg) -> np.ndarray:
    """Where tests/linuxcnc/path.ngc ends: the axis box's centre, raised by a quarter of its height."""
    lo, hi = cfg.axis_box()
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    return np.array([mid[0], mid[1], mid[2] + 0.5 * half[2]])


def test_a_linuxcnc_running_beside_keeps_running_and_the_module_folder_is_unchanged(installed, configs, tmp_path):
    """A LinuxCNC started as a user's session is (lcnc.Bystander: the machine's /tmp, lock file,
    SysV IPC, network and module folder), moving its X axis by MDI; beside it the HP1 and the
    skewed geometry run the test path headless at the same time, each in its world.  Both runs
    end where the path ends, without an error; the bystander keeps moving through them without
    an error, its lock file /tmp/linuxcnc.lock stays, and it shuts down cleanly afterwards (exit
    0, the lock file removed by its own shutdown).  The system's module folder has the same files
    with the same hashes before and after."""
    _need_linuxcnc()
    if lcnc.MACHINE_LOCK.exists():
        assert os.environ.get("CI", "").lower() != "true", f"{lcnc.MACHINE_LOCK} exists under CI"
        pytest.skip(f"a LinuxCNC is running on this machine ({lcnc.MACHINE_LOCK}): the test starts one of its own")
    before = world.folder_digest()
    bystander = lcnc.Bystander(tmp_path)
    try:
        state = bystander.wait_moves(2)
        assert state.get("moves", 0) >= 2 and "failure" not in state, (state, bystander.proc.poll())
        assert lcnc.MACHINE_LOCK.exists()
        moves_before = state["moves"]
        results = {}

        def one(name):
            scratch = tmp_path / f"run-{name}"
            scratch.mkdir()
            results[name] = lcnc.run(configs[name].folder, name, [PATH_PROGRAM], scratch, installed[name][2])

        threads = [threading.Thread(target=one, args=(name,)) for name in NAMES]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        during = bystander.read()
        assert lcnc.MACHINE_LOCK.exists(), "a headless run removed the machine's LinuxCNC lock file"
        after = bystander.wait_moves(during.get("moves", 0) + 2)
    finally:
        code, out = bystander.stop()
    for name in NAMES:
        data, facts = results[name]
        assert facts["returncode"] == 0 and "driver_error" not in data, (
            name,
            facts["stdout"][-3000:],
            facts["stderr"][-3000:],
            data.get("driver_error"),
        )
        prog = data["programs"][0]
        assert prog["errors"] == [] and prog["overruns"] == 0, (name, prog["errors"])
        assert np.max(np.abs(np.subtract(prog["final"]["position"], _path_end(configs[name])))) <= TOL_MM
    assert during.get("moves", 0) > moves_before and after["moves"] >= during["moves"] + 2, (during, after)
    assert "failure" not in after and after["errors"] == [] and after["task_state"] == 4, after  # STATE_ON
    assert code == 0 and "failure" not in bystander.read(), out[-3000:]
    assert not lcnc.MACHINE_LOCK.exists(), out[-3000:]
    assert world.folder_digest() == before


def test_headless_command_help_and_bad_input(tmp_path):
    """python -m derive.headless: --help says what it does; bad input exits 2 with one line
    naming it, before any LinuxCNC is started."""
    res = subprocess.run([sys.executable, "-m", "derive.headless", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "private world" in res.stdout and "--gcode" in res.stdout, res.stdout
    ini = GENERATED / "linuxcnc" / "tricept.ini"
    for args, words in (
        ([tmp_path / "none.ini", "--gcode", PATH_PROGRAM], "none.ini: no such INI file"),
        ([ini, "--gcode", tmp_path / "none.ngc"], "none.ngc: no such file"),
        ([ini, "--gcode", PATH_PROGRAM, "--display", "x"], "--display and --gcode"),
        ([ini, "--gcode", PATH_PROGRAM, "--timeout", "-1"], "--timeout"),
    ):
        res = subprocess.run(
            [sys.executable, "-m", "derive.headless", *map(str, args)],
            capture_output=True,
            text=True,
            env={k: v for k, v in os.environ.items() if k != "DISPLAY"},
        )
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and words in lines[0], res.stderr


def test_headless_command_runs_gcode_and_leaves_everything_as_it_was(configs, tmp_path):
    """The documented command on the committed HP1 configuration: the path runs to its end (the
    line printed for it ends where the path ends, no error), the program leaving the axis box is
    refused (LinuxCNC's message printed, exit 1); the configuration's folder and the system's
    module folder are unchanged and no log is left in $HOME."""
    _need_linuxcnc()
    cfg = configs["tricept"]
    before, folder = world.folder_digest(), output.read_tree(cfg.folder)
    home = tmp_path / "home"
    home.mkdir()
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "derive.headless",
            str(cfg.folder / "tricept.ini"),
            "--gcode",
            str(PATH_PROGRAM),
            str(OUTSIDE_PROGRAM),
            "--timeout",
            "120",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={**{k: v for k, v in os.environ.items() if k != "DISPLAY"}, "HOME": str(home)},
    )
    assert res.returncode == 1, res.stdout[-3000:] + res.stderr[-3000:]
    lines = {
        Path(m.group(1)).name: m
        for m in re.finditer(r"^(\S+): (\S+) in [0-9.]+ s, at (.*); (\d+) error", res.stdout, re.M)
    }
    assert set(lines) == {"path.ngc", "outside.ngc"}, res.stdout[-3000:]
    path = lines["path.ngc"]
    assert path.group(2) == "done" and path.group(4) == "0", path.group(0)
    at = [float(w[1:]) for w in path.group(3).split()]
    # printed with 6 decimals (rounding <= 5e-7 mm) of a position within TOL_MM of the end
    assert np.max(np.abs(np.subtract(at, _path_end(cfg)))) <= TOL_MM + 5e-7, path.group(0)
    assert int(lines["outside.ngc"].group(4)) >= 1 and "would exceed Z's positive limit" in res.stdout
    assert output.read_tree(cfg.folder) == folder and world.folder_digest() == before
    assert list(home.iterdir()) == []


# --- the whole machine: a geometry with a [wrist] ------------------------------------------------


WHOLE = {
    "hp1wrist": ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml",
    "hp1head": ROOT / "derive" / "geometries" / "tricept_hp1_ac_head.toml",
}
WHOLE_PROGRAM = {"hp1wrist": HERE / "whole.ngc", "hp1head": HERE / "whole_head.ngc"}
WHOLE_NAMES = ["hp1wrist", pytest.param("hp1head", marks=pytest.mark.thorough)]
TOOL_LENGTH_MM = 10.0  # the headless runs set the tool-length pin to this (the home pose stays in the box)


class WholeConfig(Config):
    """A shipped wrist geometry renamed (its module must not replace the HP1's triceptkins.so)."""

    def __init__(self, geo, out):
        super().__init__(geo, out)
        self.n = len(geo.wrist)
        self.joints = 3 + self.n
        self.dyn_module = f"{geo.name}dyn"
        self.letters = "xyzabc"[: self.joints]

    def joint_limits(self):
        lo = np.array([float(self.ini[f"JOINT_{j}"]["MIN_LIMIT"]) for j in range(self.joints)])
        hi = np.array([float(self.ini[f"JOINT_{j}"]["MAX_LIMIT"]) for j in range(self.joints)])
        return lo, hi

    def rotation(self, angles):
        """R of world angles (..., n) in degrees: Rz(C) Ry(B) Rx(A), or Ry(B) Rx(A) for the head."""
        return self.py.world_rotation(np.asarray(angles, float))

    def tool_pose(self, world, length=0.0):
        """tool_ik's T of world poses (..., 3 + n): the tool point less length along the tool axis."""
        world = np.asarray(world, float)
        R = self.rotation(world[..., 3:])
        point = world[..., :3] - length * R[..., :, 2]
        return np.concatenate([point, R.reshape(R.shape[:-2] + (9,))], axis=-1)

    def accepted(self, T, q, status):
        """Where the module accepts tool_ik's result: OK, at least WRIST_NEAR_DEG from the wrist
        singularity (the envelope's module_status)."""
        return envelope.module_status(self.geo, q, status) == 0

    def to_kernel(self, joints):
        """LinuxCNC joints (mm, deg) -> the kernels' (mm, rad)."""
        joints = np.array(joints, float)
        joints[..., 3:] = np.radians(joints[..., 3:])
        return joints


def _whole_generated(tmp_path_factory, name: str) -> WholeConfig:
    def make(folder):
        text = WHOLE[name].read_text()
        assert text.count('name = "tricept"') == 1
        (folder / f"{name}.toml").write_text(text.replace('name = "tricept"', f'name = "{name}"'))
        gen = pipeline.generate(geometry.load(folder / f"{name}.toml"))
        output.write_tree(gen.files, folder / "out")
        return folder

    folder = shared(tmp_path_factory, f"whole-{name}", make)
    return WholeConfig(geometry.load(folder / f"{name}.toml"), folder / "out")


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """name -> WholeConfig, generated once per session (pipeline.generate, as regenerate does)."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = _whole_generated(tmp_path_factory, name)
        return cache[name]

    return get


@pytest.mark.parametrize("name", WHOLE_NAMES)
def test_whole_machine_configuration(name, whole):
    """Coordinates, joints (legs LINEAR, wrist ANGULAR with the wrist's limits), axes, home,
    loopback of every joint; [TRAJ] HOME is the Python tool_fk of the home joints."""
    cfg = whole(name)
    ini, n = cfg.ini, cfg.n
    assert ini["KINS"]["JOINTS"] == str(cfg.joints)
    assert ini["TRAJ"]["COORDINATES"] == " ".join(cfg.letters.upper()) and ini["TRAJ"]["ANGULAR_UNITS"] == "degree"
    centre = np.array(linuxcnc.dk_newton.centre(cfg.geo))
    q_home = cfg.py.ik_p(centre)
    # home: the wrist angles 0 but theta_2, the first half degree with the tool at least
    # home_wrist_distance_deg from the first wrist axis (the shipped wrists: asin(360 / 1440))
    distance = envelope.home_wrist_distance_deg(cfg.geo)
    assert distance == pytest.approx(math.degrees(math.asin(envelope.SIM_ANGULAR_VELOCITY / 1440.0)), abs=1e-12)
    home_wrist = [0.0, math.ceil(distance / envelope.HOME_STEP_DEG) * envelope.HOME_STEP_DEG, 0.0][:n]
    s_home = envelope.wrist_distance(cfg.geo, math.radians(home_wrist[1]))
    assert (
        s_home >= math.sin(math.radians(distance)) > envelope.wrist_distance(cfg.geo, math.radians(home_wrist[1] - 0.5))
    )
    assert abs(np.sin(np.radians(home_wrist[1])) - s_home) < 1e-15  # s = |sin theta_2| for these wrists
    _, inv_cond, _ = cfg.py.manipulability(centre, return_status=True)
    assert inv_cond >= envelope_parallel.HOME_PARALLEL_MIN
    docs_facts.check("linuxcnc.home_theta2", home_wrist[1], "g")
    docs_facts.check("linuxcnc.home_distance", distance, ".4g")
    docs_facts.check("linuxcnc.near_deg", envelope.WRIST_NEAR_DEG, "g")
    for j in range(cfg.joints):
        sec = ini[f"JOINT_{j}"]
        if j < 3:
            assert sec["TYPE"] == "LINEAR" and float(sec["HOME"]) == q_home[j]
        else:
            axis = cfg.geo.wrist[j - 3]
            assert sec["TYPE"] == "ANGULAR" and float(sec["HOME"]) == home_wrist[j - 3]
            assert (float(sec["MIN_LIMIT"]), float(sec["MAX_LIMIT"])) == tuple(axis.limits_deg)
        assert sec["HOME"] == sec["HOME_OFFSET"] and sec["HOME_SEARCH_VEL"] == "0.0"
    cone = envelope.CONE_DEG
    for letter in "AB":
        assert (float(ini[f"AXIS_{letter}"]["MIN_LIMIT"]), float(ini[f"AXIS_{letter}"]["MAX_LIMIT"])) == (-cone, cone)
    assert ("AXIS_C" in ini) == (n == 3)
    if n == 3:
        assert (float(ini["AXIS_C"]["MIN_LIMIT"]), float(ini["AXIS_C"]["MAX_LIMIT"])) == envelope.C_LIMITS_DEG
    T, _, st = cfg.py.tool_fk(np.r_[q_home, np.radians(home_wrist)], return_status=True)
    assert st == 0
    home = cfg.home()
    np.testing.assert_allclose(home[:3], T[:3], atol=1e-9)
    np.testing.assert_allclose(cfg.rotation(home[3:]) @ [0, 0, 1], T[3:].reshape(3, 3)[:, 2], atol=1e-12)
    hal = (cfg.folder / f"{name}.hal").read_text()
    for j in range(cfg.joints):
        assert re.search(rf"^net \S+ joint\.{j}\.motor-pos-cmd => joint\.{j}\.motor-pos-fb$", hal, re.M)
    kins = cfg.files[f"{cfg.module}.c"].decode()
    assert f"{name}_tool_ik(T, r, out)" in kins and '"%s.tool-length"' in kins
    lo, hi = cfg.axis_box()
    if n == 3:  # docs/linuxcnc.md quotes the boxes
        docs_facts.check("linuxcnc.wrist.x", [lo[0], hi[0]], "g")
        docs_facts.check("linuxcnc.wrist.y", [lo[1], hi[1]], "g")
        docs_facts.check("linuxcnc.wrist.z", [lo[2], hi[2]], "g")
    else:
        docs_facts.check("linuxcnc.head.x", [lo[0], hi[0]], "g")
        docs_facts.check("linuxcnc.head.y", [lo[1], hi[1]], "g")
        docs_facts.check("linuxcnc.head.z", [lo[2], hi[2]], "g")


def test_wrist_drive_limits_set_the_wrist_joints_limits_and_the_home(whole):
    """A wrist axis' max_velocity_deg and max_acceleration_deg become its joint's MAX_VELOCITY and
    MAX_ACCELERATION (the INI writes the envelope's joints' values: checked on the shipped wrist,
    which gives none and gets the simulation values), and the slower of theta_1 and theta_3 sets
    the home's distance from the wrist singularity: asin(360 / 1000) deg, home theta_2 the next
    half degree, 21.5 deg.  The legs keep theirs."""
    cfg = whole("hp1wrist")
    default = envelope.configuration(cfg.geo, cfg.py)
    for j in default.joints:
        sec = cfg.ini[f"JOINT_{j.number}"]
        assert (float(sec["MAX_VELOCITY"]), float(sec["MAX_ACCELERATION"])) == (j.max_velocity, j.max_acceleration)
    assert [(j.max_velocity, j.max_acceleration) for j in default.joints[3:]] == [
        (envelope.SIM_WRIST_VELOCITY, envelope.SIM_WRIST_ACCELERATION)
    ] * 3
    data = tomllib.loads(Path(cfg.geo.source).read_text())
    for axis, v in zip(data["wrist"]["axes"], (1000.0, 500.0, 1200.0)):
        axis.update(max_velocity_deg=v, max_acceleration_deg=10.0 * v)
    geo = geometry.from_dict(data)
    mach = envelope.configuration(geo, cfg.py)
    assert [(j.max_velocity, j.max_acceleration) for j in mach.joints[3:]] == [
        (1000.0, 10000.0),
        (500.0, 5000.0),
        (1200.0, 12000.0),
    ]
    assert [(j.max_velocity, j.max_acceleration) for j in mach.joints[:3]] == [
        (j.max_velocity, j.max_acceleration) for j in default.joints[:3]
    ]
    assert envelope.home_wrist_distance_deg(geo) == pytest.approx(math.degrees(math.asin(360.0 / 1000.0)), abs=1e-12)
    assert [j.home for j in mach.joints[3:]] == [0.0, 21.5, 0.0]


def test_home_pose_too_near_a_singularity_is_refused_naming_the_key(whole, monkeypatch):
    """No home pose: wrist joints no faster than the orientation axes (refused before any kernel
    is rendered), theta_2 limits within delta_home of 0, or the parallel part's 1/cond(J) at the
    workspace centre below HOME_PARALLEL_MIN (here raised above the HP1's 0.199): each refused
    naming its key."""
    cfg = whole("hp1wrist")
    data = tomllib.loads(Path(cfg.geo.source).read_text())
    slow = copy.deepcopy(data)
    slow["wrist"]["axes"][0]["max_velocity_deg"] = envelope.SIM_ANGULAR_VELOCITY
    with pytest.raises(envelope.NotConfigurable, match=re.escape("wrist.axes[0].max_velocity_deg")):
        envelope.precheck(geometry.from_dict(slow))
    narrow = copy.deepcopy(data)
    narrow["wrist"]["axes"][1]["limits_deg"] = [-10.0, 10.0]
    with pytest.raises(envelope.NotConfigurable, match=re.escape("wrist.axes[1].limits_deg")):
        envelope.configuration(geometry.from_dict(narrow), cfg.py)
    monkeypatch.setattr(envelope_parallel, "HOME_PARALLEL_MIN", 0.3)
    with pytest.raises(envelope.NotConfigurable, match="parallel singularity") as err:
        envelope.configuration(cfg.geo, cfg.py)
    assert err.value.key == "workspace"


def _orientations(n, k_ab, k_c):
    ab = np.linspace(-envelope.CONE_DEG, envelope.CONE_DEG, k_ab)
    c = np.linspace(*envelope.C_LIMITS_DEG, k_c) if n == 3 else np.zeros(1)
    A, B, C = (g.ravel() for g in np.meshgrid(ab, ab, c, indexing="ij"))
    return np.stack([A, B, C][:n], axis=-1)


@pytest.mark.parametrize("name", WHOLE_NAMES)
def test_whole_machine_box_is_reachable_with_every_orientation(name, whole):
    """The generated Python tool_ik at 6 x 9 x 9 points on the faces of the X, Y, Z box and 600
    within, each with 7 x 7 (A, B) x 13 C orientations over the axis limits: OK, or within
    WRIST_NEAR_DEG of the wrist singularity (refused by the module: SINGULAR).  The box is
    conservative (W's box is one inscribed in the
    workspace, and the shifts R d are bounded componentwise): how far each face may move out
    before the check (A, B at -+30 deg, C in 5 deg steps, 5 x 5 points on the moved face) fails,
    in 10 mm steps, is recorded."""
    cfg = whole(name)
    lo, hi = cfg.axis_box()
    rng = np.random.default_rng(8)
    pts = np.vstack([_faces(lo, hi, 9), lo + (hi - lo) * rng.random((600, 3))])
    R = cfg.rotation(_orientations(cfg.n, 7, 13))
    st = envelope.reach(cfg.geo, cfg.py, pts, R)
    assert np.all(np.isin(st, (0, 2))), np.unique(st, return_counts=True)
    corners = cfg.rotation(_orientations(cfg.n, 2, 73))
    slack = {}
    for k, axis in enumerate("xyz"):
        for side, sign in (("min", -1.0), ("max", 1.0)):
            grow = 0.0
            while grow < 300.0:
                g_lo, g_hi = lo.copy(), hi.copy()
                moved = g_lo if sign < 0 else g_hi
                moved[k] += sign * (grow + 10.0)
                face = _faces(g_lo, g_hi, 5)
                face = face[np.isclose(face[:, k], moved[k])]
                if not np.all(np.isin(envelope.reach(cfg.geo, cfg.py, face, corners), (0, 2))):
                    break
                grow += 10.0
            slack[f"{axis}_{side}"] = grow
    _record(
        name,
        "reach_check",
        {
            "points": len(pts),
            "orientations": len(R),
            "tool_ik_calls": int(st.size),
            "singular": int(np.sum(st == 2)),
            "face_slack_mm": slack,
        },
    )
    if cfg.n == 3:
        docs_facts.check("linuxcnc.wrist.reach_calls", int(st.size), ",d")
    else:
        docs_facts.check("linuxcnc.head.reach_calls", int(st.size), ",d")


def test_geometries_the_backend_cannot_configure_are_refused_naming_the_key(tmp_path, monkeypatch):
    """A three-axis wrist whose first axis turns less than a circle: `derive linuxcnc` exits 2
    naming the key before any work; regenerate (the default render) leaves linuxcnc/ out.  (A
    rigid tool is served: the tests under "a rigid tool" below.)"""
    from derive import backends

    for path, key in ((ROOT / "tests" / "geometries" / "limited_wrist.toml", "wrist.axes[0].limits_deg"),):
        res = run_cli("linuxcnc", "--geometry", path, "--out", tmp_path / "nothing")
        assert res.returncode == 2 and key in res.stderr, res.stderr
        ctx = backends.RenderContext(geometry.load(path), [])
        monkeypatch.setattr(backends, "discover", lambda: [linuxcnc])
        assert backends.render(ctx) == {}
        with pytest.raises(backends.NotServed, match=re.escape(key)):
            backends.render(ctx, only=("linuxcnc",))
        monkeypatch.undo()


@pytest.fixture(scope="module")
def whole_installed(whole, tmp_path_factory):
    """name -> the module built with halcompile --compile into a private folder, once per module."""
    _need_linuxcnc()
    done = {}

    def get(name):
        if name not in done:
            cfg = whole(name)
            res, _, private = lcnc.build(cfg.folder, cfg.module, tmp_path_factory.mktemp(f"so-{name}"))
            text = res.stdout + res.stderr
            assert res.returncode == 0 and "warning" not in text.lower() and "error" not in text.lower(), text
            done[name] = private
        return done[name]

    return get


class WholeModule(Module):
    def inverse(self, pose, ref, fill=None):
        q = (ctypes.c_double * 9)(*ref, *([0.0] * (9 - len(ref))))
        r = self.inv(
            ctypes.byref(EmcPose(*pose, *([0.0] * (9 - len(pose))))),
            q,
            ctypes.byref(self.flags[0]),
            ctypes.byref(self.flags[1]),
        )
        return r, np.array(q[: len(ref)])

    def forward(self, joints, seed):
        w = EmcPose(*seed, *([0.0] * (9 - len(seed))))
        q = (ctypes.c_double * 9)(*joints, *([0.0] * (9 - len(joints))))
        r = self.fwd(q, ctypes.byref(w), ctypes.byref(self.flags[0]), ctypes.byref(self.flags[1]))
        return r, np.array([w.x, w.y, w.z, w.a, w.b, w.c, w.u, w.v, w.w])


def _random_world(cfg, m, rng):
    lo, hi = cfg.axis_box()
    cone = envelope.CONE_DEG
    ang = np.column_stack([rng.uniform(-cone, cone, (m, 2)), rng.uniform(*envelope.C_LIMITS_DEG, m)])
    return np.column_stack([lo + (hi - lo) * rng.random((m, 3)), ang[:, : cfg.n]])


@pytest.mark.parametrize("name", WHOLE_NAMES)
def test_whole_module_matches_the_python_kernels(name, whole, whole_installed, tmp_path):
    """The built module through ctypes (pins NULL: tool length 0) at 1000 random poses of the
    axis limits with random previous joints: kinematicsInverse = the Python tool_ik with ref = those
    joints (degrees converted) wherever the module accepts, -1 with the joints untouched where
    tool_ik's status is not OK, the pose lies within WRIST_NEAR_DEG of the wrist singularity, or a
    wrist joint would move over 181 deg (and next to the home pose: theta_2 at 0.5 deg refused,
    at 1.5 deg taken);
    kinematicsForward from the pose itself, from an all-zero pose and from another pose gives the
    pose back, A, B, C continuous with the pose passed in (here shifted by whole turns)."""
    cfg = whole(name)
    mod = WholeModule(whole_installed(name))
    assert mod.lib.kinematicsType() == 4
    _builds_strictly(cfg.folder, cfg.module, tmp_path)
    rng = np.random.default_rng(13)
    N, n = cfg.joints, cfg.n
    world = _random_world(cfg, 1000, rng)
    jlo, jhi = cfg.joint_limits()
    ref = np.column_stack([np.full((len(world), 3), 1200.0), rng.uniform(jlo[3:], jhi[3:], (len(world), n))])
    T = cfg.tool_pose(world)
    q_py, st = cfg.py.tool_ik(T, cfg.to_kernel(ref), return_status=True)
    q_py_deg = q_py.copy()
    q_py_deg[:, 3:] = np.degrees(q_py[:, 3:])
    turned = np.any(np.abs(q_py_deg[:, 3:] - ref[:, 3:]) > envelope.TURN_LIMIT_DEG, axis=1)
    accept = cfg.accepted(T, q_py, st) & ~turned
    worst = {"inverse_mm": 0.0, "inverse_deg": 0.0}
    got_joints = []
    for i in range(len(world)):
        r, q = mod.inverse(world[i], ref[i])
        if accept[i]:
            assert r == 0, (name, world[i], ref[i], st[i])
            worst["inverse_mm"] = max(worst["inverse_mm"], float(np.max(np.abs(q[:3] - q_py_deg[i, :3]))))
            worst["inverse_deg"] = max(worst["inverse_deg"], float(np.max(np.abs(q[3:] - q_py_deg[i, 3:]))))
            got_joints.append((i, q))
        else:
            assert r == -1 and np.all(q == ref[i]), (name, world[i], st[i])
    assert len(got_joints) > 500 and np.sum(turned) > 0
    centre = np.array(linuxcnc.dk_newton.centre(cfg.geo))
    legs = list(cfg.py.ik_p(centre))
    for theta_2, taken in ((0.5, False), (1.5, True)):
        theta = np.radians([0.0, theta_2, 0.0][:n])
        Th, _, st_h = cfg.py.tool_fk(np.r_[legs, theta], return_status=True)
        assert st_h == 0
        pose = np.r_[Th[:3], cfg.py.world_angles(Th[3:].reshape(3, 3), None)]
        r, q = mod.inverse(pose, legs + [0.0, 2.0 * theta_2, 0.0][:n])
        assert (r == 0) == taken, (name, theta_2, r)
    for kind in ("warm", "cold", "far", "turns"):
        dev_mm = dev_deg = 0.0
        for k, (i, q) in enumerate(got_joints):
            seed = {
                "warm": world[i],
                "cold": np.zeros(3 + n),
                "far": world[got_joints[k - 1][0]],
                "turns": world[i] + np.r_[0, 0, 0, 360.0, -720.0, 360.0][: 3 + n],
            }[kind]
            r, w = mod.forward(q, seed)
            assert r == 0 and np.all(w[3 + n :] == 0.0), (name, kind, q)
            if kind == "turns":  # A, B, C kept continuous with the pose passed in
                dev_deg = max(dev_deg, float(np.max(np.abs(w[3 : 3 + n] - seed[3:]))))
            if kind in ("warm", "turns"):
                dev_mm = max(dev_mm, float(np.max(np.abs(w[:3] - world[i, :3]))))
            np.testing.assert_allclose(cfg.tool_pose(w[: 3 + n]), T[i], atol=1e-6)
        worst[f"forward_{kind}_mm"] = dev_mm
        if kind == "turns":
            worst["forward_turns_deg"] = dev_deg
    assert max(worst.values()) <= TOL_MM, worst
    # a non-finite joint array: ref is the last joints returned
    i, q_first = got_joints[0]
    assert mod.inverse(world[i], ref[i])[0] == 0
    r, q = mod.inverse(world[i], [np.nan] * N)
    assert r == 0 and np.max(np.abs(q - q_first)) < 1e-9, (q, q_first)
    for bad in ([np.nan] + [1000.0] * (N - 1), [1000.0] * 3 + [np.inf] * n):
        r, w = mod.forward(bad, [1.0] * 9)
        assert r == -1 and np.all(w == 1.0), (name, bad)
    for bad in ([np.nan, 0, 1500, 0, 0, 0], [0, 0, 1e6, 0, 0, 0], [0, 0, 1500, np.inf, 0, 0]):
        r, q = mod.inverse(bad[: 3 + n], [1200.0] * 3 + [0.0] * n)
        assert r == -1 and np.all(q == [1200.0] * 3 + [0.0] * n), (name, bad)
    _record(
        name,
        "direct_calls",
        {
            "poses": len(world),
            "accepted": len(got_joints),
            "refused_turns": int(np.sum(turned)),
            "refused_near_singularity": int(np.sum(envelope.module_status(cfg.geo, q_py, st) == 2)),
            "max_deviation": {k: float(f"{v:.3g}") for k, v in worst.items()},
        },
    )


def test_whole_module_refuses_a_roll_joint_going_the_long_way_round(whole, whole_installed):
    """theta_1 at 179.5 deg asked for from ref -179 deg: the nearest representation, -180.5 deg,
    lies outside the limits and tool_ik returns 179.5 deg, 358.5 deg away: refused; from ref 178 deg
    it is taken.  (The three-axis wrist's roll is limited to -+180 deg; the A/C head's C turns
    -+360 deg, so it has no such wrap.)"""
    name = "hp1wrist"
    cfg = whole(name)
    assert tuple(cfg.geo.wrist[0].limits_deg) == (-180.0, 180.0)
    mod = WholeModule(whole_installed(name))
    p = np.array(linuxcnc.dk_newton.centre(cfg.geo)) + [60.0, -40.0, 50.0]
    theta = np.radians([179.5, 25.0, 10.0][: cfg.n])
    T, st = cfg.py.tool_pose(p, theta, return_status=True)
    assert st == 0
    R = T[3:].reshape(3, 3)
    ang = np.array(
        [
            np.degrees(np.arctan2(R[2, 1], R[2, 2])),
            np.degrees(np.arcsin(-R[2, 0])),
            np.degrees(np.arctan2(R[1, 0], R[0, 0])),
        ]
    )
    world = np.r_[T[:3], ang[: cfg.n]]
    legs = list(cfg.py.ik_p(p))
    r, q = mod.inverse(world, legs + [178.0, 25.0, 10.0][: cfg.n])
    assert r == 0 and abs(q[3] - 179.5) < 1e-9, q
    r, q = mod.inverse(world, legs + [-179.0, 25.0, 10.0][: cfg.n])
    assert r == -1


@pytest.fixture(scope="module")
def whole_runs(whole, whole_installed, tmp_path_factory):
    """name -> one headless LinuxCNC run: home, then the whole machine's program, with the
    tool-length pin at TOOL_LENGTH_MM (set in the HAL file, before homing)."""
    done = {}

    def get(name):
        if name not in done:
            cfg = whole(name)
            scratch = tmp_path_factory.mktemp(f"run-{name}")
            more_columns, more_modules, signals = (), (), {}
            if cfg.geo.dynamics is not None:  # the effort feed-forward component: its inputs and outputs
                more_modules = (build_clean(cfg.folder, cfg.dyn_module, scratch / "so", strict=True),)
                more_columns, signals = feed_forward_columns(cfg.dyn_module, name, cfg.joints)
            data, facts = lcnc.run(
                cfg.folder,
                name,
                [WHOLE_PROGRAM[name]],
                scratch,
                whole_installed(name),
                joints=cfg.joints,
                axes=cfg.letters,
                hal_lines=(f"setp {cfg.module}.tool-length {TOOL_LENGTH_MM}",),
                more_columns=more_columns,
                more_modules=more_modules,
                signals=signals,
            )
            assert facts["returncode"] == 0 and "driver_error" not in data, (
                facts["stdout"][-3000:],
                facts["stderr"][-3000:],
                data.get("driver_error"),
            )
            done[name] = (data, facts)
        return done[name]

    return get


@pytest.mark.parametrize("name", WHOLE_NAMES)
def test_headless_linuxcnc_drives_the_whole_machine_along_the_program(name, whole, whole_runs):
    """Every servo cycle of the program (X, Y, Z with A, B, C in G0, G1, G2, G3, from the home pose,
    a wrist singularity, to another): each joint's coarse command is the Python tool_ik of the
    commanded world pose (less the tool length along the tool axis) with ref = the previous
    cycle's coarse commands; at rest the reported pose (forward kinematics of the fed-back
    joints) equals the commanded one and the program's end; no forward call failed or fell back."""
    cfg = whole(name)
    data, facts = whole_runs(name)
    prog = data["programs"][0]
    assert prog["errors"] == [] and prog["overruns"] == 0, prog["errors"]
    t = _table(prog)
    assert np.all(np.diff(t["sampleno"]) == 1), "samples lost"
    N, n, kins = cfg.joints, cfg.n, cfg.module
    world = _stack(t, "axis.{}.pos-cmd", cfg.letters)
    coarse = _stack(t, "joint.{}.coarse-pos-cmd", range(N))
    fb = _stack(t, "joint.{}.pos-fb", range(N))
    ref = cfg.to_kernel(np.vstack([coarse[:1], coarse[:-1]]))
    q, st = cfg.py.tool_ik(cfg.tool_pose(world, TOOL_LENGTH_MM), ref, return_status=True)
    assert np.all(np.isin(st, (0, 2))), np.unique(st, return_counts=True)
    q_deg = q.copy()
    q_deg[:, 3:] = np.degrees(q[:, 3:])
    dev = {
        "coarse_vs_tool_ik_mm": float(np.max(np.abs(coarse[:, :3] - q_deg[:, :3]))),
        "coarse_vs_tool_ik_deg": float(np.max(np.abs(coarse[:, 3:] - q_deg[:, 3:]))),
    }
    final = prog["final"]
    lo, hi = cfg.axis_box()
    end = np.r_[(lo + hi) / 2, 0.0, 0.5 * envelope.CONE_DEG, 0.0][: 3 + n]
    at_rest = np.subtract(final["actual_position"], final["position"])
    dev["reported_vs_commanded_at_rest"] = float(np.max(np.abs(at_rest)))
    dev["commanded_vs_program_end"] = float(np.max(np.abs(np.subtract(final["position"], end))))
    assert max(dev.values()) <= TOL_MM, dev
    pins_home, pins_end = data["home"]["after"]["pins"], final["pins"]
    assert pins_end["tool-length"] == TOOL_LENGTH_MM
    for pin in ("fwd-failures", "fwd-fallbacks", "inv-failures", "inv-turns"):
        assert pins_end[pin] == pins_home[pin], pin
    assert _motion_lines(WHOLE_PROGRAM[name]) <= set(int(v) for v in t["motion.program-line"])
    assert np.all(world[:, :3] >= lo - 1e-9) and np.all(world[:, :3] <= hi + 1e-9)
    jlo, jhi = cfg.joint_limits()
    assert np.all(coarse >= jlo) and np.all(coarse <= jhi)
    cone = envelope.CONE_DEG
    assert np.all(np.abs(world[:, 3:5]) <= cone + 1e-9)
    spread = (world[:, :3].max(axis=0) - world[:, :3].min(axis=0)) / (hi - lo)
    assert np.all(spread >= 0.75), spread
    moving = np.any(np.abs(np.diff(fb, axis=0)) > 0, axis=1)
    it = t[kins + ".fwd-iterations"][1:][moving].astype(int)
    assert it.max() <= 4, np.unique(it, return_counts=True)
    # no joint steps by more than (1 - STEP_MARGIN) x MAX_VELOCITY x the servo period in one cycle,
    # leaving home included; the path keeps WRIST_NEAR_DEG from the wrist singularity (the module
    # refuses there)
    step = np.abs(np.diff(coarse, axis=0))
    limit = _step_limits(cfg.ini, N)
    assert np.all(step <= limit * (1.0 - STEP_MARGIN)), (step.max(axis=0), limit)
    docs_facts.check("linuxcnc.step_share", 1.0 - STEP_MARGIN, "g")
    singular = int(np.sum(envelope.module_status(cfg.geo, q, st) == 2))
    assert singular == 0 and pins_end["inv-singular"] == pins_home["inv-singular"]
    _record(
        name,
        "linuxcnc_whole",
        {
            "samples": len(world),
            "motion_seconds": round(prog["seconds"], 2),
            "tool_length_mm": TOOL_LENGTH_MM,
            "iterations_while_moving": {str(k): int(np.sum(it == k)) for k in range(it.max() + 1)},
            "iterations_max": int(it.max()),
            "iterations_mean": round(float(it.mean()), 3),
            "singular_cycles": singular,
            "inv_singular_pin": pins_end["inv-singular"],
            "max_leg_step_mm_per_cycle": round(float(step[:, :3].max()), 3),
            "max_wrist_step_deg_per_cycle": round(float(step[:, 3:].max()), 3),
            "step_per_cycle_over_limit": [round(float(v), 3) for v in step.max(axis=0) / limit],
            "home_wrist_distance": round(
                float(np.degrees(np.arcsin(envelope.wrist_distance(cfg.geo, cfg.to_kernel(coarse[:1])[0, 4])))), 3
            ),
            "max_deviation": {k: float(f"{v:.3g}") for k, v in dev.items()},
            "linuxcnc_run_seconds": round(facts["seconds"], 2),
        },
    )


FF_REL_TOL = 1e-6  # the bound; see the test for the norm and the rounding it must allow
FF_COMMANDS = ("pos", "vel", "acc")


def feed_forward_columns(dyn_module: str, name: str, joints: int):
    """(the further sampled columns, the signals of those the generated HAL file links already)
    that record the effort feed-forward component's inputs and outputs every servo cycle."""
    cols = tuple((f"joint.{j}.{c}-cmd", "f") for c in FF_COMMANDS for j in range(joints))
    cols += tuple((f"{dyn_module}.ff-effort.{j}", "f") for j in range(joints))
    cols += ((f"{dyn_module}.status", "s"), (f"{dyn_module}.fk-iterations", "s"))
    # the generated HAL file's nets of the commands into the component (templates/linuxcnc/machine.hal.j2)
    signals = {f"joint.{j}.{c}-cmd": f"{name}-q{j + 1}-{c}-cmd" for c in FF_COMMANDS for j in range(joints)}
    return cols, signals


def build_clean(folder: Path, module: str, dest: Path, strict: bool = False) -> Path:
    """folder/<module>.c built with halcompile --compile into dest without a warning (and, strict,
    with the strict warning set on top of halcompile's flags too); the .so."""
    res, _, so = lcnc.build(folder, module, dest)
    text = res.stdout + res.stderr
    assert res.returncode == 0 and "warning" not in text.lower() and "error" not in text.lower(), text
    if strict:
        _builds_strictly(folder, module, dest)
    return so


def _feed_forward_check(py, prog: dict, dyn: str, joints: int) -> dict:
    """The component's pins at every sampled cycle against the generated Python kernels at the
    same commands (see the test below); returns what was measured."""
    assert prog["errors"] == [] and prog["overruns"] == 0, prog["errors"]
    t = _table(prog)
    assert np.all(np.diff(t["sampleno"]) == 1), "samples lost"
    pos, vel, acc = (_stack(t, f"joint.{{}}.{c}-cmd", range(joints)) for c in FF_COMMANDS)
    ff = _stack(t, dyn + ".ff-effort.{}", range(joints))
    p, _, st_fk = py.dk_newton(pos[:, :3], return_status=True)
    pd, pdd, st_motion = py.p_motion(p, vel[:, :3], acc[:, :3], return_status=True)
    s, sd, sdd = (np.concatenate([a, np.radians(w[:, 3:])], -1) for a, w in ((p, pos), (pd, vel), (pdd, acc)))
    tau, st_dyn = py.inverse_dynamics(s, sd, sdd, return_status=True)
    want_status = np.maximum.reduce([st_fk, st_motion, st_dyn])  # OK < OUTSIDE_WORKSPACE, all defined here
    assert np.all(np.isin(want_status, (0, 1))), np.unique(want_status, return_counts=True)
    np.testing.assert_array_equal(t[dyn + ".status"].astype(int), want_status)
    assert np.all(np.abs(acc).max(axis=0) > 0), "every joint accelerates somewhere in the program"
    size = np.abs(tau).max(axis=0)
    rel = np.abs(ff - tau) / size
    worst = float(rel.max())
    assert worst <= FF_REL_TOL, (worst, np.unravel_index(np.argmax(rel), rel.shape))
    return {
        "samples": len(ff),
        "max_relative_difference": float(f"{worst:.3g}"),
        "max_effort": [float(f"{v:.4g}") for v in size],
        "fk_iterations_max": int(t[dyn + ".fk-iterations"].max()),
        "outside_workspace_cycles": int(np.sum(want_status == 1)),
    }


def test_headless_effort_feed_forward_matches_the_python_inverse_dynamics(whole, whole_runs):
    """The shipped wrist machine's [dynamics]: every servo cycle of the program's run, the
    <name>dyn component's ff-effort.N equal the generated Python inverse_dynamics at the state of
    the same cycle's joint commands (p = dk_newton of the legs' pos-cmd from the workspace centre,
    p_dot and p_ddot = p_motion of their vel-cmd and acc-cmd, the wrist's commands in rad), and
    its status pin the worst of those calls' statuses (OK or OUTSIDE_WORKSPACE: the efforts are
    defined on every cycle of the program).

    The norm: each joint's difference relative to the largest |effort| of that joint over the run.
    Both sides sum the same terms in double (the C kernels and their numpy twin, from one lowered
    program; the two dk_newton solutions agree to the 1e-9 mm of DK_TOL, which moves an effort by
    about 1e-12 of its size), so the difference is rounding relative to the size of the terms,
    which is the efforts' size over the motion, not each cycle's value: an effort crossing zero
    (a wrist torque, a leg force as the load turns) has no relative error of its own there."""
    name = "hp1wrist"
    cfg = whole(name)
    assert cfg.geo.dynamics is not None
    # what the headless runs and `derive verify` build beside the kinematics module
    assert world.hal_sources(cfg.folder) == [cfg.folder / f"{cfg.dyn_module}.c"]
    data, _ = whole_runs(name)
    measured = _feed_forward_check(cfg.py, data["programs"][0], cfg.dyn_module, cfg.joints)
    docs_facts.check("linuxcnc.ff.tolerance", FF_REL_TOL, "g")
    _record(name, "linuxcnc_feed_forward", measured)


def test_hal_sources_are_the_loaded_modules_lying_beside(tmp_path):
    """world.hal_sources: the NAME.c of the folder that a HAL file loads by name; not a module
    loaded from an INI variable, not one without its source there, not a source nothing loads."""
    (tmp_path / "a.hal").write_text("loadrt [KINS]KINEMATICS\n  loadrt ffdyn\nloadrt sampler cfg=ff\n")
    (tmp_path / "b.hal").write_text("# loadrt other\nloadrt ffdyn\n")
    for source in ("ffdyn.c", "other.c", "KINEMATICS.c", "unloaded.c"):
        (tmp_path / source).write_text("")
    assert world.hal_sources(tmp_path) == [tmp_path / "ffdyn.c"]


@pytest.mark.thorough
def test_headless_effort_feed_forward_of_a_3dof_machine(tmp_path_factory):
    """The same for a 3-dof geometry with [dynamics] (scalene, leg offsets, a tilted gravity,
    friction, no wrist or tool): its configuration generated, both modules built, LinuxCNC run
    headless along path.ngc."""
    _need_linuxcnc()
    path = ROOT / "tests" / "geometries" / "dynamics_skewed_friction.toml"

    def make(folder):
        output.write_tree(pipeline.generate(geometry.load(path)).files, folder / "out")
        return folder

    folder = shared(tmp_path_factory, "ff-3dof", make)
    cfg = Config(geometry.load(path), folder / "out")
    dyn = f"{cfg.name}dyn"
    scratch = tmp_path_factory.mktemp("run-ff-3dof")
    kins = build_clean(cfg.folder, cfg.module, scratch / "so")
    cols, signals = feed_forward_columns(dyn, cfg.name, 3)
    data, facts = lcnc.run(
        cfg.folder,
        cfg.name,
        [PATH_PROGRAM],
        scratch,
        kins,
        more_columns=cols,
        more_modules=(build_clean(cfg.folder, dyn, scratch / "so", strict=True),),
        signals=signals,
    )
    assert facts["returncode"] == 0 and "driver_error" not in data, (
        facts["stdout"][-3000:],
        facts["stderr"][-3000:],
        data.get("driver_error"),
    )
    _record(cfg.name, "linuxcnc_feed_forward", _feed_forward_check(cfg.py, data["programs"][0], dyn, 3))


# --- a rigid tool: [tool] without [wrist] ---------------------------------------------------------

RIGID = ROOT / "tests" / "geometries" / "rigid_tool.toml"
RIGID_TOOL_LENGTH_MM = 10.0  # the headless run and part of the direct calls use this tool length


def _rigid_T(points):
    """The rigid tool_ik's T of tool points (..., 3): the point, then the identity (ignored)."""
    points = np.asarray(points, float)
    return np.concatenate([points, np.broadcast_to(np.eye(3).ravel(), points.shape[:-1] + (9,))], axis=-1)


@pytest.fixture(scope="module")
def rigid(tmp_path_factory):
    """OUT for tests/geometries/rigid_tool.toml (pipeline.generate, as regenerate does), once per session."""

    def make(folder):
        output.write_tree(pipeline.generate(geometry.load(RIGID)).files, folder / "out")
        return folder / "out"

    return Config(geometry.load(RIGID), shared(tmp_path_factory, "rigid", make))


def test_rigid_tool_configuration(rigid):
    """A rigid tool: XYZ = the tool point, three LINEAR joints (the leg readings, [legs] offsets
    included), no A, B, C; kinematicsInverse on tool_ik, the tool-length pin; the home pose the
    workspace centre (its 1/cond(J) at least HOME_PARALLEL_MIN), [TRAJ] HOME its tool point, each
    joint's HOME its reading there."""
    cfg = rigid
    assert set(cfg.files) >= {"rigidkins.c", "rigid.h", "rigid.c", "rigid.ini", "rigid.hal", "rigid.tbl", "README.md"}
    ini, kins = cfg.ini, cfg.files["rigidkins.c"].decode()
    assert ini["KINS"]["JOINTS"] == "3" and ini["TRAJ"]["COORDINATES"] == "X Y Z"
    assert not any(s.startswith("AXIS_") and s[-1] in "ABC" for s in ini.sections()) and "JOINT_3" not in ini
    assert all(ini[f"JOINT_{j}"]["TYPE"] == "LINEAR" for j in range(3))
    assert "rigid_tool_ik(T, out)" in kins and '"%s.tool-length"' in kins and "rigid_tool_fk" not in kins
    assert "inv-singular" not in kins and "fwd-a" not in kins
    centre = np.array(envelope.dk_newton.centre(cfg.geo))
    T_home = cfg.py.tool_pose(centre)
    np.testing.assert_allclose(cfg.home(), T_home[:3], atol=1e-12)
    q_home = [float(ini[f"JOINT_{j}"]["HOME"]) for j in range(3)]
    np.testing.assert_allclose(q_home, cfg.py.ik_p(centre), atol=1e-12)
    np.testing.assert_allclose(q_home, cfg.py.tool_ik(_rigid_T(cfg.home())), atol=1e-9)
    _, inv_cond, st = cfg.py.manipulability(centre, return_status=True)  # away from the parallel singularity
    assert st == 0 and inv_cond >= envelope_parallel.HOME_PARALLEL_MIN
    assert not np.allclose(cfg.py.LEG_OFFSETS, 0.0)
    # the README calls the joints what they are: encoder readings (the HP1's, without offsets, leg lengths)
    readme = cfg.files["README.md"].decode()
    assert "the encoder readings q1, q2, q3 in mm" in readme and "leg length" not in readme.replace("leg's length", "")
    hp1 = (GENERATED / "linuxcnc" / "README.md").read_text()
    assert "the leg lengths q1, q2, q3 in mm" in hp1 and "encoder reading" not in hp1
    lo, hi = cfg.axis_box()
    assert np.all(lo < cfg.home()) and np.all(cfg.home() < hi)
    docs_facts.check("linuxcnc.rigid.x", [lo[0], hi[0]], "g")  # docs/linuxcnc.md quotes the box
    docs_facts.check("linuxcnc.rigid.y", [lo[1], hi[1]], "g")
    docs_facts.check("linuxcnc.rigid.z", [lo[2], hi[2]], "g")


def test_rigid_tool_box_is_reachable(rigid):
    """Every tool point of the axis box is reached by the rigid tool_ik inside the workspace box
    (status OK): 41 x 41 points on each face, the 27 candidates and 20,000 random inner points."""
    cfg = rigid
    lo, hi = cfg.axis_box()
    rng = np.random.default_rng(7)
    pts = np.vstack([envelope.box_points(lo, hi, 41), lo + (hi - lo) * rng.random((20000, 3))])
    _, st = cfg.py.tool_ik(_rigid_T(pts), return_status=True)
    assert np.all(st == 0), pts[st != 0][:5]
    # and the box is not needlessly small: 5 mm beyond it some face point is not reached
    _, st = cfg.py.tool_ik(_rigid_T(envelope.box_points(lo - 5.0, hi + 5.0, 41)), return_status=True)
    assert np.any(st != 0)


def test_rigid_tool_length_solve_converges(rigid):
    """The module's fixed-point step for a tool length L != 0, p <- p + (P - (T(p) + L a(p))) from
    p = P (|P| - t0_z - L) / |P|, in Python on 20,000 random poses of the workspace box: it reaches
    1e-9 mm within the module's 100 steps and gives the pose back (docs/linuxcnc.md quotes the
    most steps)."""
    cfg = rigid
    geo, py = cfg.geo, cfg.py
    rng = np.random.default_rng(1)
    x = np.column_stack(
        [rng.uniform(*geo.r_range, 20000), rng.uniform(*geo.alpha_range, 20000), rng.uniform(*geo.beta_range, 20000)]
    )
    p_true = py.p_of_x(x)
    t0z = geo.tool.position[2]
    most = {}
    for L in (10.0, 300.0):
        T = py.tool_pose(p_true)
        P = T[:, :3] + L * T[:, [5, 8, 11]]
        n = np.linalg.norm(P, axis=1, keepdims=True)
        p = P * (n - t0z - L) / n
        steps = np.full(len(p), -1)
        for i in range(envelope.RIGID_FP_MAX_ITER + 1):
            T = py.tool_pose(p)
            Q = T[:, :3] + L * T[:, [5, 8, 11]]
            done = (np.max(np.abs(P - Q), axis=1) <= float(envelope.RIGID_FP_TOL)) & (steps < 0)
            steps[done] = i
            p = p + (P - Q)
        assert np.all(steps >= 0) and np.max(np.abs(p - p_true)) < 1e-9, L
        most[L] = int(steps.max())
    docs_facts.check("linuxcnc.rigid.fp_steps_10", most[10.0], "d")
    docs_facts.check("linuxcnc.rigid.fp_steps_300", most[300.0], "d")


@pytest.fixture(scope="module")
def rigid_installed(rigid, tmp_path_factory):
    """The rigid tool's module, built with halcompile --compile into a private folder."""
    _need_linuxcnc()
    res, _, private = lcnc.build(rigid.folder, rigid.module, tmp_path_factory.mktemp("so-rigid"))
    text = res.stdout + res.stderr
    assert res.returncode == 0 and "warning" not in text.lower() and "error" not in text.lower(), text
    return private


def _rigid_point(cfg, q, L):
    """The tool point of leg readings q with the tool length L: dk_newton (from the centre), tool_pose, + L a."""
    p, _, st = cfg.py.dk_newton(q, return_status=True)
    assert int(st) == 0, (q, st)
    T = cfg.py.tool_pose(p)
    return T[:3] + L * T[[5, 8, 11]]


def test_rigid_module_matches_the_python_kernels(rigid, rigid_installed, tmp_path):
    """The built rigid tool's module through ctypes at 1000 random tool points of the axis box
    (and 100 beyond the workspace): kinematicsInverse = the Python tool_ik (L = 0, readings with
    the [legs] offsets) or -1 with the joints untouched; kinematicsForward from the point itself,
    from an all-zero pose and from another point gives the point back.  With the tool length
    RIGID_TOOL_LENGTH_MM (the module's unpinned length, pins NULL): the inverse's joints put the
    point L along the tool axis at the commanded point (dk_newton + tool_pose of the Python
    module), and the forward gives it back."""
    cfg = rigid
    mod = Module(rigid_installed)
    assert mod.lib.kinematicsType() == 4
    _builds_strictly(cfg.folder, cfg.module, tmp_path)
    length = ctypes.c_double.in_dll(mod.lib, "rigid_kins_unpinned_length")
    rng = np.random.default_rng(17)
    lo, hi = cfg.axis_box()
    world = lo + (hi - lo) * rng.random((1000, 3))
    q_py, st = cfg.py.tool_ik(_rigid_T(world), return_status=True)
    assert np.all(st == 0)
    worst = {}
    dev = 0.0
    got = []
    for i in range(len(world)):
        r, q = mod.inverse(world[i])
        assert r == 0, (world[i], st[i])
        dev = max(dev, float(np.max(np.abs(q - q_py[i]))))
        got.append(q)
    worst["inverse_vs_tool_ik_mm"] = dev
    for kind in ("warm", "cold", "far"):
        dev = 0.0
        for k, q in enumerate(got):
            seed = {"warm": world[k], "cold": np.zeros(3), "far": world[k - 1]}[kind]
            r, w, rest = mod.forward(q, seed)
            assert r == 0 and rest == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (kind, q, rest)
            dev = max(dev, float(np.max(np.abs(w - world[k]))))
        worst[f"forward_{kind}_mm"] = dev
    # beyond the workspace: -1, the joints untouched
    far = np.column_stack([rng.uniform(-3000, 3000, (100, 2)), rng.uniform(1800, 3000, 100)])
    for P in far:
        r, q = mod.inverse(P)
        assert r == -1 and np.all(q == -7.0), P
    for bad in ([np.nan, 0, 1500], [0, 0, 1e6], [0, 0, np.inf]):
        r, q = mod.inverse(bad)
        assert r == -1 and np.all(q == -7.0), bad
    r, w, _ = mod.forward([np.nan, 1000.0, 1000.0], [1.0, 1.0, 1.0])
    assert r == -1 and np.all(w == 1.0)
    # the tool length: exact through the fixed-point solve, and back through the forward
    L = RIGID_TOOL_LENGTH_MM
    length.value = L
    try:
        dev_inv = dev_fwd = 0.0
        for i in range(0, len(world), 5):
            r, q = mod.inverse(world[i])
            assert r == 0, world[i]
            dev_inv = max(dev_inv, float(np.max(np.abs(_rigid_point(cfg, q, L) - world[i]))))
            r, w, _ = mod.forward(q, world[i])
            assert r == 0
            dev_fwd = max(dev_fwd, float(np.max(np.abs(w - world[i]))))
            r, w, _ = mod.forward(q, np.zeros(3))
            assert r == 0
            dev_fwd = max(dev_fwd, float(np.max(np.abs(w - world[i]))))
        worst["inverse_tool_length_mm"], worst["forward_tool_length_mm"] = dev_inv, dev_fwd
        length.value = float("nan")
        assert mod.inverse(world[0])[0] == -1 and mod.forward(got[0], world[0])[0] == -1
    finally:
        length.value = 0.0
    assert max(worst.values()) <= TOL_MM, worst
    _record(
        "rigid",
        "direct_calls",
        {"poses": len(world), "max_deviation": {k: float(f"{v:.3g}") for k, v in worst.items()}},
    )


@pytest.fixture(scope="module")
def rigid_run(rigid, rigid_installed, tmp_path_factory):
    """One headless LinuxCNC run of the rigid tool: home, then the 3-axis test path, with the
    tool-length pin at RIGID_TOOL_LENGTH_MM."""
    scratch = tmp_path_factory.mktemp("run-rigid")
    data, facts = lcnc.run(
        rigid.folder,
        rigid.name,
        [PATH_PROGRAM],
        scratch,
        rigid_installed,
        hal_lines=(f"setp {rigid.module}.tool-length {RIGID_TOOL_LENGTH_MM}",),
    )
    assert facts["returncode"] == 0 and "driver_error" not in data, (
        facts["stdout"][-3000:],
        facts["stderr"][-3000:],
        data.get("driver_error"),
    )
    return data, facts


@pytest.mark.thorough
def test_headless_linuxcnc_drives_the_rigid_tool_along_the_path(rigid, rigid_run):
    """Every servo cycle of the test path: the joints' coarse commands put the tool point (the
    [tool] position moved RIGID_TOOL_LENGTH_MM along the tool axis) at the commanded position
    (dk_newton + tool_pose of the Python module); at rest the reported position equals the
    commanded one; no forward call failed or fell back; at most 4 Newton steps per cycle."""
    cfg = rigid
    data, facts = rigid_run
    prog = data["programs"][0]
    assert prog["errors"] == [] and prog["overruns"] == 0, prog["errors"]
    t = _table(prog)
    assert np.all(np.diff(t["sampleno"]) == 1), "samples lost"
    world = _stack(t, "axis.{}.pos-cmd", "xyz")
    coarse = _stack(t, "joint.{}.coarse-pos-cmd", range(3))
    fb = _stack(t, "joint.{}.pos-fb", range(3))
    L = RIGID_TOOL_LENGTH_MM
    p, _, st = cfg.py.dk_newton(coarse, return_status=True)
    assert np.all(st == 0)
    T = cfg.py.tool_pose(p)
    point = T[:, :3] + L * T[:, [5, 8, 11]]
    final = prog["final"]
    dev = {
        "coarse_tool_point_vs_commanded_mm": float(np.max(np.abs(point - world))),
        "reported_vs_commanded_at_rest": float(
            np.max(np.abs(np.subtract(final["actual_position"][:3], final["position"][:3])))
        ),
    }
    assert max(dev.values()) <= TOL_MM, dev
    pins_home, pins_end = data["home"]["after"]["pins"], final["pins"]
    assert pins_end["tool-length"] == L
    for pin in ("fwd-failures", "fwd-fallbacks", "inv-failures"):
        assert pins_end[pin] == pins_home[pin], pin
    lo, hi = cfg.axis_box()
    assert np.all(world >= lo - 1e-9) and np.all(world <= hi + 1e-9)
    jlo, jhi = cfg.joint_limits()
    assert np.all(coarse >= jlo) and np.all(coarse <= jhi)
    moving = np.any(np.abs(np.diff(fb, axis=0)) > 0, axis=1)
    it = t[cfg.module + ".fwd-iterations"][1:][moving].astype(int)
    assert it.max() <= 4, np.unique(it, return_counts=True)
    step, limit = np.abs(np.diff(coarse, axis=0)).max(axis=0), _step_limits(cfg.ini, 3)
    assert np.all(step <= limit * (1.0 - STEP_MARGIN)), (step, limit)
    _record(
        "rigid",
        "linuxcnc_rigid",
        {
            "step_per_cycle_over_limit": [round(float(v), 3) for v in step / limit],
            "samples": len(world),
            "motion_seconds": round(prog["seconds"], 2),
            "tool_length_mm": L,
            "iterations_while_moving": {str(k): int(np.sum(it == k)) for k in range(it.max() + 1)},
            "iterations_max": int(it.max()),
            "iterations_mean": round(float(it.mean()), 3),
            "inv_steps_max_pin": pins_end.get("inv-steps-max"),
            "max_deviation": {k: float(f"{v:.3g}") for k, v in dev.items()},
            "linuxcnc_run_seconds": round(facts["seconds"], 2),
        },
    )
