"""The whole machine (derive.machine): geometry sections, the product of exponentials, the
closed-form inverse kinematics on every branch, branch rules, statuses, the Jacobian, and the
mpmath reference against the numpy reference.

Tolerances are in units of u = 2^-53 (double).  A pose or a round trip is a straight-line program
of a few hundred operations on lengths up to L = r_max + |wrist points| + |t0| (about 2100 mm
here); with the verifier's error-growth constant 2^7 (derive.verify) a position is held to
2^7 u L and a rotation entry to 2^7 u.  Measured values are in the final report of the branch.
"""

import math
import tomllib
from pathlib import Path

import mpmath
import numpy as np
import pytest

from derive import geometry
from derive import machine as MM
from derive.conventions.status import Status
from tests.conftest import GENERATED, ROOT
from tests.conftest import machine_poses as _random_poses

U = 2.0**-53
GROWTH = 2.0**7
GEOMETRIES = ROOT / "derive" / "geometries"
HP1 = (GEOMETRIES / "tricept_hp1.toml").read_text()
WRIST = GEOMETRIES / "tricept_hp1_wrist.toml"
AC_HEAD = GEOMETRIES / "tricept_hp1_ac_head.toml"

# a general three-axis spherical wrist: the axes' points are anywhere on the lines, the second
# axis is not orthogonal to the first (so part of the orientations is out of reach), and the tool
# has an offset and a rotation
SKEW_WRIST = """
[wrist]
axes = [
  { point = [0.0, 0.0, 100.0], direction = [0.0, 0.0, 2.0], limits_deg = [-180.0, 180.0] },
  { point = [0.0, 50.0, 150.0], direction = [0.0, 1.0, 1.0], limits_deg = [-170.0, 170.0] },
  { point = [10.0, 0.0, 100.0], direction = [1.0, 0.0, 0.0], limits_deg = [-200.0, 200.0] },
]
[tool]
position = [20.0, -30.0, 350.0]
rotation = [[0.0, 0.6, 0.8], [1.0, 0.0, 0.0], [0.0, 0.8, -0.6]]
"""
RIGID_TOOL = """
[tool]
position = [30.0, -20.0, 250.0]
rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
"""
# the HP1 wrist with asymmetric limits, for the branch rules
LIMITED_WRIST = """
[wrist]
axes = [
  { point = [0.0, 0.0, 150.0], direction = [0.0, 0.0, 1.0], limits_deg = [-90.0, 90.0] },
  { point = [0.0, 0.0, 150.0], direction = [0.0, 1.0, 0.0], limits_deg = [-30.0, 100.0] },
  { point = [0.0, 0.0, 150.0], direction = [0.0, 0.0, 1.0], limits_deg = [-180.0, 180.0] },
]
[tool]
position = [0.0, 0.0, 400.0]
"""


def _geo(text):
    return geometry.from_dict(tomllib.loads(text))


@pytest.fixture(scope="module")
def geos():
    return {
        "wrist": geometry.load(WRIST),
        "ac": geometry.load(AC_HEAD),
        "skew": _geo(HP1 + SKEW_WRIST),
        "rigid": _geo(HP1 + RIGID_TOOL),
        "limited": _geo(HP1 + LIMITED_WRIST),
    }


@pytest.fixture(scope="module")
def nms(geos, py_kernels):
    """The numpy references; the committed generated module is the HP1's parallel structure."""
    return {k: MM.NumpyMachine(g, parallel=py_kernels) for k, g in geos.items()}


@pytest.fixture(scope="module")
def refs(geos):
    return {k: MM.MachineReference(MM.Machine(geos[k])) for k in ("wrist", "ac", "skew", "rigid")}


def _length_scale(nm):
    return nm.geo.r_range[1] + float(np.max(np.abs(nm.points), initial=0.0)) + float(np.linalg.norm(nm.t0))


def _pose_error(nm, T1, T2, axis_only=False):
    """(max position error in mm, max rotation error): the whole rotation, or for n = 2 only the z axis."""
    rot = [5, 8, 11] if axis_only else list(range(3, 12))
    return float(np.max(np.abs(T1[..., :3] - T2[..., :3]))), float(np.max(np.abs(T1[..., rot] - T2[..., rot])))


# --- geometry: the sections ------------------------------------------------------------------------


def test_file_without_the_sections_hashes_as_before(hp1):
    """Nothing generated today changes: the default geometry's hash is the one recorded in the
    committed generated/manifest.json, and its canonical form has no wrist or tool entry."""
    import json

    manifest = json.loads((GENERATED / "manifest.json").read_text())
    assert hp1.wrist is None and hp1.tool is None
    assert hp1.sha256 == manifest["geometry"]["sha256"]
    assert "wrist" not in hp1.canonical() and "tool" not in hp1.canonical()


def test_sections_enter_the_canonical_form(geos, hp1):
    g = geos["ac"]
    canon = g.canonical()
    assert canon["wrist"][1] == {
        "point": [0.0, 0.0, 120.0],
        "direction": [1.0, 0.0, 0.0],
        "limits_deg": [-100.0, 100.0],
    }
    assert canon["tool"]["rotation"] == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # omitted: identity
    assert {k: v for k, v in canon.items() if k not in ("wrist", "tool")} == hp1.canonical()
    assert g.sha256 != hp1.sha256 != geos["wrist"].sha256 != g.sha256
    # the identity written out and left out are the same machine
    text = AC_HEAD.read_text().replace(
        "position = [0.0, 0.0, 420.0]", "position = [0.0, 0.0, 420.0]\nrotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]"
    )
    assert _geo(text).sha256 == g.sha256


def test_shipped_examples(geos):
    w, ac = geos["wrist"], geos["ac"]
    assert len(w.wrist) == 3 and len(ac.wrist) == 2
    assert geometry.wrist_centre(w.wrist)[0] == 150.0 and geometry.wrist_centre(ac.wrist)[0] == 120.0
    for path in (WRIST, AC_HEAD):
        text = path.read_text()
        assert "ILLUSTRATIVE" in text and "gives" in text  # the paper gives no wrist dimensions
        assert geometry.load(path).name == "tricept"


def _with(text):
    """HP1 with the sections: top-level keys before its tables, tables after them."""
    if text.startswith("["):
        return HP1 + text
    head, sep, tail = text.partition("\n[")
    return head + "\n" + HP1 + ("[" + tail if sep else "")


W3 = """[wrist]
axes = [
  { point = [0.0, 0.0, 150.0], direction = [0.0, 0.0, 1.0], limits_deg = [-180.0, 180.0] },
  { point = [0.0, 0.0, 150.0], direction = [0.0, 1.0, 0.0], limits_deg = [-110.0, 110.0] },
  { point = [0.0, 0.0, 150.0], direction = [0.0, 0.0, 1.0], limits_deg = [-180.0, 180.0] },
]
[tool]
position = [0.0, 0.0, 400.0]
"""
W2 = """[wrist]
axes = [
  { point = [0.0, 0.0, 120.0], direction = [0.0, 0.0, 1.0], limits_deg = [-360.0, 360.0] },
  { point = [0.0, 0.0, 120.0], direction = [1.0, 0.0, 0.0], limits_deg = [-100.0, 100.0] },
]
[tool]
position = [0.0, 0.0, 420.0]
"""
AX = [
    "{ point = [0.0, 0.0, 150.0], direction = [0.0, 0.0, 1.0], limits_deg = [-180.0, 180.0] }",
    "{ point = [0.0, 0.0, 150.0], direction = [0.0, 1.0, 0.0], limits_deg = [-110.0, 110.0] }",
]


def _axis(j, old, new, text=W3):
    """W3 with the j-th axis line's ``old`` replaced by ``new``."""
    lines = text.splitlines()
    idx = [i for i, ln in enumerate(lines) if ln.strip().startswith("{ point")][j]
    assert old in lines[idx], (old, lines[idx])
    lines[idx] = lines[idx].replace(old, new)
    return "\n".join(lines) + "\n"


BAD = [
    ("wrist not a table", "wrist = 3\n[tool]\nposition = [0.0, 0.0, 1.0]\n", "wrist", "must be a table"),
    ("unknown wrist key", W3.replace("[wrist]\n", "[wrist]\nspeed = 1.0\n"), "wrist.speed", "unknown key"),
    ("unknown top key beside them", "mass = 1\n" + W3, "mass", "unknown key"),
    ("axes missing", "[wrist]\n[tool]\nposition = [0.0, 0.0, 1.0]\n", "wrist.axes", "missing"),
    ("axes not a list", "[wrist]\naxes = 3\n[tool]\nposition = [0.0, 0.0, 1.0]\n", "wrist.axes", "must be a list"),
    (
        "one axis",
        f"[wrist]\naxes = [{AX[0]}]\n[tool]\nposition = [0.0, 0.0, 400.0]\n",
        "wrist.axes",
        "2 or 3 axes, got 1",
    ),
    (
        "four axes",
        f"[wrist]\naxes = [{AX[0]}, {AX[1]}, {AX[0]}, {AX[1]}]\n[tool]\nposition = [0.0, 0.0, 400.0]\n",
        "wrist.axes",
        "2 or 3 axes, got 4",
    ),
    (
        "axis not a table",
        f"[wrist]\naxes = [{AX[0]}, 3]\n[tool]\nposition = [0.0, 0.0, 400.0]\n",
        "wrist.axes[1]",
        "must be a table",
    ),
    ("unknown axis key", _axis(0, "limits_deg", "colour = 1, limits_deg"), "wrist.axes[0].colour", "unknown key"),
    ("axis key missing", _axis(1, ", limits_deg = [-110.0, 110.0]", ""), "wrist.axes[1].limits_deg", "missing"),
    (
        "zero direction",
        _axis(1, "direction = [0.0, 1.0, 0.0]", "direction = [0.0, 0.0, 0.0]"),
        "wrist.axes[1].direction",
        "nonzero",
    ),
    ("nan point", _axis(0, "point = [0.0, 0.0, 150.0]", "point = [0.0, 0.0, nan]"), "wrist.axes[0].point[2]", "finite"),
    (
        "inf direction",
        _axis(2, "direction = [0.0, 0.0, 1.0]", "direction = [inf, 0.0, 1.0]"),
        "wrist.axes[2].direction[0]",
        "finite",
    ),
    (
        "bool point",
        _axis(0, "point = [0.0, 0.0, 150.0]", "point = [true, 0.0, 150.0]"),
        "wrist.axes[0].point[0]",
        "must be a number",
    ),
    (
        "short direction",
        _axis(0, "direction = [0.0, 0.0, 1.0]", "direction = [0.0, 1.0]"),
        "wrist.axes[0].direction",
        "three numbers",
    ),
    ("reversed limits", _axis(1, "[-110.0, 110.0]", "[110.0, -110.0]"), "wrist.axes[1].limits_deg", "reversed"),
    ("empty limits", _axis(1, "[-110.0, 110.0]", "[20.0, 20.0]"), "wrist.axes[1].limits_deg", "reversed or empty"),
    ("nan limit", _axis(1, "[-110.0, 110.0]", "[-110.0, nan]"), "wrist.axes[1].limits_deg[1]", "finite"),
    (
        "axes 1 and 2 parallel",
        _axis(1, "direction = [0.0, 1.0, 0.0]", "direction = [0.0, 0.0, -3.0]"),
        "wrist.axes[1].direction",
        "parallel to wrist.axes[0]",
    ),
    (
        "axes 2 and 3 parallel",
        _axis(2, "direction = [0.0, 0.0, 1.0]", "direction = [0.0, 1.0, 1e-8]"),
        "wrist.axes[2].direction",
        "parallel to wrist.axes[1]",
    ),
    (
        "axis misses the z axis",
        _axis(1, "point = [0.0, 0.0, 150.0]", "point = [5.0, 0.0, 150.0]"),
        "wrist.axes[1].point",
        "misses the platform's z axis by 5 mm",
    ),
    (
        "axis misses the centre",
        _axis(2, "point = [0.0, 0.0, 150.0]", "point = [3.0, -4.0, 150.0]"),
        "wrist.axes[2].point",
        "misses the wrist centre (0, 0, 150) mm, where wrist.axes[1] meets the platform's z axis, by 5 mm",
    ),
    ("centre behind the base joint", W3.replace("150.0", "-1000.0"), "wrist.axes", "must have z > -r_min = -930 mm"),
    ("wrist without tool", W3.split("[tool]")[0], "tool", "a [wrist] needs a [tool]"),
    ("tool not a table", "tool = [1.0]\n", "tool", "must be a table"),
    ("unknown tool key", W3.replace("[tool]\n", "[tool]\nmass = 3.0\n"), "tool.mass", "unknown key"),
    (
        "tool position missing",
        W3.replace("position = [0.0, 0.0, 400.0]", "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"),
        "tool.position",
        "missing",
    ),
    (
        "tool position nan",
        W3.replace("position = [0.0, 0.0, 400.0]", "position = [0.0, nan, 400.0]"),
        "tool.position[1]",
        "finite",
    ),
    ("rotation not 3x3", W3 + "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]\n", "tool.rotation", "3x3"),
    (
        "rotation short row",
        W3 + "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0], [0.0, 0.0, 1.0]]\n",
        "tool.rotation[1]",
        "three numbers",
    ),
    (
        "rotation not orthonormal",
        W3 + "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.000001]]\n",
        "tool.rotation",
        "not orthonormal",
    ),
    (
        "rotation a reflection",
        W3 + "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]\n",
        "tool.rotation",
        "det = -1",
    ),
    (
        "rotation nan",
        W3 + "rotation = [[nan, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n",
        "tool.rotation[0][0]",
        "finite",
    ),
    (
        "n = 2: tool off the line",
        W2.replace("position = [0.0, 0.0, 420.0]", "position = [0.0, 7.0, 420.0]"),
        "tool.position",
        "misses it by 7 mm",
    ),
    (
        "n = 2: tool axis along axis 2",
        W2 + "rotation = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]\n",
        "tool.rotation",
        "parallel to wrist.axes[1]",
    ),
]


@pytest.mark.parametrize("case,text,key,problem", BAD, ids=[b[0] for b in BAD])
def test_bad_sections_are_refused(tmp_path, case, text, key, problem):
    bad = tmp_path / "bad.toml"
    bad.write_text(_with(text))
    with pytest.raises(geometry.GeometryError) as info:
        geometry.load(bad)
    assert info.value.key == key, str(info.value)
    assert problem in info.value.problem, str(info.value)


@pytest.mark.parametrize("case,text,key,problem", BAD[::4], ids=[b[0] for b in BAD[::4]])
def test_cli_refuses_bad_sections_and_leaves_output_untouched(tmp_path, capsys, case, text, key, problem):
    """Exit 2, one line naming the key, the output folder as it was (as any bad geometry)."""
    from derive.commands import cli

    bad = tmp_path / "bad.toml"
    bad.write_text(_with(text))
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("previous output")
    assert cli.main(["regenerate", "--geometry", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert key in err and problem in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_tolerances_of_the_checks():
    """Within the stated tolerances a wrist passes: an axis 1e-7 mm off its centre (MEET_TOL 1e-9
    relative to 150 mm), a rotation 1e-10 off orthonormal; just beyond them it is refused."""
    _geo(_with(_axis(2, "point = [0.0, 0.0, 150.0]", "point = [1e-7, 0.0, 150.0]")))
    with pytest.raises(geometry.GeometryError):
        _geo(_with(_axis(2, "point = [0.0, 0.0, 150.0]", "point = [1e-6, 0.0, 150.0]")))
    _geo(_with(W3 + "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0000000001]]\n"))
    # a tool frame at the centre, or a wrist centre on the platform, are fine
    _geo(_with(W2.replace("420.0", "120.0")))
    _geo(_with(W3.replace("150.0", "0.0")))


# --- the forward map against an independent product of exponentials ---------------------------------


def _twist_exp(w, q, theta):
    """exp(theta [xi]) of the unit twist (w, -w x q) as a 4 x 4 matrix, by a Taylor series with
    scaling and squaring: independent of Rodrigues' formula (accurate to about 2^k u, k <= 4 squarings
    for |theta| <= 2 pi)."""
    w = np.asarray(w, float) / np.linalg.norm(w)
    xi = np.zeros((4, 4))
    xi[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    xi[:3, 3] = -np.cross(w, q)
    k = max(0, int(np.ceil(np.log2(abs(theta) / 0.5 + 1e-300))))  # |A| <= 1/2: each squaring doubles the error
    A = xi * theta / 2.0**k
    E, term = np.eye(4), np.eye(4)
    for i in range(1, 25):
        term = term @ A / i
        E = E + term
    for _ in range(k):
        E = E @ E
    return E


def _platform_from_angles(p):
    al, be = math.atan2(p[0], p[2]), math.atan2(p[1], math.hypot(p[0], p[2]))
    ca, sa, cb, sb = math.cos(al), math.sin(al), math.cos(be), math.sin(be)
    Ry = np.array([[ca, 0, sa], [0, 1, 0], [-sa, 0, ca]])
    Rx = np.array([[1, 0, 0], [0, cb, sb], [0, -sb, cb]])  # R_x(-beta)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Ry @ Rx, p
    return T


@pytest.mark.parametrize(
    "which,path_or_text", [("wrist", WRIST), ("ac", AC_HEAD), ("skew", HP1 + SKEW_WRIST), ("rigid", HP1 + RIGID_TOOL)]
)
def test_tool_pose_is_the_product_of_exponentials(nms, which, path_or_text):
    """From the raw TOML numbers (not the Geometry): T_3(p) E_1 ... E_n T_tool0."""
    raw = tomllib.loads(path_or_text.read_text() if isinstance(path_or_text, Path) else path_or_text)
    axes = raw.get("wrist", {}).get("axes", [])
    T0 = np.eye(4)
    T0[:3, 3] = raw["tool"]["position"]
    T0[:3, :3] = raw["tool"].get("rotation", np.eye(3))
    nm = nms[which]
    p, theta = _random_poses(nm, 40, seed=3, spill=0.05)
    T = nm.tool_pose(p, theta)
    L = _length_scale(nm)
    for i in range(len(p)):
        A = _platform_from_angles(p[i])
        for j, ax in enumerate(axes):
            A = A @ _twist_exp(ax["direction"], np.array(ax["point"], float), theta[i, j])
        A = A @ T0
        np.testing.assert_allclose(T[i, :3], A[:3, 3], rtol=0, atol=GROWTH * U * L)
        np.testing.assert_allclose(T[i, 3:].reshape(3, 3), A[:3, :3], rtol=0, atol=GROWTH * U)


def test_tool_pose_statuses(nms):
    nm = nms["wrist"]
    p = np.array(
        [[0.0, 0.0, 1200.0], [0.0, 0.0, 1700.0], [0.0, 0.0, 1200.0], [np.nan, 0.0, 1200.0], [0.0, 1000.0, 0.0]]
    )
    th = np.array([[0.1, 0.2, 0.3], [0.1, 0.2, 0.3], [0.1, 2.0, 0.3], [0.1, 0.2, 0.3], [0.1, 0.2, 0.3]])
    T, st = nm.tool_pose(p, th, return_status=True)
    assert st.tolist() == [MM.OK, MM.OUTSIDE_WORKSPACE, MM.OUTSIDE_WORKSPACE, MM.INVALID_INPUT, MM.INVALID_INPUT]
    assert np.all(np.isfinite(T[:3])) and np.all(np.isnan(T[3:]))  # 2.0 rad > 110 deg: outside, computed
    with pytest.raises(ValueError, match=r"theta must have shape \(\.\.\., 3\)"):
        nm.tool_pose(p, th[:, :2])


def test_symbolic_pose_in_x_and_in_p_agree(refs, geos):
    """The SymPy T_tool in x (sines and cosines) and trig-free in p, at 40 digits."""
    import sympy as sp

    from derive.model import parallel as M

    m = refs["skew"].machine
    fx = sp.lambdify(list(M.X) + list(m.theta), list(m.tool_pose("x")), modules="mpmath")
    with mpmath.workdps(40):
        for p, th in [((100.0, -200.0, 1200.0), (0.3, -1.2, 2.0)), ((-500.0, 700.0, 600.0), (-2.5, 0.1, -0.4))]:
            ref = refs["skew"].tool_pose(p, th)
            x = [
                mpmath.sqrt(sum(mpmath.mpf(c) ** 2 for c in p)),
                mpmath.atan2(p[0], p[2]),
                mpmath.atan2(p[1], mpmath.sqrt(mpmath.mpf(p[0]) ** 2 + mpmath.mpf(p[2]) ** 2)),
            ]
            got = fx(*x, *[mpmath.mpf(t) for t in th])
            assert max(abs(a - b) for a, b in zip(got, ref)) < mpmath.mpf(10) ** -30


# --- the inverse kinematics: every branch round-trips -------------------------------------------------


@pytest.mark.parametrize("which", ["wrist", "ac", "skew", "limited"])
def test_every_branch_round_trips(nms, which):
    """tool_pose(tool_ik(T)) = T on BOTH branches at 3000 random poses inside the workspace and the
    limits (n = 2: the tool point and z axis only), and one branch is the pose's own joints."""
    nm = nms[which]
    p, theta = _random_poses(nm, 3000, seed=11)
    T = nm.tool_pose(p, theta)
    sol = nm.tool_ik_branches(T)
    assert not np.any(sol["invalid"])
    L = _length_scale(nm)
    np.testing.assert_allclose(sol["p"], p, rtol=0, atol=GROWTH * U * L)
    np.testing.assert_allclose(sol["q"], nm.legs(p), rtol=0, atol=GROWTH * U * L)
    worst = [0.0, 0.0]
    for k in range(2):
        T2 = nm.tool_pose(sol["p"], sol["theta"][:, k])
        e_pos, e_rot = _pose_error(nm, T, T2, axis_only=nm.n == 2)
        worst = [max(worst[0], e_pos), max(worst[1], e_rot)]
    print(
        f"\n{which}: round trip on both branches, max |dP| = {worst[0]:.3g} mm ({worst[0] / (U * L):.2f} u L), "
        f"max |dR| = {worst[1]:.3g} ({worst[1] / U:.2f} u)"
    )
    assert worst[0] <= GROWTH * U * L and worst[1] <= GROWTH * U
    d = np.abs(geometry.wrap(sol["theta"] - theta[:, None, :]))
    own = np.min(np.max(d, axis=-1), axis=-1)
    assert np.all(own <= 1e-9), own.max()  # angles: rounding u / s with s >= ~1e-5 here


def test_round_trip_near_and_at_the_singularity(nms):
    """theta_2 from 1e-3 down to 1e-9 rad: still OK and reproduced to rounding (theta_3 compensates
    theta_1's error, and N is |w_1 x v|^2 without cancellation); theta_2 = 1e-12, inside the band
    SINGULAR_TOL = 1e-10: SINGULAR, theta_1 = ref's, T to O(s) = 1e-12."""
    for which in ("wrist", "ac"):
        nm = nms[which]
        L = _length_scale(nm)
        p = np.array([250.0, -300.0, 1100.0])
        for t2, want in [(1e-3, MM.OK), (1e-6, MM.OK), (1e-9, MM.OK), (-1e-9, MM.OK), (1e-12, MM.SINGULAR)]:
            th = np.array([0.7, t2, -1.1])[: nm.n]
            T = nm.tool_pose(p, th)
            ref = np.concatenate([nm.legs(p), th + 0.01])
            j, st = nm.tool_ik(T, ref, return_status=True)
            assert st == want, (which, t2, st)
            e_pos, e_rot = _pose_error(nm, T, nm.tool_pose(p, j[3:]), axis_only=nm.n == 2)
            bound = GROWTH * U if want == MM.OK else GROWTH * U + 2 * abs(t2)
            assert e_pos <= GROWTH * U * L + 2 * abs(t2) * L and e_rot <= bound, (which, t2, e_pos, e_rot)
            if want == MM.SINGULAR:
                assert j[3] == ref[3]


# --- branch rules ------------------------------------------------------------------------------


def test_nearest_ref_modulo_two_pi(nms):
    nm = nms["wrist"]
    p, theta = _random_poses(nm, 200, seed=21)
    theta[:, 1] = np.where(np.abs(theta[:, 1]) < 0.05, 0.5, theta[:, 1])  # away from the singularity
    T = nm.tool_pose(p, theta)
    sol = nm.tool_ik_branches(T)
    for k in range(2):
        other = sol["theta"][:, k]
        # ref near branch k, and shifted by whole turns: branch k comes back
        turns = 2 * np.pi * np.random.default_rng(100 + k).integers(-2, 3, size=other.shape)
        ref_th = other + np.random.default_rng(k).normal(scale=0.05, size=other.shape) + turns
        ref = np.concatenate([sol["q"], ref_th], -1)
        j, st = nm.tool_ik(T, ref, return_status=True)
        assert np.all(st == MM.OK)
        assert np.max(np.abs(geometry.wrap(j[:, 3:] - other))) < 1e-9
        # each angle is the representative nearest ref, shifted only to fit the limits
        rep = ref_th + geometry.wrap(j[:, 3:] - ref_th)
        inside = (rep >= nm.limits[:, 0]) & (rep <= nm.limits[:, 1])
        np.testing.assert_allclose(np.where(inside, j[:, 3:], rep), rep, atol=1e-12)
        assert np.all((j[:, 3:] >= nm.limits[:, 0]) & (j[:, 3:] <= nm.limits[:, 1]))


def test_null_ref_gives_theta2_nonnegative(nms):
    for which in ("wrist", "ac"):
        nm = nms[which]
        p, theta = _random_poses(nm, 500, seed=31)
        T = nm.tool_pose(p, theta)
        j, st = nm.tool_ik(T, return_status=True)
        assert np.all(st == MM.OK) and np.all(j[:, 4] >= 0)
        e_pos, e_rot = _pose_error(nm, T, nm.tool_pose(p, j[:, 3:]), axis_only=nm.n == 2)
        assert e_pos <= GROWTH * U * _length_scale(nm) and e_rot <= GROWTH * U
        # the principal values: both branches in (-pi, pi], the other branch has theta_2 <= 0
        sol = nm.tool_ik_branches(T)
        assert np.all(np.min(sol["theta"][:, :, 1], axis=1) <= 0)


def test_limits_choose_the_branch_that_fits(nms):
    """LIMITED_WRIST: theta_1 in [-90, 90] deg, theta_2 in [-30, 100] deg."""
    nm = nms["limited"]
    p = np.array([200.0, 150.0, 1250.0])
    deg = np.radians
    # the pose's own branch fits; the other (theta_1 + 180 deg, +20 deg, ...) has theta_2 >= 0 but
    # theta_1 = -170 deg outside: without ref, and with a ref nearer the other branch, the fitting one
    th = deg([10.0, -20.0, 40.0])
    T = nm.tool_pose(p, th)
    other = deg([-170.0, 20.0, -140.0])
    for ref in (None, np.concatenate([nm.legs(p), other])):
        j, st = nm.tool_ik(T, ref, return_status=True)
        assert st == MM.OK and np.allclose(j[3:], th, atol=1e-12), (ref, j)
    # no branch fits (theta_2 = +-105 deg): the nearest ref (or theta_2 >= 0), OUTSIDE_WORKSPACE, written
    th = deg([10.0, 105.0, 40.0])
    T = nm.tool_pose(p, th)
    j, st = nm.tool_ik(T, return_status=True)
    assert st == MM.OUTSIDE_WORKSPACE and np.allclose(j[3:], th, atol=1e-12)
    j, st = nm.tool_ik(T, np.concatenate([nm.legs(p), deg([-170.0, -105.0, -140.0])]), return_status=True)
    assert st == MM.OUTSIDE_WORKSPACE and np.allclose(j[3:], deg([-170.0, -105.0, -140.0]), atol=1e-12)
    e_pos, e_rot = _pose_error(nm, T, nm.tool_pose(p, j[3:]))
    assert e_pos <= GROWTH * U * _length_scale(nm) and e_rot <= GROWTH * U


def test_shift_into_the_limits(nms):
    """HP1 wrist, theta_1 in [-180, 180] deg: ref 175 deg, solution -178 deg.  The representative
    nearest ref is 182 deg, outside: it is shifted by -360 to -178 deg.  The A/C head's C in
    [-360, 360] deg keeps the representative nearest ref: 182 deg."""
    p = np.array([200.0, 150.0, 1250.0])
    for which, want in (("wrist", -178.0), ("ac", 182.0)):
        nm = nms[which]
        th = np.radians([-178.0, 30.0, 10.0])[: nm.n]
        T = nm.tool_pose(p, th)
        ref = np.concatenate([nm.legs(p), np.radians([175.0, 30.0, 10.0])[: nm.n]])
        j, st = nm.tool_ik(T, ref, return_status=True)
        assert st == MM.OK and math.isclose(math.degrees(j[3]), want, abs_tol=1e-9), (which, math.degrees(j[3]))


def test_represent_and_wrap():
    lim = np.radians([[-180.0, 180.0], [0.0, 720.0], [-30.0, 30.0]])
    rep, fits = MM.represent(np.radians([179.0, -10.0, 50.0]), np.radians([-179.0, 0.0, 0.0]), lim)
    # nearest ref -179 deg is -181 deg, outside [-180, 180]: shifted to 179; -10 deg into [0, 720]: 350;
    # 50 deg fits [-30, 30] at no shift: kept, and the vector does not fit
    np.testing.assert_allclose(np.degrees(rep), [179.0, 350.0, 50.0], atol=1e-9)
    assert not fits
    rep, fits = MM.represent(np.radians([100.0, 10.0, 0.0]), None, lim)  # no ref: principal values
    np.testing.assert_allclose(np.degrees(rep), [100.0, 10.0, 0.0], atol=1e-12)
    assert fits
    np.testing.assert_allclose(
        geometry.wrap(np.array([np.pi, -np.pi, 2.5 * np.pi, 0.0, -0.1])),
        [-np.pi, -np.pi, 0.5 * np.pi, 0.0, -0.1],
        atol=1e-15,
    )


# --- statuses --------------------------------------------------------------------------------------


def test_singular_statuses(nms):
    """At theta_2 = 0 (z-y-z: first and last axes aligned; A/C head: spindle along C), and at
    theta_2 = pi (aligned opposite, outside the limits too: SINGULAR takes precedence)."""
    p = np.array([-300.0, 200.0, 1300.0])
    for which in ("wrist", "ac"):
        nm = nms[which]
        L = _length_scale(nm)
        for t2 in (0.0, np.pi):
            th = np.array([0.4, t2, -0.9])[: nm.n]
            T = nm.tool_pose(p, th)
            ref = np.concatenate([nm.legs(p), [1.3, 0.2, 0.5][: nm.n]])
            for r in (ref, None):
                j, st = nm.tool_ik(T, r, return_status=True)
                assert st == MM.SINGULAR, (which, t2, r)
                assert j[3] == (1.3 if r is not None else 0.0)  # ref's theta_1 kept, 0 without ref
                e_pos, e_rot = _pose_error(nm, T, nm.tool_pose(p, j[3:]), axis_only=nm.n == 2)
                assert e_pos <= GROWTH * U * L and e_rot <= GROWTH * U


def test_invalid_and_outside_statuses(nms):
    nm = nms["wrist"]
    p0, th0 = np.array([100.0, -100.0, 1200.0]), np.array([0.3, 0.8, -0.2])
    T0 = nm.tool_pose(p0, th0)
    R0 = T0[3:].reshape(3, 3)
    d = R0 @ nm.d  # W = P - R_t d

    def pose_with_centre(W):
        return np.concatenate([W + d, T0[3:]])

    cases = {
        "nan": np.where(np.arange(12) == 4, np.nan, T0),
        "inf": np.where(np.arange(12) == 0, np.inf, T0),
        "scaled rotation": np.concatenate([T0[:3], (1.001 * R0).ravel()]),
        "reflection": np.concatenate([T0[:3], (-R0).ravel()]),
        "|W| < h": pose_with_centre(np.array([0.0, 0.0, 100.0])),
        "|W| = h": pose_with_centre(np.array([0.0, 0.0, 150.0])),
        "W on the y axis": pose_with_centre(np.array([0.0, 900.0, 0.0])),
    }
    T = np.stack(list(cases.values()))
    j, st = nm.tool_ik(T, return_status=True)
    assert st.tolist() == [MM.INVALID_INPUT] * len(cases), dict(zip(cases, st))
    assert np.all(np.isnan(j))
    # a rotation 1e-9 off orthonormal is accepted (ORTHONORMAL_TOL = 1e-6)
    j, st = nm.tool_ik(np.concatenate([T0[:3], ((1 + 1e-9) * R0).ravel()]), return_status=True)
    assert st == MM.OK
    # a NaN in ref
    j, st = nm.tool_ik(T0, np.array([1.0, 1.0, 1.0, np.nan, 0.0, 0.0]), return_status=True)
    assert st == MM.INVALID_INPUT and np.all(np.isnan(j))
    # the platform outside the box (r = 1700 > r_max): computed and written
    j, st = nm.tool_ik(nm.tool_pose(np.array([0.0, 0.0, 1700.0]), th0), return_status=True)
    assert st == MM.OUTSIDE_WORKSPACE and np.all(np.isfinite(j))
    # the orientation out of the skew wrist's reach: w_1 . z <= sqrt(1/2) on its reachable set, so
    # the last axis cannot be turned onto the first
    # (a target built from its wrist centre W and the wanted Q_d = R(W)^T R_t R0^T)
    sk = nms["skew"]
    W = np.array([100.0, -100.0, 1300.0])
    Qd = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # R_y(-90 deg): e_x (w_3) to e_z (w_1)
    assert np.allclose(Qd @ sk.w[2], sk.w[0])
    for Q, want in ((Qd, MM.INVALID_INPUT), (np.eye(3), MM.OK)):
        Rt = geometry.rotation_of_p(W) @ Q @ sk.R0
        j, st = sk.tool_ik(np.concatenate([W + Rt @ sk.d, Rt.ravel()]), return_status=True)
        assert st == want
    with pytest.raises(ValueError, match=r"T must have shape \(\.\.\., 12\)"):
        nm.tool_ik(T0[:9])
    with pytest.raises(ValueError, match=r"ref must have shape \(\.\.\., 6\)"):
        nm.tool_ik(T0, np.zeros(5))


def test_statuses_are_the_kernels_codes():
    assert tuple(Status) == (MM.OK, MM.OUTSIDE_WORKSPACE, MM.SINGULAR, MM.INVALID_INPUT, MM.NOT_CONVERGED)
    names = ("OK", "OUTSIDE_WORKSPACE", "SINGULAR", "INVALID_INPUT", "NOT_CONVERGED")
    assert [getattr(MM, n) for n in names] == list(range(5))


def test_vectorised_shapes(nms):
    nm = nms["ac"]
    p, theta = _random_poses(nm, 12, seed=41)
    T = nm.tool_pose(p.reshape(3, 4, 3), theta.reshape(3, 4, 2))
    assert T.shape == (3, 4, 12)
    j, st = nm.tool_ik(T, return_status=True)
    assert j.shape == (3, 4, 5) and st.shape == (3, 4)
    J = nm.tool_jacobian(p.reshape(3, 4, 3), theta.reshape(3, 4, 2))
    assert J.shape == (3, 4, 6, 5)
    j1 = nm.tool_ik(T.reshape(12, 12)[5], j.reshape(12, 5)[5])
    np.testing.assert_allclose(j1, j.reshape(12, 5)[5], rtol=1e-14)


# --- the rigid tool ------------------------------------------------------------------------------


def test_rigid_tool(nms, refs):
    nm, ref = nms["rigid"], refs["rigid"]
    p, _ = _random_poses(nm, 2000, seed=51)
    T = nm.tool_pose(p)
    R = geometry.rotation_of_p(p)
    np.testing.assert_allclose(T[:, :3], p + np.einsum("nij,j->ni", R, nm.t0), atol=GROWTH * U * _length_scale(nm))
    np.testing.assert_allclose(T[:, 3:].reshape(-1, 3, 3), R @ nm.R0, atol=GROWTH * U)
    q, st = nm.tool_ik(T, return_status=True)
    assert np.all(st == MM.OK)
    np.testing.assert_allclose(q, nm.legs(p), rtol=0, atol=1e-9)  # legs: cond of p -> q ~ 1, q ~ 2000 mm
    # every branch in mpmath satisfies P = p + R(p) t0; only the principal one is physical here
    for i in range(0, 2000, 400):
        branches = ref.tool_ik_branches(T[i])
        physical = [b for b in branches if b["physical"]]
        assert len(physical) == 1 and max(abs(float(a) - c) for a, c in zip(physical[0]["p"], p[i])) < 1e-9
        got = ref.tool_pose(physical[0]["p"])
        assert max(abs(got[k] - mpmath.mpf(float(T[i, k]))) for k in range(3)) < 1e-30 * 2000
        for b in branches:  # exact on all four, at 40 digits
            assert max(abs(b["P"][k] - mpmath.mpf(float(T[i, k]))) for k in range(3)) < 1e-30 * 2000
    # out of reach, on the y axis, NaN: INVALID; outside the box: OUTSIDE_WORKSPACE, written
    bad = np.zeros((4, 12))
    bad[:, 3:] = np.eye(3).ravel()
    bad[0, :3] = [0.0, 0.0, 10.0]  # |P| < |(t_x, t_y)|
    bad[1, :3] = [0.0, 800.0, 0.0]
    bad[2, :3] = [np.nan, 0.0, 1000.0]
    bad[3, :3] = nm.tool_pose(np.array([0.0, 0.0, 1700.0]))[:3]
    q, st = nm.tool_ik(bad, return_status=True)
    assert st.tolist() == [MM.INVALID_INPUT] * 3 + [MM.OUTSIDE_WORKSPACE]
    assert np.all(np.isnan(q[:3])) and np.all(np.isfinite(q[3]))
    with pytest.raises(ValueError, match="no ref"):
        nm.tool_ik(T[0], np.zeros(3))


# --- the Jacobian ----------------------------------------------------------------------------------


def _vee_rate(R_plus, R_minus, R, h):
    S = (R_plus - R_minus) / (2 * h) @ R.T
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2


def _independent_legs(nm, p):
    return np.array([np.linalg.norm(p + _platform_from_angles(p)[:3, :3] @ b - a) for a, b in zip(nm.a, nm.b)])


@pytest.mark.parametrize("which", ["wrist", "ac", "skew", "rigid"])
def test_jacobian_against_central_differences(nms, which):
    """Columns of the legs: d(T)/dp by central differences of tool_pose, times (dq/dp)^-1 with dq/dp
    by central differences of an independent leg model.  Step 1e-3 mm: truncation h^2/6 |f'''|
    (|P'''| ~ |t0 - p|/r^3 < 1e-6 /mm^2: 2e-13) and rounding u |P| / h = 2.3e-10 in each difference
    quotient (entries of order one), amplified through (dq/dp)^-1 (cond ~ 6, |J| ~ 8): about 2e-9
    relative to the largest entry (measured 1.5e-9); bound 2e-8.  Wrist columns: step 1e-5 rad,
    truncation h^2/6 * 500 mm = 1e-8 mm/rad, rounding u 2000 / 1e-5 = 2e-8 mm/rad (measured 2e-8);
    bound 2e-7 on entries ~ 500 mm/rad.  Angular velocity: rounding u / h, truncation h^2/6:
    measured 5e-11, bound 1e-9."""
    nm = nms[which]
    p, theta = _random_poses(nm, 25, seed=61)
    J = nm.tool_jacobian(p, theta)
    hp, ht = 1e-3, 1e-5
    for i in range(len(p)):
        th = theta[i] if nm.n else None

        def pose(pp, tt=th):
            return nm.tool_pose(pp, tt)

        T = pose(p[i])
        R = T[3:].reshape(3, 3)
        dT_dp = np.zeros((6, 3))
        dq_dp = np.zeros((3, 3))
        for k in range(3):
            dp = np.zeros(3)
            dp[k] = hp
            Tp, Tm = pose(p[i] + dp), pose(p[i] - dp)
            dT_dp[:3, k] = (Tp[:3] - Tm[:3]) / (2 * hp)
            dT_dp[3:, k] = _vee_rate(Tp[3:].reshape(3, 3), Tm[3:].reshape(3, 3), R, hp)
            dq_dp[:, k] = (_independent_legs(nm, p[i] + dp) - _independent_legs(nm, p[i] - dp)) / (2 * hp)
        legs = dT_dp @ np.linalg.inv(dq_dp)
        np.testing.assert_allclose(J[i][:3, :3], legs[:3], rtol=0, atol=2e-8 * np.max(np.abs(legs[:3])))

        np.testing.assert_allclose(J[i][3:, :3], legs[3:], rtol=0, atol=1e-9)
        for j in range(nm.n):
            dt = np.zeros(nm.n)
            dt[j] = ht
            Tp, Tm = pose(p[i], th + dt), pose(p[i], th - dt)
            np.testing.assert_allclose(J[i][:3, 3 + j], (Tp[:3] - Tm[:3]) / (2 * ht), rtol=0, atol=2e-7)
            np.testing.assert_allclose(
                J[i][3:, 3 + j], _vee_rate(Tp[3:].reshape(3, 3), Tm[3:].reshape(3, 3), R, ht), rtol=0, atol=1e-9
            )


def test_parallel_jacobian_matches_the_generated_kernels(nms, py_kernels):
    nm = nms["wrist"]
    p, _ = _random_poses(nm, 300, seed=71, spill=0.05)
    np.testing.assert_allclose(nm.jinv(p), py_kernels.jinv(p), rtol=0, atol=1e-13)
    J, singular = nm.jacobian_parallel(p)
    assert not singular.any()
    np.testing.assert_allclose(J, py_kernels.jacobian(p), rtol=0, atol=1e-11)


def test_jacobian_statuses(nms, monkeypatch):
    nm = nms["wrist"]
    p = np.array([[0.0, 0.0, 1200.0], [0.0, 0.0, 1700.0], [np.nan, 0.0, 1000.0]])
    th = np.zeros((3, 3))  # the wrist singularity leaves J defined
    J, st = nm.tool_jacobian(p, th, return_status=True)
    assert st.tolist() == [MM.OK, MM.OUTSIDE_WORKSPACE, MM.INVALID_INPUT]
    assert np.all(np.isfinite(J[:2])) and np.all(np.isnan(J[2]))
    assert np.linalg.matrix_rank(J[0]) == 5  # theta_2 = 0: one rank lost, the wrist's
    # a tolerance above the Hadamard bound makes every J^-1 singular: SINGULAR, NaN
    monkeypatch.setattr(MM.numpy_reference, "JINV_SINGULAR_TOL", 2.0)  # where NumpyMachine reads it
    J, st = nm.tool_jacobian(p[:2], th[:2], return_status=True)
    assert st.tolist() == [MM.SINGULAR, MM.SINGULAR] and np.all(np.isnan(J))


# --- tool_fk ------------------------------------------------------------------------------------


def test_tool_fk(nms, py_kernels):
    """tool_fk = dk_newton then tool_pose.  dk_newton meets |q - q(p)| <= 1e-9 mm, so |dp| <= |J| 1e-9
    (|J| < 10 over the workspace) and |dP| <= (1 + |t0 - p| |Omega|) |dp| < 1e-7 mm."""
    for which in ("wrist", "ac"):
        nm = nms[which]
        p, theta = _random_poses(nm, 200, seed=81)
        T = nm.tool_pose(p, theta)
        joints = nm.tool_ik(T, np.concatenate([nm.legs(p), theta], -1))
        T2, it, st = nm.tool_fk(joints, return_status=True)
        assert np.all(st == MM.OK) and np.all(it >= 1)
        e_pos, e_rot = _pose_error(nm, T, T2)
        assert e_pos < 1e-7 and e_rot < 1e-9, (e_pos, e_rot)
    nm = nms["wrist"]
    bad = np.array(
        [
            [100.0, 100.0, 100.0, 0.0, 0.0, 0.0],
            [1500.0, 1500.0, 1500.0, np.nan, 0.0, 0.0],
            [1500.0, 1500.0, 1500.0, 0.0, 3.0, 0.0],
        ]
    )
    T2, it, st = nm.tool_fk(bad, return_status=True)
    assert st.tolist() == [MM.NOT_CONVERGED, MM.INVALID_INPUT, MM.OUTSIDE_WORKSPACE]
    assert np.all(np.isnan(T2[:2])) and np.all(np.isfinite(T2[2]))


# --- the symbolic model and the mpmath reference -----------------------------------------------------


def test_symbolic_ik_is_straight_line_and_trig_free(refs):
    """The regular branches call atan2 only (one per wrist angle); the singular one also sin and
    cos of the kept angle; every step reads only inputs and earlier steps."""
    import sympy as sp

    for which in ("wrist", "ac", "skew"):
        m = refs[which].machine
        ik = m.inverse_kinematics
        for br in list(ik.branches) + [ik.singular]:
            known = set(ik.inputs) | ({br.free} if br.free is not None else set())
            funcs = set()
            for st in ik.program(br):
                assert st.expr.free_symbols <= known, (which, st.sym)
                known.add(st.sym)
                funcs |= {type(f).__name__ for f in st.expr.atoms(sp.Function)}
            for jt in br.joints:
                assert sp.sympify(jt).free_symbols <= known
            atan2 = sum(isinstance(jt, sp.atan2) for jt in br.joints)
            assert atan2 == (m.n if br.free is None else m.n - 1)
            # Piecewise: the guard of n1 (a two-way select); no other function call
            assert funcs <= {"Piecewise"} | ({"cos", "sin"} if br.free is not None else set()), funcs
        assert {c.name for c in ik.checks} >= {"finite", "det", "axis", "reach", "singular"}


def test_omega_and_jinv_of_the_symbolic_jacobian(refs):
    """Omega(p) (closed form) = vee(dR/dp_k R^T) (by definition), and MachineJacobian.jinv (the
    model's J_A^-1 T_A rewritten in p) = the reference's J^-1, at 40 digits."""
    import sympy as sp

    from derive.model import parallel as M

    ref = refs["wrist"]
    m = ref.machine
    f = sp.lambdify(list(M.P), [m.omega(), m.omega_from_rotation(), m.jacobian.jinv], modules="mpmath")
    with mpmath.workdps(40):
        for p in [(100.0, -200.0, 1200.0), (-700.0, 650.0, 300.0)]:
            a, b, ji = f(*[mpmath.mpf(c) for c in p])
            assert mpmath.mnorm(a - b, "inf") < mpmath.mpf(10) ** -35
            assert mpmath.mnorm(ji - ref.jinv(p), "inf") < mpmath.mpf(10) ** -35


@pytest.mark.parametrize("which", ["wrist", "ac", "skew"])
def test_closed_form_is_exact_in_mpmath(refs, nms, which):
    """At 40 digits, tool_pose(tool_ik(T)) = T on every branch (and on the singular branch at a
    singular T) to 1e-30: the derivation is exact, not merely accurate."""
    ref, nm = refs[which], nms[which]
    p, theta = _random_poses(nm, 6, seed=91)
    tiny = mpmath.mpf(10) ** -30 * 2000
    idx = range(12) if nm.n == 3 else (0, 1, 2, 5, 8, 11)

    def gap(T1, T2):
        return max(abs(T1[k] - T2[k]) for k in idx)

    for i in range(len(p)):
        T = ref.tool_pose(p[i], theta[i])  # a pose exact to 40 digits (a float T is not orthonormal)
        pm = ref.platform_position(T)
        assert max(abs(pm[k] - p[i][k]) for k in range(3)) < tiny
        for br in ref.tool_ik_branches(T):
            assert gap(ref.tool_pose(pm, br[3:]), T) < tiny
    if which != "skew":  # the skew wrist cannot align its last axis with the first
        T = ref.tool_pose(p[0], [0.4, 0.0, -0.9][: nm.n])
        for free in (0.4, -2.0):
            got = ref.tool_pose(ref.platform_position(T), ref.tool_ik_singular(T, free)[3:])
            assert gap(got, T) < tiny


@pytest.mark.parametrize("which", ["wrist", "ac", "skew", "rigid"])
def test_mpmath_reference_against_numpy_reference(refs, nms, which):
    """tool_pose, both tool_ik branches and tool_jacobian at the same float inputs: the numpy
    reference within 2^7 u of the 40-digit model (times L for lengths; times kappa = cond(J^-1)
    for the leg columns of the Jacobian, which invert J^-1)."""
    ref, nm = refs[which], nms[which]
    p, theta = _random_poses(nm, 20, seed=101, spill=0.05)
    L = _length_scale(nm)
    T = nm.tool_pose(p, theta)
    J = nm.tool_jacobian(p, theta)
    sol = nm.tool_ik_branches(T) if nm.n else None
    worst = {"pose": 0.0, "ik": 0.0, "jac": 0.0}
    for i in range(len(p)):
        th = theta[i] if nm.n else ()
        want = np.array([float(c) for c in ref.tool_pose(p[i], th)])
        worst["pose"] = max(worst["pose"], np.max(np.abs(T[i] - want) / np.r_[[L] * 3, [1.0] * 9]) / U)
        Jm, kappa = ref.tool_jacobian(p[i], th)
        Jm = np.array(Jm.tolist(), dtype=float)
        # per column, the size of what is summed: legs |G J|; wrist j: omega_j x (P - c_j) is formed
        # from |P - c_j| (it vanishes for an axis through the tool point, its rounding does not)
        _, _, _, centres = nm._chain(p[i], theta[i] if nm.n else np.zeros(0))
        scale = np.max(np.abs(Jm), axis=0)
        scale[3:] = np.maximum(scale[3:], [np.linalg.norm(T[i, :3] - c) for c in centres])
        err = np.abs(J[i] - Jm) / scale
        err[:, :3] /= float(kappa)
        worst["jac"] = max(worst["jac"], float(np.max(err)) / U)
        if nm.n:
            for k, br in enumerate(ref.tool_ik_branches(T[i])):
                b = np.array([float(c) for c in br])
                e = np.r_[np.abs(sol["q"][i] - b[:3]) / L, np.abs(geometry.wrap(sol["theta"][i, k] - b[3:]))]
                worst["ik"] = max(worst["ik"], float(np.max(e)) / U)
        else:  # the rigid tool: the legs of the one physical branch
            (b,) = [b for b in ref.tool_ik_branches(T[i]) if b["physical"]]
            q = nm.tool_ik(T[i])
            worst["ik"] = max(
                worst["ik"], float(np.max(np.abs(q - np.array([float(c) for c in b["joints"]])))) / (U * L)
            )

    print(f"\n{which}: numpy vs mpmath, in u: " + ", ".join(f"{k} {v:.2f}" for k, v in worst.items()))
    assert all(v <= GROWTH for v in worst.values()), worst


def test_mpmath_jacobian_against_mpmath_differences(refs):
    """The symbolic G (per unit p_dot) and wrist columns against central differences of the
    symbolic pose at 40 digits: step 1e-12, truncation h^2/6 |d^3 T| < 1e-22 (|d^3 T| < 500 mm),
    rounding 1e-40 * 2000 / h = 2e-25; 1e-20 leaves room and is 12 digits below the float checks."""
    ref = refs["skew"]
    with mpmath.workdps(40):
        p = [mpmath.mpf(c) for c in (150.0, -250.0, 1150.0)]
        th = [mpmath.mpf(c) for c in (0.3, -0.7, 1.9)]
        G, Wc = ref._G(*p, *th), ref._Wc(*p, *th)  # the lambdified MachineJacobian.platform, .wrist
        h = mpmath.mpf(10) ** -12
        T = ref.tool_pose(p, th)
        R = mpmath.matrix(3, 3)
        for a in range(3):
            for b in range(3):
                R[a, b] = T[3 + 3 * a + b]
        args = p + th
        for k in range(6):
            plus, minus = list(args), list(args)
            plus[k] += h
            minus[k] -= h
            Tp, Tm = ref.tool_pose(plus[:3], plus[3:]), ref.tool_pose(minus[:3], minus[3:])
            col = [G[a, k] if k < 3 else Wc[a, k - 3] for a in range(6)]
            dP = [(Tp[a] - Tm[a]) / (2 * h) for a in range(3)]
            dR = mpmath.matrix(3, 3)
            for a in range(3):
                for b in range(3):
                    dR[a, b] = (Tp[3 + 3 * a + b] - Tm[3 + 3 * a + b]) / (2 * h)
            S = dR * R.T
            om = [S[2, 1], S[0, 2], S[1, 0]]
            assert max(abs(dP[a] - col[a]) for a in range(3)) < mpmath.mpf(10) ** -20
            assert max(abs(om[a] - col[3 + a]) for a in range(3)) < mpmath.mpf(10) ** -20


def test_expanded_branch_is_an_expression_of_T(refs, nms):
    """InverseKinematics.expanded substitutes the steps: the A/C head's A angle as one expression
    of T0..T11, evaluated directly, equals the reference's branch."""
    import sympy as sp

    ref, nm = refs["ac"], nms["ac"]
    ik = ref.machine.inverse_kinematics
    branch = ik.branches[0]
    e = ik.expanded(branch.joints[4], branch)
    assert e.free_symbols <= set(ik.inputs)
    f = sp.lambdify(list(ik.inputs), e, modules="mpmath")
    T = nm.tool_pose(np.array([100.0, 200.0, 1200.0]), np.array([0.3, 0.5]))
    with mpmath.workdps(40):
        assert abs(f(*[mpmath.mpf(float(c)) for c in T]) - ref.tool_ik_branches(T)[0][4]) < mpmath.mpf(10) ** -35


def test_two_axis_wrist_ignores_the_rotation_about_the_tool_axis(nms):
    """n = 2 matches the tool point and z axis only: turning the target about its own z axis
    changes nothing; a rigid tool matches the point only: any finite rotation entries do."""
    nm = nms["ac"]
    p, theta = _random_poses(nm, 50, seed=111)
    T = nm.tool_pose(p, theta)
    phi = np.random.default_rng(5).uniform(-np.pi, np.pi, 50)
    c, s = np.cos(phi), np.sin(phi)
    Rz = np.zeros((50, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    Rt = T[:, 3:].reshape(-1, 3, 3) @ Rz
    T2 = np.concatenate([T[:, :3], Rt.reshape(-1, 9)], -1)
    np.testing.assert_allclose(nm.tool_ik(T2), nm.tool_ik(T), rtol=0, atol=1e-12)
    rig = nms["rigid"]
    T = rig.tool_pose(p)
    T2 = np.concatenate([T[:, :3], np.random.default_rng(6).normal(size=(50, 9))], -1)
    np.testing.assert_array_equal(rig.tool_ik(T2), rig.tool_ik(T))


def test_a_bare_geometry_is_not_a_machine(hp1):
    for cls in (MM.Machine, MM.NumpyMachine):
        with pytest.raises(ValueError, match="neither"):
            cls(hp1)


def _random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        -1,
    ).reshape(n, 3, 3)


@pytest.mark.parametrize("which", ["wrist", "ac", "skew", "limited"])
def test_any_target_either_round_trips_or_is_invalid(nms, which):
    """Random targets anywhere (positions in a 4 m box, uniformly random rotations), with random
    refs: whatever the status but INVALID_INPUT, the joints reproduce T; OK exactly when p is in
    the box and every angle within its limits; INVALID_INPUT only where no solution exists."""
    nm = nms[which]
    rng = np.random.default_rng(121)
    n = 4000
    T = np.concatenate([rng.uniform(-2000.0, 2000.0, (n, 3)), _random_rotations(rng, n).reshape(n, 9)], -1)
    ref = np.concatenate([np.zeros((n, 3)), rng.uniform(-7.0, 7.0, (n, nm.n))], -1)
    j, st = nm.tool_ik(T, ref, return_status=True)
    counts = np.bincount(st, minlength=5)
    good = st != MM.INVALID_INPUT
    assert np.all(np.isnan(j[~good])) and np.all(np.isfinite(j[good]))
    sol = nm.tool_ik_branches(T)
    p = sol["p"][good]
    T2, st_pose = nm.tool_pose(p, j[good, 3:], return_status=True)
    e_pos, e_rot = _pose_error(nm, T[good], T2, axis_only=nm.n == 2)
    L = 2000.0 * math.sqrt(3) + _length_scale(nm)
    assert e_pos <= GROWTH * U * L and e_rot <= GROWTH * U, (e_pos / (U * L), e_rot / U)
    np.testing.assert_array_equal(st[good] == MM.OK, st_pose == MM.OK)
    np.testing.assert_allclose(j[good, :3], nm.legs(p), rtol=1e-13)
    # INVALID_INPUT: |W| <= max(h, 0) or, for the skew wrist, the orientation out of reach
    W = T[:, :3] - (
        np.einsum("nij,j->ni", T[:, 3:].reshape(-1, 3, 3), nm.d) if nm.n == 3 else nm.ell * T[:, [5, 8, 11]]
    )
    unreachable_centre = np.linalg.norm(W, axis=-1) <= max(nm.h, 0.0)
    if which == "skew":
        # u = w_3 = e_x is orthogonal to w_2 = (0, 1, 1)/sqrt(2), so z = Rot_2 u stays orthogonal to
        # w_2, and w_1 . z = w_1 . v can reach at most sqrt(1 - (w_1 . w_2)^2) = sqrt(1/2) in size
        reach = np.abs(sol["v"] @ nm.w[0]) <= math.sqrt(0.5)
        assert counts[MM.INVALID_INPUT] > 0.1 * n
        np.testing.assert_array_equal(~good, unreachable_centre | ~reach)
    else:
        np.testing.assert_array_equal(~good, unreachable_centre)

    print(f"\n{which}: statuses of random targets {dict(zip((s.name for s in Status), counts.tolist()))}")


def test_singularity_measure_of_the_orthogonal_wrists(nms):
    """For z-y-z and C-then-A, s = |w_1 x v| / |v| is |sin theta_2|, which is also |det| of the
    wrist's angular Jacobian [omega_1 omega_2 omega_3] (n = 3)."""
    for which in ("wrist", "ac"):
        nm = nms[which]
        p, theta = _random_poses(nm, 300, seed=131)
        sol = nm.tool_ik_branches(nm.tool_pose(p, theta))
        np.testing.assert_allclose(sol["s"], np.abs(np.sin(theta[:, 1])), rtol=0, atol=1e-14)
        if nm.n == 3:
            J = nm.tool_jacobian(p, theta)
            np.testing.assert_allclose(np.abs(np.linalg.det(J[:, 3:, 3:])), sol["s"], rtol=0, atol=1e-14)


def test_wrist_singularity_in_the_joints(refs, nms):
    """Machine.wrist_singularity: sin^2 theta_2 for the shipped orthogonal wrists (symbolically), and
    for the skew wrist the tool_ik measure s^2 at the pose's own joints."""
    import sympy as sp

    t2 = MM.THETA[1]
    for which in ("wrist", "ac"):
        assert sp.simplify(refs[which].machine.wrist_singularity() - sp.sin(t2) ** 2) == 0
    m, nm = refs["skew"].machine, nms["skew"]
    f = sp.lambdify([t2], m.wrist_singularity())
    p, theta = _random_poses(nm, 50, seed=141)
    sol = nm.tool_ik_branches(nm.tool_pose(p, theta))
    np.testing.assert_allclose(sol["s"] ** 2, f(theta[:, 1]), rtol=0, atol=1e-14)
    with pytest.raises(ValueError):
        refs["rigid"].machine.wrist_singularity()
