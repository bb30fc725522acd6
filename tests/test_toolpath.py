"""`python -m derive simulate --tool-path`: a five-axis tool path replayed through the generated
tool_ik (derive/studies/toolpath.py), on the shipped example path tests/toolpaths/circle_tilted.csv."""

import json

import numpy as np
import pytest

from derive import geometry
from derive.conventions.errors import UsageError
from derive.conventions.status import Status
from derive.studies import toolpath
from tests.conftest import ROOT, TOOL_GEOMETRIES, run_cli

PATH = ROOT / "tests" / "toolpaths" / "circle_tilted.csv"


def _run(tool_built, key, *extra, path=PATH):
    b = tool_built[key]
    return run_cli("simulate", "--geometry", TOOL_GEOMETRIES[key], "--out", b.folder, "--tool-path", path, *extra)


@pytest.mark.parametrize(
    "key,backend",
    [
        ("wrist", "c"),
        ("ac", "python"),
        pytest.param("wrist", "python", marks=pytest.mark.thorough),
        pytest.param("ac", "c", marks=pytest.mark.thorough),
    ],
)
def test_the_example_path_replays(tool_built, tmp_path, key, backend):
    """Every row solved; the joints reproduce the path (tool_fk back to the tool point and axis);
    the report's speeds are those of the joints written; the plot is ours."""
    b = tool_built[key]
    csv, png = tmp_path / "joints.csv", tmp_path / "path.png"
    res = _run(tool_built, key, "--backend", backend, "--json", "--csv", csv, "--plot", png)
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["statuses"] == {"OK": 151} and s["rows"] == 151 and s["form"] == "axis"
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    t, joints = rows[:, 0], rows[:, 1 : 1 + b.nm.N]
    target = toolpath.load(PATH)
    T, _, st = b.py.tool_fk(joints, return_status=True)
    assert np.all(st == Status.OK)
    assert np.max(np.abs(T[:, :3] - target.T[:, :3])) < 1e-7  # mm: dk_newton's tol and more
    assert np.max(np.abs(T[:, [5, 8, 11]] - target.T[:, [5, 8, 11]])) < 1e-9  # the tool axis
    v = np.gradient(joints, t, axis=0)
    assert s["speed"]["q1"]["max"] == pytest.approx(float(np.max(np.abs(v[:, 0]))), rel=1e-12)
    assert s["speed"]["theta_1"]["max"] == pytest.approx(float(np.degrees(np.max(np.abs(v[:, 3])))), rel=1e-12)
    # the path passes the shipped wrists' singularity (tool axis along the first axis) closely
    assert s["singularity"]["min_s"] < 1e-3 and rows[:, -1].min() == pytest.approx(s["singularity"]["min_s"])
    # continuity: ref = the previous row keeps every angle on one branch, no turn jumps
    assert np.max(np.abs(np.diff(joints[:, 3:], axis=0))) < np.radians(5.0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and toolpath._our_png(png.read_bytes())


def test_rotation_form_gives_the_same_joints(tool_built, tmp_path):
    """The same path written with its rotations (the transported frames) replays to the same joints."""
    target = toolpath.load(PATH)
    lines = ["t,x,y,z," + ",".join(toolpath.ROTATION)]
    lines += [",".join(repr(float(v)) for v in (t, *T)) for t, T in zip(target.t, target.T)]
    path = tmp_path / "rotations.csv"
    path.write_text("\n".join(lines) + "\n")
    out = {}
    for name, p in (("axis", PATH), ("rotation", path)):
        res = _run(tool_built, "wrist", "--json", "--csv", tmp_path / f"{name}.csv", path=p)
        assert res.returncode == 0, res.stderr
        out[name] = np.loadtxt(tmp_path / f"{name}.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(out["rotation"], out["axis"], rtol=0, atol=1e-12)


def test_bad_tool_paths_exit_2(tool_built, tmp_path):
    """Each bad file is refused naming the problem (toolpath.load, which the command calls first);
    through the command, with exit status 2 and one line."""
    cases = {
        "header": ("t,x,y,z,a,b,c\n0,1,2,3,0,0,1\n1,1,2,3,0,0,1\n", "the header must be"),
        "not numbers": ("t,x,y,z,ax,ay,az\n0,1,2,3,0,0,1\n1,one,2,3,0,0,1\n", "is not a list of numbers"),
        "time runs back": ("t,x,y,z,ax,ay,az\n1,0,0,1600,0,0,1\n0,0,0,1600,0,0,1\n", "t must increase"),
        "zero axis": ("t,x,y,z,ax,ay,az\n0,0,0,1600,0,0,1\n1,0,0,1600,0,0,0\n", "the tool axis is zero"),
        "one row": ("t,x,y,z,ax,ay,az\n0,0,0,1600,0,0,1\n", "at least two rows"),
    }
    for what, (text, why) in cases.items():
        path = tmp_path / f"{what.replace(' ', '_')}.csv"
        path.write_text(text)
        with pytest.raises(UsageError, match=why):
            toolpath.load(path)
    res = _run(tool_built, "wrist", path=tmp_path / "header.csv")
    assert res.returncode == 2 and res.stderr.startswith("error: --tool-path"), res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_refuses_a_geometry_without_a_wrist_and_a_foreign_plot(tool_built, tmp_path):
    res = run_cli(
        "simulate", "--geometry", TOOL_GEOMETRIES["rigid"], "--out", tool_built["rigid"].folder, "--tool-path", PATH
    )
    assert res.returncode == 2 and "has no [wrist]" in res.stderr
    foreign = tmp_path / "mine.png"
    foreign.write_bytes(b"not a plot of ours")
    res = _run(tool_built, "wrist", "--plot", foreign)
    assert res.returncode == 2 and foreign.read_bytes() == b"not a plot of ours"


def test_rows_without_a_solution_are_reported(tool_built, tmp_path):
    """A target the machine cannot reach (INVALID_INPUT: the wrist centre inside |W| <= h) fails
    that row, the replay goes on from the last solution, and the exit status is 1."""
    text = PATH.read_text().splitlines()
    head = [ln for ln in text if not ln.startswith("#")]
    rows = head[1:]
    rows[5] = "0.1,0,0,300,0,0,1"  # |W| = 50 mm < h = 150 mm
    path = tmp_path / "holes.csv"
    path.write_text("\n".join([head[0], *rows]) + "\n")
    res = _run(tool_built, "wrist", "--json", path=path)
    assert res.returncode == 1 and "rows without a solution" in res.stderr
    s = json.loads(res.stdout)
    assert s["statuses"] == {"OK": 150, "INVALID_INPUT": 1} and s["first_not_ok"]["row"] == 7


def test_parallel_transport_keeps_the_axis_and_twists_least():
    axes = toolpath.load(PATH).T[:, [5, 8, 11]]
    R = toolpath.transported_frames(axes)
    np.testing.assert_allclose(R[:, :, 2], axes, atol=1e-15)
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    # between rows the frame turns about the axis by no more than the axis itself turns
    for k in range(1, len(R)):
        turn = np.arccos(np.clip((np.trace(R[k - 1].T @ R[k]) - 1) / 2, -1, 1))
        assert turn <= np.arccos(np.clip(axes[k - 1] @ axes[k], -1, 1)) + 1e-12
    flip = toolpath._smallest_turn(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(flip @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], atol=1e-15)
    assert geometry.load(TOOL_GEOMETRIES["wrist"]).wrist is not None


def test_machine_figure(tool_built, tmp_path):
    """--machine-plot draws the machine at the first row: what it draws is the pose of those joints
    (legs of the right lengths, the wrist centre on the platform's axis at h, the tool point the
    path's), the PNG is byte-stable and ours, and a foreign file is refused."""
    from derive.studies import machine_figure

    b = tool_built["wrist"]
    png = tmp_path / "machine.png"
    res = _run(tool_built, "wrist", "--json", "--csv", tmp_path / "j.csv", "--machine-plot", png)
    assert res.returncode == 0, res.stderr
    joints = np.loadtxt(tmp_path / "j.csv", delimiter=",", skiprows=1)[0, 1 : 1 + b.nm.N]
    g = machine_figure.geometry_of_pose(b.py, b.geo, joints)
    np.testing.assert_allclose(np.linalg.norm(g["b"] - g["a"], axis=-1), joints[:3], rtol=1e-12)
    np.testing.assert_allclose(g["W"], g["p"] * (1 + b.nm.h / np.linalg.norm(g["p"])), rtol=1e-12)
    np.testing.assert_allclose(g["P"], toolpath.load(PATH).T[0, :3], atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(g["omegas"], axis=-1), 1.0, rtol=1e-12)
    first = png.read_bytes()
    assert machine_figure._ours(first) and first == machine_figure.draw(
        b.py, b.geo, joints, toolpath.load(PATH).T[:, :3]
    )
    foreign = tmp_path / "foreign.png"
    foreign.write_bytes(b"x")
    res = _run(tool_built, "wrist", "--machine-plot", foreign)
    assert res.returncode == 2 and foreign.read_bytes() == b"x"


def test_docs_numbers_are_the_replays(tool_built):
    """docs/machine.md quotes docs/machine-toolpath.json, and a fresh replay (C backend, as the
    page's command) gives that file's numbers."""
    docs = " ".join((ROOT / "docs" / "machine.md").read_text().split())
    saved = json.loads((ROOT / "docs" / "machine-toolpath.json").read_text())
    res = _run(tool_built, "wrist", "--json")
    fresh = json.loads(res.stdout)
    for key in ("rows", "statuses", "first_not_ok"):
        assert fresh[key] == saved[key]
    for name, v in saved["speed"].items():
        assert fresh["speed"][name]["max"] == pytest.approx(v["max"], rel=1e-9)
    assert fresh["singularity"]["min_s"] == pytest.approx(saved["singularity"]["min_s"], rel=1e-6)
    sp = saved["speed"]
    assert (
        f"q1 {sp['q1']['max']:.1f} mm/s, q2 {sp['q2']['max']:.1f} mm/s, q3 {sp['q3']['max']:.1f} mm/s, "
        f"theta_1 {sp['theta_1']['max']:.1f} deg/s, theta_2 {sp['theta_2']['max']:.1f} deg/s, "
        f"theta_3 {sp['theta_3']['max']:.1f} deg/s"
    ) in docs
    sing = saved["singularity"]
    assert f"least s {sing['min_s']:.2e} at t = {sing['t']:g} s" in docs
    m = saved["limit_margin"]
    assert (
        f"theta_1 {m['theta_1']['min_deg']:.1f} deg, theta_2 {m['theta_2']['min_deg']:.1f} deg, "
        f"theta_3 {m['theta_3']['min_deg']:.1f} deg"
    ) in docs
    assert f"all {saved['statuses']['OK']} rows OK" in docs
