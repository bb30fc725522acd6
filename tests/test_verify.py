"""python -m derive verify: a G-code program run in the headless LinuxCNC simulation and reported.

The headless tests need LinuxCNC 2.9, halcompile, rs274 and root (derive/headless/world.py); they
are skipped with the reason where these are missing and fail under CI=true, as
tests/test_linuxcnc.py's are.  Each planted program (tests/linuxcnc/) makes one kind of problem
at a known line; the clean programs run without one.  The default tier runs the 3-dof HP1 (a
clean program compared with an independent headless run of tests/linuxcnc/driver.py, a program
that leaves the workspace, one the interpreter rejects); the shipped wrist geometries, the drive
limits and the planted joint limit are in the thorough tier (each run costs 10 to 50 s).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from derive import geometry, output, runtime
from derive.headless import verify, world
from tests.conftest import GENERATED, ROOT, run_cli, shared
from tests.linuxcnc import lcnc

PROGRAMS = ROOT / "tests" / "linuxcnc"
WRIST = ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml"
HEAD = ROOT / "derive" / "geometries" / "tricept_hp1_ac_head.toml"
KEYS = {"ok", "program", "geometry", "cycles", "feed_scale", "joints", "singularities", "problems"}
JOINT_KEYS = {
    "name",
    "unit",
    "min",
    "max",
    "limit",
    "peak_velocity",
    "velocity_limit",
    "peak_acceleration",
    "acceleration_limit",
    "line_of_peak_velocity",
}
PROBLEM_KEYS = {"line", "kind", "joint", "value", "limit", "message"}


def _need_linuxcnc():
    reason = lcnc.missing() or (None if shutil.which("rs274") else "rs274 (LinuxCNC's interpreter) is missing")
    if reason:
        assert os.environ.get("CI", "").lower() != "true", f"LinuxCNC tests may not be skipped under CI: {reason}"
        pytest.skip(reason)


def _line_of(program: Path, start: str, first: bool = False) -> int:
    """The 1-based line (as an editor shows it) of the only line of ``program`` starting with
    ``start`` (with ``first``, of the first such line)."""
    lines = [k + 1 for k, text in enumerate(program.read_text().splitlines()) if text.startswith(start)]
    assert lines and (first or len(lines) == 1), (program, start, lines)
    return lines[0]


def _verify(out: Path, program: Path, geometry_file: Path | None = None, **where):
    args = ["verify", *(["--geometry", geometry_file] if geometry_file else []), program, "--out", out, "--json"]
    res = run_cli(*args, **where)
    report = json.loads(res.stdout) if res.returncode in (0, 1) and res.stdout.strip() else None
    return res, report


def _shape(report: dict) -> None:
    assert set(report) == KEYS
    for j in report["joints"]:
        assert set(j) == JOINT_KEYS
        assert j["unit"] in ("mm", "deg")
    for p in report["problems"]:
        assert set(p) == PROBLEM_KEYS
        assert p["kind"] in verify.KINDS
    assert report["ok"] == (not report["problems"])


@pytest.fixture()
def hp1_out(tmp_path):
    """An output folder holding the default geometry's generated output (a copy of generated/: the
    command reuses it; generated/ itself is never written)."""
    out = tmp_path / "hp1"
    shutil.copytree(GENERATED, out)
    return out


# --- default tier -------------------------------------------------------------------------------


def test_help_and_make_target():
    """--help names the command line of docs/verify.md and the exit statuses; make verify passes
    GEOMETRY, OUT and PROGRAM on and, without PROGRAM, says so and exits 2."""
    res = run_cli("verify", "--help")
    assert res.returncode == 0, res.stderr
    words = " ".join(res.stdout.split())
    for part in (
        "--geometry",
        "PROGRAM.ngc",
        "--out DIR",
        "--json",
        "Exit status: 0",
        ", 1 a problem",
        ", 2 bad input",
    ):
        assert part in words, (part, res.stdout)
    make = subprocess.run(
        ["make", "-n", "verify", "PROGRAM=p.ngc", "GEOMETRY=g.toml", "OUT=o"], cwd=ROOT, capture_output=True, text=True
    )
    assert make.returncode == 0 and "-m derive verify --geometry g.toml --out o p.ngc" in make.stdout, make.stdout
    make = subprocess.run(["make", "-s", "verify"], cwd=ROOT, capture_output=True, text=True)
    assert make.returncode == 2 and "give PROGRAM=file.ngc" in make.stdout + make.stderr


def test_missing_program_is_bad_input(tmp_path):
    res = run_cli("verify", tmp_path / "nothing.ngc", "--out", tmp_path / "out")
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "nothing.ngc: no such G-code file" in res.stderr
    assert not (tmp_path / "out").exists()


def test_committed_generated_folder_is_refused():
    res = run_cli("verify", PROGRAMS / "path.ngc", "--out", GENERATED)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "generated" in res.stderr
    assert not (GENERATED / "verify").exists()


def test_rejected_program_is_bad_input_with_the_interpreters_message(hp1_out):
    _need_linuxcnc()
    res, _ = _verify(hp1_out, PROGRAMS / "verify_bad.ngc")
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert "interpreter rejects it: line 3:" in res.stderr
    assert not (hp1_out / "verify").exists()


def test_clean_program_matches_an_independent_headless_run(hp1_out, tmp_path):
    """path.ngc on the HP1 runs clean; the report's ranges and peak speeds are those of
    tests/linuxcnc/driver.py's own run of the same configuration and program.  The command writes
    nothing outside OUT's verify/: not in its working folder, not in $HOME (LinuxCNC's interpreter
    writes the tool table's memory map .tool.mmap into $HOME, where a running LinuxCNC keeps its
    own), not in the system's module folder.  matplotlib keeps its font cache where MPLCONFIGDIR
    says: here the test process's own cache, which already holds it."""
    _need_linuxcnc()
    import matplotlib

    program = PROGRAMS / "path.ngc"
    home, cwd = tmp_path / "home", tmp_path / "cwd"
    home.mkdir()
    cwd.mkdir()
    env = {**os.environ, "HOME": str(home), "MPLCONFIGDIR": matplotlib.get_cachedir()}
    modules, before = world.folder_digest(), output.read_tree(hp1_out)
    res, report = _verify(hp1_out, program, cwd=cwd, env=env)
    assert res.returncode == 0, res.stderr
    assert list(home.iterdir()) == [] and list(cwd.iterdir()) == [] and world.folder_digest() == modules
    assert output.read_tree(hp1_out, skip=("verify",)) == before
    assert sorted(output.read_tree(hp1_out / "verify")) == ["joints.png", "manifest.json", "report.json", "run.json"]
    _shape(report)
    assert report["ok"] and report["feed_scale"] == 1.0 and report["problems"] == []
    assert [j["name"] for j in report["joints"]] == ["q1", "q2", "q3"]
    assert [s["kind"] for s in report["singularities"]] == ["parallel"]
    assert (hp1_out / "verify" / "joints.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((hp1_out / "verify" / "report.json").read_text()) == report
    # the independent run: the test driver, the same module built again, its own sampler
    folder = hp1_out / "linuxcnc"
    _, _, so = lcnc.build(folder, "triceptkins", tmp_path / "so")
    data, facts = lcnc.run(folder, "tricept", [program], tmp_path / "run", so)
    assert "driver_error" not in data, (data.get("driver_error"), facts)
    run = data["programs"][0]
    assert run["errors"] == [] and run["overruns"] == 0
    cols = run["columns"]
    rows = np.array(run["samples"], dtype=float)
    moving = rows[:, cols.index("motion.program-line")] > 0
    dt = 1e-3
    assert report["cycles"] > 1000
    for j, joint in enumerate(report["joints"]):
        q = rows[:, cols.index(f"joint.{j}.pos-cmd")]
        # LinuxCNC's planner is deterministic: both runs command the same path; the extremes are met
        # at rest or at a path's turning point, where a servo cycle's phase moves them by far less
        # than 1e-6 mm
        assert math.isclose(joint["min"], q[moving].min(), abs_tol=1e-6)
        assert math.isclose(joint["max"], q[moving].max(), abs_tol=1e-6)
        v = np.abs(np.diff(q)) / dt
        # the peak speed is a cruise speed of the planner (flat at the top): within 1e-3 relative of
        # the other run's, whatever the phase of its servo cycles
        assert math.isclose(joint["peak_velocity"], v.max(), rel_tol=1e-3)
        assert joint["peak_velocity"] <= joint["velocity_limit"]


def test_leaving_the_workspace_is_unreachable_at_its_line(hp1_out):
    """outside_arc.ngc: its G2 arc leaves the workspace, the module refuses, LinuxCNC stops."""
    _need_linuxcnc()
    program = PROGRAMS / "outside_arc.ngc"
    res, report = _verify(hp1_out, program)
    assert res.returncode == 1, res.stderr
    _shape(report)
    kinds = [(p["kind"], p["line"]) for p in report["problems"]]
    assert ("unreachable", _line_of(program, "G2 ")) in kinds
    assert any("kinematicsInverse failed" in p["message"] for p in report["problems"])


def test_drive_limits_are_validated_naming_the_key():
    base = {
        "name": "t",
        "base": {"side": 600.0},
        "platform": {"side": 173.0},
        "workspace": {"r": [930.0, 1530.0], "alpha_deg": [-60.0, 60.0], "beta_deg": [-60.0, 60.0]},
    }
    for bad in (0.0, -1.0, 1e300, float("inf"), float("nan"), "fast", True):
        for key in ("max_velocity", "max_acceleration"):
            with pytest.raises(geometry.GeometryError) as err:
                geometry.from_dict({**base, "legs": {key: bad}})
            assert err.value.key == f"legs.{key}"
    wrist = geometry.load(WRIST)
    data = __import__("tomllib").loads(WRIST.read_text())
    data["wrist"]["axes"][1]["max_velocity_deg"] = -5.0
    with pytest.raises(geometry.GeometryError) as err:
        geometry.from_dict(data)
    assert err.value.key == "wrist.axes[1].max_velocity_deg"
    data["wrist"]["axes"][1]["max_velocity_deg"] = 90.0
    data["wrist"]["axes"][2]["max_acceleration_deg"] = 900.0
    given = geometry.from_dict(data)
    assert given.wrist[1].max_velocity_deg == 90.0 and given.wrist[2].max_acceleration_deg == 900.0
    assert given.sha256 != wrist.sha256
    # a geometry without them keeps its hash (and so its generated files' banners)
    ok = geometry.from_dict({**base, "legs": {"max_velocity": 400.0, "max_acceleration": 4000.0}})
    assert (ok.leg_max_velocity, ok.leg_max_acceleration) == (400.0, 4000.0)
    assert geometry.from_dict(base).sha256 != ok.sha256
    assert "leg_max_velocity" not in geometry.from_dict(base).canonical()


# --- thorough tier ------------------------------------------------------------------------------


def _generated(tmp_path_factory, name: str, geometry_file: Path) -> Path:
    def make(folder):
        res = run_cli("regenerate", "--geometry", geometry_file, "--out", folder / "out", "--no-figures")
        assert res.returncode == 0, res.stderr
        return folder / "out"

    return shared(tmp_path_factory, f"verify-{name}", make)


def _copy(src: Path, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(src, out)
    return out


@pytest.mark.thorough
def test_axis_limit_refusal_is_linuxcnc_error_at_its_line(hp1_out):
    _need_linuxcnc()
    program = PROGRAMS / "outside.ngc"
    res, report = _verify(hp1_out, program)
    assert res.returncode == 1, res.stderr
    _shape(report)
    errors = [p for p in report["problems"] if p["kind"] == "linuxcnc_error"]
    # LinuxCNC refuses the move with two messages ("... would exceed Z's positive limit", "invalid
    # params in linear command"), both of that line
    assert errors and {p["line"] for p in errors} == {_line_of(program, "G1 Z")}
    assert any("would exceed" in p["message"] for p in errors)


@pytest.mark.thorough
def test_planted_joint_limit_is_found_at_its_line(hp1_out, tmp_path):
    """A configuration whose JOINT_2 MAX_LIMIT is narrowed below what path.ngc's first move needs:
    LinuxCNC stops there and the report says joint_limit at that line."""
    _need_linuxcnc()
    folder = hp1_out / "linuxcnc"
    work = tmp_path / "narrowed"
    shutil.copytree(folder, work)
    ini = verify.read_ini(work / "tricept.ini")
    home = float(ini["JOINT_2"]["HOME"])
    text = (work / "tricept.ini").read_text()
    old = f"MAX_LIMIT = {ini['JOINT_2']['MAX_LIMIT']}"
    start = text.index("[JOINT_2]")
    text = text[:start] + text[start:].replace(old, f"MAX_LIMIT = {home + 50.0}", 1)
    (work / "tricept.ini").write_text(text)
    program = PROGRAMS / "path.ngc"
    data = verify.record(work, "tricept", program)
    joints = verify.joints_of(verify.read_ini(work / "tricept.ini"))
    geo = geometry.load(geometry.DEFAULT_GEOMETRY)
    report = verify.analyse(data, joints, geo, runtime.load_python(hp1_out, "tricept"), program.name)
    _shape(report)
    hits = [p for p in report["problems"] if p["kind"] == "joint_limit"]
    assert hits, report["problems"]
    assert {p["line"] for p in hits} == {_line_of(program, "G0 X", first=True)}
    # LinuxCNC refuses the move before it starts, naming joint 2 (from 0): the third leg
    assert {p["joint"] for p in hits} == {"q3"}
    assert any(data["errors"]), "LinuxCNC itself must have stopped"


@pytest.mark.thorough
def test_drive_limits_set_the_joint_limits_and_are_found(tmp_path_factory, tmp_path):
    """The HP1 with [legs] max_velocity 400 mm/s, max_acceleration 4000 mm/s^2: the INI's leg joints
    carry them, path.ngc (planned for the axes' 1500 mm/s) exceeds both, and the feed scale brings
    the fastest joint's peak within its limit."""
    _need_linuxcnc()
    toml = tmp_path / "drive.toml"
    toml.write_text(
        (ROOT / "derive" / "geometries" / "tricept_hp1.toml").read_text()
        + "\n[legs]\nmax_velocity = 400.0\nmax_acceleration = 4000.0\n"
    )
    out = tmp_path / "out"
    program = PROGRAMS / "path.ngc"
    res, report = _verify(out, program, toml)
    assert res.returncode == 1, res.stderr
    _shape(report)
    ini = verify.read_ini(out / "linuxcnc" / "tricept.ini")
    for j in range(3):
        assert float(ini[f"JOINT_{j}"]["MAX_VELOCITY"]) == 400.0
        assert float(ini[f"JOINT_{j}"]["MAX_ACCELERATION"]) == 4000.0
    kinds = {p["kind"] for p in report["problems"]}
    assert {"joint_velocity", "joint_acceleration"} <= kinds
    # one joint_velocity problem per leg (each peaks above 400 mm/s), at the line of its peak
    peaks = {j["name"]: j["line_of_peak_velocity"] for j in report["joints"]}
    fast = [p for p in report["problems"] if p["kind"] == "joint_velocity"]
    assert sorted(p["joint"] for p in fast) == ["q1", "q2", "q3"]
    assert all(p["line"] == peaks[p["joint"]] and p["value"] > p["limit"] == 400.0 for p in fast)
    peak = max(j["peak_velocity"] / j["velocity_limit"] for j in report["joints"])
    assert 0 < report["feed_scale"] <= 1.0 / peak < report["feed_scale"] + 1e-3


@pytest.mark.thorough
def test_three_axis_wrist_clean_and_through_its_singularity(tmp_path_factory, tmp_path):
    _need_linuxcnc()
    out = _copy(_generated(tmp_path_factory, "wrist", WRIST), tmp_path)
    res, report = _verify(out, PROGRAMS / "whole.ngc", WRIST)
    assert res.returncode == 0, res.stderr
    _shape(report)
    assert [j["unit"] for j in report["joints"]] == ["mm"] * 3 + ["deg"] * 3
    assert {s["kind"] for s in report["singularities"]} == {"parallel", "wrist"}
    assert report["joints"] and all(j["peak_velocity"] <= j["velocity_limit"] for j in report["joints"])
    program = PROGRAMS / "verify_singular.ngc"
    res, report = _verify(out, program, WRIST)
    assert res.returncode == 1, res.stderr
    # the tool tilted back through the first wrist axis: the module refuses the pose 1 deg from it
    # (inv-status SINGULAR) and LinuxCNC stops on that line; no joint went faster than its limit
    line = _line_of(program, "G1 A0 B-10")
    assert [(p["kind"], p["line"]) for p in report["problems"]] == [("singularity", line)], report["problems"]
    assert "kinematicsInverse" in report["problems"][0]["message"]
    wrist = [s for s in report["singularities"] if s["kind"] == "wrist"][0]
    assert verify.WRIST_NEAR <= wrist["closest"] < 1.5 * verify.WRIST_NEAR


@pytest.mark.thorough
def test_ac_head_leaves_home_within_the_c_joints_speed(tmp_path_factory, tmp_path):
    """The A/C head's home is tilted off its singularity (docs/linuxcnc.md): leaving it and along
    the whole program no joint exceeds its MAX_VELOCITY, and the program runs clean."""
    _need_linuxcnc()
    out = _copy(_generated(tmp_path_factory, "head", HEAD), tmp_path)
    res, report = _verify(out, PROGRAMS / "whole_head.ngc", HEAD)
    assert res.returncode == 0, (res.stderr, report and report["problems"])
    _shape(report)
    assert all(j["peak_velocity"] <= j["velocity_limit"] for j in report["joints"])
    assert report["feed_scale"] == 1.0
