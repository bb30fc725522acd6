"""python -m derive dynamics (drive sizing): the JSON document and its units, hand-checkable motions
(at rest: the gravity holding forces; a point mass on a straight line: the statics of eq. (11)),
the smoothing differences against exact derivatives, the case study's exact derivatives, the maps'
closed-form worst case, the folder rules and the refusals."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from derive import geometry, output, pipeline, runtime
from derive.commands import cli
from derive.studies import drive_sizing as sizing
from derive.studies import motion as mo
from tests import docs_facts
from tests.conftest import ROOT, shared

GEOMETRIES = Path(__file__).parent / "geometries"
WRIST = GEOMETRIES / "dynamics_wrist.toml"  # the paper's robot with a three-axis wrist
POINT = GEOMETRIES / "sizing_point_mass.toml"  # one point mass at O_3, no wrist, no friction
NO_DYNAMICS = ROOT / "derive" / "geometries" / "tricept_hp1.toml"
TOOL_PATH = Path(__file__).parent / "toolpaths" / "circle_tilted.csv"
REST_WRIST = [0.0, 0.0, 1250.0, 0.3, -0.7, 0.2]  # inside the workspace and the wrist's limits


def _generated(tmp_path_factory, path, name):
    """The geometry's generated output, made once per session (the same folder as
    tests/test_dynamics_engine.py's for the wrist), read only."""
    geo = geometry.load(path)

    def make(folder):
        output.write_tree(pipeline.generate(geo).files, folder / "out")
        return folder / "out"

    return geo, shared(tmp_path_factory, name, make)


@pytest.fixture(scope="module")
def wrist(tmp_path_factory):
    return _generated(tmp_path_factory, WRIST, "dynamics-wrist")


@pytest.fixture(scope="module")
def point(tmp_path_factory):
    return _generated(tmp_path_factory, POINT, "sizing-point-mass")


@pytest.fixture
def wrist_out(wrist, tmp_path):
    """A copy of the wrist machine's generated output that a test may write OUT/dynamics/ into."""
    return wrist[0], Path(shutil.copytree(wrist[1], tmp_path / "out"))


@pytest.fixture
def point_out(point, tmp_path):
    return point[0], Path(shutil.copytree(point[1], tmp_path / "out"))


def derive_dynamics(capsys, geometry_file, out, *options):
    """(exit status, stdout, stderr) of `python -m derive dynamics`, run in this process."""
    code = cli.main(["dynamics", "--geometry", str(geometry_file), "--out", str(out), *map(str, options)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def write_trajectory(path, t, s):
    n = s.shape[1] - 3
    head = ",".join(mo.trajectory_columns(n))
    np.savetxt(path, np.column_stack([t, s]), delimiter=",", fmt="%.17g", header=head, comments="")
    return path


# --- the document -----------------------------------------------------------------------------------


def test_json_has_the_stated_shape_and_units(capsys, wrist_out, tmp_path):
    geo, out = wrist_out
    t = np.linspace(0.0, 1.0, 11)
    traj = write_trajectory(tmp_path / "rest.csv", t, np.tile(REST_WRIST, (len(t), 1)))
    code, stdout, err = derive_dynamics(capsys, WRIST, out, "--trajectory", traj, "--json")
    assert code == 0, err
    doc = json.loads(stdout)
    assert list(doc) == ["geometry", "samples", "actuators"]
    assert doc["geometry"] == geo.name and doc["samples"] == len(t)
    assert [a["name"] for a in doc["actuators"]] == ["q1", "q2", "q3", "theta1", "theta2", "theta3"]
    assert [a["unit"] for a in doc["actuators"]] == ["N"] * 3 + ["N m"] * 3
    for a in doc["actuators"]:
        assert list(a) == ["name", "unit", "peak", "rms", "peak_speed", "peak_power"]
        assert all(isinstance(a[k], float) for k in ("peak", "rms", "peak_speed", "peak_power"))
    files = set(output.read_tree(out / sizing.FOLDER))
    assert files == {"series.csv", "efforts.png", "summary.json", "manifest.json"}


def test_speeds_are_in_mm_per_s_and_deg_per_s_and_powers_in_watts(wrist, tmp_path):
    """A constant-rate motion: the legs' speed is J^-1 p_dot (mm/s), the wrist's its rate in deg/s,
    the power effort x rate (N mm/s / 1000 = W; N m rad/s = W)."""
    geo, out = wrist
    module = runtime.load_python(out, geo.name)
    t = np.linspace(0.0, 0.1, 21)
    rate = np.array([40.0, -30.0, 20.0, 0.5, 0.25, -0.4])  # mm/s, rad/s
    s = np.array(REST_WRIST) + t[:, None] * rate
    result = sizing.efforts(module, mo.sampled(t, s, "line", 7))
    doc = sizing.summary(result, geo)
    q_dot = np.einsum("kij,kj->ki", module.jinv(s[:, :3]), np.broadcast_to(rate[:3], (len(t), 3)))
    # a straight line: the fit is exact, the rates are rate to rounding (1e-9 relative is far above it)
    assert np.allclose(result.rates[:, :3], q_dot, rtol=1e-9, atol=1e-9)
    for j, a in enumerate(doc["actuators"]):
        if j < 3:
            assert np.isclose(a["peak_speed"], np.max(np.abs(q_dot[:, j])), rtol=1e-9)
            want_power = np.max(np.abs(result.tau[:, j] * q_dot[:, j])) / 1000.0
        else:
            assert np.isclose(a["peak_speed"], np.degrees(abs(rate[j])), rtol=1e-9)
            want_power = np.max(np.abs(result.tau[:, j] * rate[j]))
        assert np.isclose(a["peak_power"], want_power, rtol=1e-9)


# --- hand-checkable motions ---------------------------------------------------------------------


def test_at_rest_the_efforts_are_the_gravity_holding_forces(capsys, wrist_out, tmp_path):
    geo, out = wrist_out
    module = runtime.load_python(out, geo.name)
    t = np.linspace(0.0, 2.0, 9)
    traj = write_trajectory(tmp_path / "rest.csv", t, np.tile(REST_WRIST, (len(t), 1)))
    code, stdout, err = derive_dynamics(capsys, WRIST, out, "--trajectory", traj, "--json")
    assert code == 0, err
    held = np.abs(module.gravity_forces(REST_WRIST))
    doc = json.loads(stdout)
    # the fit's derivatives of constant data are rounding (1e-12 mm/s^2 and below): 1e-9 relative
    assert np.allclose([a["peak"] for a in doc["actuators"]], held, rtol=1e-9)
    assert np.allclose([a["rms"] for a in doc["actuators"]], held, rtol=1e-9)
    assert np.allclose([a["peak_speed"] for a in doc["actuators"]], 0.0, atol=1e-9)
    assert np.allclose([a["peak_power"] for a in doc["actuators"]], 0.0, atol=1e-9)


@pytest.mark.parametrize("accel", [0.0, 2.5])
def test_a_point_mass_on_a_straight_line_needs_the_statics_of_its_weight_and_inertia(point, accel):
    """One point mass m at O_3, massless legs, no friction: J^-T f = m (p_ddot - g) at every sample
    of a straight line p0 + v t + a t^2 / 2 (constant velocity when a = 0), p_ddot from the fit."""
    geo, out = point
    module = runtime.load_python(out, geo.name)
    m, g = geo.dynamics.moving.mass, np.array(geo.dynamics.gravity)
    direction = np.array([0.6, -0.48, 0.64])
    t = np.linspace(0.0, 0.4, 41)
    s = np.array([60.0, 40.0, 1100.0]) + np.outer(300.0 * t + 0.5 * 1000.0 * accel * t * t, direction)
    result = sizing.efforts(module, mo.sampled(t, s, "line", 7))
    want = m * (accel * direction - g)  # N
    # the fit is exact on a quadratic: rounding only, far below 1e-9 of the weight
    assert np.allclose(module.statics(s, result.tau), want, rtol=0.0, atol=1e-9 * m * np.linalg.norm(g))


# --- the smoothing differences ------------------------------------------------------------------


def test_the_fit_is_exact_on_a_cubic_on_uneven_samples():
    rng = np.random.default_rng(20)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 60))
    c = np.array([3.0, -40.0, 700.0, 1200.0])  # mm, mm/s, mm/s^2, mm/s^3
    y = ((c[3] * t + c[2]) * t + c[1]) * t + c[0]
    d1, d2 = mo.smoothed_derivatives(t, y[:, None])
    # rounding of a least-squares fit of values ~1e3 mm at steps of ~1 ms: well below 1e-6
    assert np.allclose(d1[:, 0], (3 * c[3] * t + 2 * c[2]) * t + c[1], rtol=0, atol=1e-6)
    assert np.allclose(d2[:, 0], 6 * c[3] * t + 2 * c[2], rtol=0, atol=1e-3)


@pytest.mark.parametrize("window", [5, 7, 9])
def test_the_fit_errs_on_a_polynomial_by_the_stated_constants(window):
    """On even spacing, away from the ends, y = t^4 gives the acceleration's error c2 h^2 y'''' and
    y = t^5 the rate's error c1 h^4 y^(5), exactly (no higher terms for these degrees)."""
    h = 2e-3
    t = np.arange(100) * h
    c1, c2 = mo.error_constants(window)
    inner = slice(window, -window)
    _, d2 = mo.smoothed_derivatives(t, (t**4)[:, None], window)
    assert np.allclose(d2[inner, 0] - 12 * t[inner] ** 2, c2 * h**2 * 24, rtol=1e-6, atol=1e-12)
    d1, _ = mo.smoothed_derivatives(t, (t**5)[:, None], window)
    # the rate's leading term and the next (h^4 t y^(6) = 0 for a quintic): exact to rounding of t^5
    assert np.allclose(d1[inner, 0] - 5 * t[inner] ** 4, c1 * h**4 * 120, rtol=1e-5, atol=1e-14)


def test_the_fit_errs_at_the_ends_within_the_stated_constants():
    """y = t^4 on even spacing: the end samples' errors are at most e1 h^3 y'''' (rate) and
    e2 h^2 y'''' (acceleration), and reach them (at the first and the last sample)."""
    h, window = 2e-3, mo.DEFAULT_WINDOW
    t = np.arange(60) * h
    e1, e2 = mo.end_error_constants(window)
    d1, d2 = mo.smoothed_derivatives(t, (t**4)[:, None], window)
    for ends in (slice(0, window // 2), slice(-(window // 2), None)):
        rate_err = np.abs(d1[ends, 0] - 4 * t[ends] ** 3) / (24 * h**3)
        accel_err = np.abs(d2[ends, 0] - 12 * t[ends] ** 2) / (24 * h**2)
        # rounding of t^4 (~1e-5) over h^3 and h^2: far below 1e-6 of the constants
        assert np.all(rate_err <= e1 * (1 + 1e-6)) and np.all(accel_err <= e2 * (1 + 1e-6))
        assert np.isclose(rate_err.max(), e1, rtol=1e-6) and np.isclose(accel_err.max(), e2, rtol=1e-6)


def test_the_docs_state_the_default_windows_error_constants():
    c1, c2 = mo.error_constants(mo.DEFAULT_WINDOW)
    e1, e2 = mo.end_error_constants(mo.DEFAULT_WINDOW)
    docs_facts.check("sizing.window", mo.DEFAULT_WINDOW, "d")
    docs_facts.check("sizing.c1", abs(c1), ".3f")
    docs_facts.check("sizing.c2", abs(c2), ".3f")
    docs_facts.check("sizing.e1", e1, ".3f")
    docs_facts.check("sizing.e2", e2, ".3f")


@pytest.mark.parametrize("machine", ["wrist", "point"])
def test_the_case_studys_derivatives_are_those_of_its_poses(request, machine):
    """The exact route (p_dot = J q_dot, p_ddot = J (q_ddot - H[p_dot, p_dot])) against central
    differences of p(t) = dk(q(t)) at t +- 1 ms, on the cubics' open interval: the printed case
    study on the paper's robot (the wrist machine), the mapped one on the point-mass machine."""
    geo, out = request.getfixturevalue(machine)
    module = runtime.load_python(out, geo.name)
    from derive.paper import equations as paper
    from derive.studies import simulate as sim

    def legs(t):
        return (sim.case_study(t) if paper.is_paper_geometry(geo) else sim.mapped_case_study(module, geo, t)[0]).qd

    m = mo.case_study(out, geo, module)
    k = np.arange(100, 1900, 97)
    d = 1e-3
    p = [mo.legs_to_platform(module, legs(m.t[k] + e), m.s[k, :3]) for e in (-d, 0.0, d)]
    rate = (p[2] - p[0]) / (2 * d)
    accel = (p[2] - 2 * p[1] + p[0]) / d**2
    # truncation d^2/6 p''' and d^2/12 p'''' (p's derivatives ~1e3 mm/s^n here: ~1e-3), and
    # dk_newton's 1e-9 mm tolerance over d^2 (1e-3 mm/s^2): 1e-2 absolute, on values up to ~1e3
    assert np.allclose(m.s_dot[k, :3], rate, rtol=0, atol=1e-2)
    assert np.allclose(m.s_ddot[k, :3], accel, rtol=0, atol=1e-1)
    assert np.all(m.s_dot[:, 3:] == 0.0) and np.all(m.s_ddot[:, 3:] == 0.0)
    assert np.max(np.abs(m.s_ddot[k, :3])) > 10.0  # a motion that accelerates (mm/s^2)


def test_the_case_study_on_a_point_mass_needs_the_statics_of_its_weight_and_inertia(capsys, point_out):
    """The default motion (the mapped case study) end to end: J^-T f = m (p_ddot - g) at every sample
    of series.csv, the efforts' peaks those of the series."""
    geo, out = point_out
    module = runtime.load_python(out, geo.name)
    code, stdout, err = derive_dynamics(capsys, POINT, out, "--json")
    assert code == 0, err
    with open(out / sizing.FOLDER / "series.csv") as fh:
        head = fh.readline().strip().split(",")
    table = np.loadtxt(out / sizing.FOLDER / "series.csv", delimiter=",", skiprows=1)
    col = {name: i for i, name in enumerate(head)}
    p = table[:, [col["x"], col["y"], col["z"]]]
    a = table[:, [col["x_ddot"], col["y_ddot"], col["z_ddot"]]] / 1000.0  # m/s^2
    f = table[:, [col["effort_q1"], col["effort_q2"], col["effort_q3"]]]
    m, g = geo.dynamics.moving.mass, np.array(geo.dynamics.gravity)
    # the CSV's 17 digits round-trip every double: the kernels' rounding only
    assert np.allclose(module.statics(p, f), m * (a - g), rtol=0.0, atol=1e-9 * m * np.linalg.norm(g))
    doc = json.loads(stdout)
    from derive.studies import simulate as sim

    assert doc["samples"] == len(table) == len(sim.sample_times(sim.CASE_DT, sim.CASE_T_END))
    assert np.allclose([x["peak"] for x in doc["actuators"]], np.max(np.abs(f), axis=0), rtol=1e-12)


@pytest.mark.parametrize(
    "options, word",
    [
        (["--accel", "3"], "--accel"),  # without --map
        (["--map", "--accel", "-1"], "--accel"),
        (["--map", "--accel", "nan"], "--accel"),
        (["--window", "9"], "--window"),  # the case study is differentiated exactly
    ],
)
def test_bad_options_exit_2_in_one_line(capsys, point_out, options, word):
    geo, out = point_out
    code, stdout, err = derive_dynamics(capsys, POINT, out, *options)
    assert code == 2 and word in err and len(err.strip().splitlines()) == 1
    assert not (out / sizing.FOLDER).exists()


@pytest.mark.parametrize("window", ["4", "6"])
def test_a_bad_window_exits_2(capsys, point_out, tmp_path, window):
    geo, out = point_out
    t = np.linspace(0.0, 1.0, 11)
    traj = write_trajectory(tmp_path / "rest.csv", t, np.tile([50.0, 30.0, 1000.0], (len(t), 1)))
    code, stdout, err = derive_dynamics(capsys, POINT, out, "--trajectory", traj, "--window", window)
    assert code == 2 and "--window" in err and len(err.strip().splitlines()) == 1


# --- the maps ----------------------------------------------------------------------------------


def test_the_maps_worst_case_is_the_largest_over_sampled_directions(wrist):
    """|f_g,i| + A |F_i| bounds |f_i| over accelerations of norm A and is reached: checked against
    2,000 random directions (the bound holds; the best sampled comes within 2 % of it)."""
    geo, out = wrist
    module = runtime.load_python(out, geo.name)
    d = sizing.maps(module, geo, 4.0, n=3)
    rng = np.random.default_rng(7)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    x = np.array([d["r"][1], d["alpha"][0], d["beta"][2]])
    s = np.concatenate([module.p_of_x(x), mo.wrist_rest(geo)])
    acc = np.zeros((len(u), 6))
    acc[:, :3] = 4.0 * 1000.0 * u
    f = module.inverse_dynamics(np.broadcast_to(s, acc.shape), np.zeros_like(acc), acc)[:, :3]
    sampled = np.max(np.abs(f))
    worst = d["worst"][1, 0, 2]
    assert sampled <= worst * (1 + 1e-12)
    assert sampled >= 0.98 * worst
    assert np.allclose([d["f1"][1, 0, 2], d["f2"][1, 0, 2], d["f3"][1, 0, 2]], module.gravity_forces(s)[:3])


def test_map_writes_both_maps(capsys, wrist_out):
    geo, out = wrist_out
    code, stdout, err = derive_dynamics(capsys, WRIST, out, "--map", "--accel", "3")
    assert code == 0, err
    files = set(output.read_tree(out / sizing.FOLDER))
    assert {"map_gravity.png", "map_accel.png", "series.csv", "efforts.png"} <= files
    report = json.loads((out / sizing.FOLDER / "summary.json").read_text())
    assert report["maps"]["accel_m_s2"] == 3.0
    assert report["maps"]["largest_leg_force_N"] >= report["maps"]["holding_force_max_abs_N"]


# --- the folder rules and refusals ---------------------------------------------------------------


def test_the_folder_is_written_when_new_or_ours_and_refused_otherwise(capsys, point_out, tmp_path):
    geo, out = point_out
    t = np.linspace(0.0, 1.0, 9)
    traj = write_trajectory(tmp_path / "rest.csv", t, np.tile([50.0, 30.0, 1000.0], (len(t), 1)))
    assert derive_dynamics(capsys, POINT, out, "--trajectory", traj)[0] == 0
    first = output.read_tree(out / sizing.FOLDER)
    assert derive_dynamics(capsys, POINT, out, "--trajectory", traj)[0] == 0  # ours: replaced
    assert output.read_tree(out / sizing.FOLDER) == first  # and deterministic
    (out / sizing.FOLDER / "notes.txt").write_text("mine")
    code, stdout, err = derive_dynamics(capsys, POINT, out, "--trajectory", traj)
    assert code == 2 and "notes.txt" in err and len(err.strip().splitlines()) == 1
    assert (out / sizing.FOLDER / "notes.txt").read_text() == "mine"


def test_a_geometry_without_dynamics_exits_2_in_one_line(capsys, tmp_path):
    code, stdout, err = derive_dynamics(capsys, NO_DYNAMICS, tmp_path / "out")
    assert code == 2 and "[dynamics]" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "text, line",
    [
        ("t,x,y\n0,1,2\n", 1),  # the header
        ("t,x,y,z,theta1\n0,50,30,1000,0\n", 1),  # a wrist column on a machine without one
        ("t,x,y,z\n0,50,30,1000\n1,50,30,nan\n", 3),  # not finite
        ("t,x,y,z\n0,50,30,1000\n1,50,30\n", 3),  # too few values
        ("t,x,y,z\n0,50,30,1000\n0.5,50,30,1000\n0.5,50,30,1000\n", 4),  # t does not increase
        ("t,x,y,z\n0,50,30,1000\nzero,50,30,1000\n", 3),  # not a number
    ],
)
def test_bad_trajectory_files_exit_2_naming_the_line(capsys, point_out, tmp_path, text, line):
    geo, out = point_out
    path = tmp_path / "bad.csv"
    path.write_text(text)
    code, stdout, err = derive_dynamics(capsys, POINT, out, "--trajectory", path)
    assert code == 2 and f"line {line}" in err and len(err.strip().splitlines()) == 1
    assert not (out / sizing.FOLDER).exists()


def test_too_few_samples_for_the_window_exit_2(capsys, point_out, tmp_path):
    geo, out = point_out
    t = np.linspace(0.0, 1.0, 5)
    traj = write_trajectory(tmp_path / "short.csv", t, np.tile([50.0, 30.0, 1000.0], (len(t), 1)))
    code, stdout, err = derive_dynamics(capsys, POINT, out, "--trajectory", traj)
    assert code == 2 and "window" in err and len(err.strip().splitlines()) == 1


def test_a_set_point_the_kernels_refuse_exits_1_in_one_line(capsys, point_out, tmp_path):
    """p on the y axis (alpha undefined): inverse_dynamics says INVALID_INPUT; nothing is written."""
    geo, out = point_out
    t = np.linspace(0.0, 1.0, 9)
    s = np.tile([50.0, 30.0, 1000.0], (len(t), 1))
    s[4] = [0.0, 900.0, 0.0]
    traj = write_trajectory(tmp_path / "y_axis.csv", t, s)
    code, stdout, err = derive_dynamics(capsys, POINT, out, "--trajectory", traj)
    assert code == 1 and "sample 5" in err and len(err.strip().splitlines()) == 1
    assert not (out / sizing.FOLDER).exists()


@pytest.mark.parametrize("value", ["1e300", "1e-300"])
def test_extreme_positions_exit_1_in_one_line_without_a_warning(capsys, point_out, tmp_path, value):
    """A sample at 1e300 mm (its differences overflow) or a platform at 1e-300 mm from O_0: the
    kernels refuse them, one line, no numpy warning."""
    geo, out = point_out
    t = np.linspace(0.0, 1.0, 9)
    s = np.tile([50.0, 30.0, 1000.0], (len(t), 1))
    s[4] = float(value)
    traj = write_trajectory(tmp_path / "extreme.csv", t, s)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy warning would raise here
        code, stdout, err = derive_dynamics(capsys, POINT, out, "--trajectory", traj)
    assert code == 1 and "sample 5" in err and len(err.strip().splitlines()) == 1, err
    assert not (out / sizing.FOLDER).exists()


def test_a_tool_path_is_sized_through_tool_ik(capsys, wrist_out):
    geo, out = wrist_out
    code, stdout, err = derive_dynamics(capsys, WRIST, out, "--tool-path", TOOL_PATH, "--json")
    assert code == 0, err
    doc = json.loads(stdout)
    rows = [ln for ln in TOOL_PATH.read_text().splitlines()[1:] if ln.strip() and not ln.startswith("#")]
    assert doc["samples"] == len(rows) - 1  # less the header
    assert all(a["peak"] > 0 and a["peak_speed"] > 0 for a in doc["actuators"][:3])


def test_the_docs_table_is_the_shipped_wrist_machines_tool_path(capsys, tmp_path_factory, tmp_path):
    """docs/dynamics-sizing.md's table: the example tool path on the shipped wrist machine (its own,
    illustrative [dynamics] with friction), 4 significant digits."""
    shipped = ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml"
    geo, folder = _generated(tmp_path_factory, shipped, "dynamics-shipped-wrist")
    out = Path(shutil.copytree(folder, tmp_path / "out"))
    code, stdout, err = derive_dynamics(capsys, shipped, out, "--tool-path", TOOL_PATH, "--json")
    assert code == 0, err
    doc = json.loads(stdout)
    docs_facts.check("sizing.shipped_samples", doc["samples"], "d")
    table = docs_facts.table("sizing.shipped_tool_path")
    assert [r[0] for r in table.rows] == [a["name"] for a in doc["actuators"]]
    for row, a in zip(table.rows, doc["actuators"]):
        speed, speed_unit = row[4].split()
        assert row[3] == a["unit"] and speed_unit == ("mm/s" if a["unit"] == "N" else "deg/s")
        written = [float(row[1]), float(row[2]), float(speed), float(row[5])]
        computed = [a["peak"], a["rms"], a["peak_speed"], a["peak_power"]]
        # the page gives 4 significant digits: half a unit of the 4th digit is at most 5e-4 relative
        assert np.allclose(written, computed, rtol=5e-4, atol=0.0), (row, computed)
