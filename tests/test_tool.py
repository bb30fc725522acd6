"""The whole machine's generated kernels (tool_pose, tool_ik, tool_jacobian, tool_fk) for the two
shipped wrist geometries, a wrist with narrow limits and a rigid tool: each geometry regenerated
once per session into a temporary folder, its C compiled in double and float, its Python imported.

Tolerances are in units of u (2^-53 double, 2^-24 float) and of the error growth 2^7 of
derive.verification: a pose or a round trip is a straight-line program of a few hundred
operations on lengths up to L = r_max + |h| + |t0 - c| (about 1950 mm), so a position is held to
2^7 u L and a rotation entry to 2^7 u, in either precision.  Against finite differences the
bound is that of the differences themselves (see test_tool_jacobian_matches_finite_differences).
Runs with 200 points; `pytest -m thorough` repeats the checks with 2000.
"""

import math
import re
import subprocess
import tomllib

import numpy as np
import pytest

from derive import runtime, verification
from derive.conventions.status import Status
from derive.machine import represent
from tests.conftest import ROOT, TOOL_GEOMETRIES
from tests.conftest import machine_poses as _poses
from tests.test_machine import _platform_from_angles, _twist_exp

OK, OUTSIDE, SINGULAR, INVALID, NOT_CONVERGED = (int(s) for s in Status)
U = {"double": 2.0**-53, "float": 2.0**-24}
GROWTH = 2.0**7
SENTINEL = 12345.0
GEOMETRIES = TOOL_GEOMETRIES
WRISTS = ("wrist", "ac", "limited")
RUNNERS = ("python", "c double", "c float")


def _length(nm):
    return nm.geo.r_range[1] + abs(nm.h or 0.0) + float(np.max(np.abs(nm.t0 - (nm.c if nm.n else 0.0))))


def _call(b, runner: str, fn: str, *args):
    """(outputs, status) of one kernel over rows of arguments, as arrays: the Python twin
    vectorised, the C one call per row (an argument None passes NULL / None)."""
    if runner == "python":
        res = getattr(b.py, fn)(*args, return_status=True)
        return res[0], np.asarray(res[-1])
    lib = b.c[runner.split()[1]]
    k = b.kernels[fn]
    n = len(args[0])
    rows = [
        lib.call(fn, {a.name: (None if v is None else v[i]) for a, v in zip(k.inputs, args)}, sentinel=SENTINEL)
        for i in range(n)
    ]
    outs = np.array([r[1][0] for r in rows])
    shape = k.outputs[0].shape
    return outs.reshape((n,) + shape), np.array([r[0] for r in rows])


def _cast(runner, *arrays):
    t = np.float32 if runner == "c float" else np.float64
    return [None if a is None else np.asarray(a).astype(t).astype(np.float64) for a in arrays]


def _u(runner):
    return U["float" if runner == "c float" else "double"]


def _pose_error(nm, T1, T2):
    rot = [5, 8, 11] if nm.n == 2 else list(range(3, 12))
    return float(np.max(np.abs(T1[..., :3] - T2[..., :3]))), float(np.max(np.abs(T1[..., rot] - T2[..., rot])))


# --- against the model in mpmath -------------------------------------------------------------------


def _mpmath_check(b, n, seed):
    ks = [k for k in b.gen.kernels if k.name.startswith("tool_")]
    res = verification.verify(b.folder, b.gen.derivation, ks, n=n, seed=seed, languages=("c", "python", "casadi"))
    report = verification.main_report(res)
    print("\n" + report)
    assert {(r.function, r.language, r.precision) for r in res} >= {
        (k.name, lang, prec) for k in ks for lang, prec in (("c", "double"), ("c", "float"), ("python", "double"))
    }
    assert all(r.passed for r in res), report
    # the points left unjudged (within rounding of one of tool_ik's choices) are few
    assert all(r.undecided <= max(3, n // 100) for r in res), report


@pytest.mark.parametrize(
    "key", [k if k in ("wrist", "rigid") else pytest.param(k, marks=pytest.mark.thorough) for k in GEOMETRIES]
)
def test_tool_kernels_match_mpmath(tool_built, key):
    """200 points per geometry; the A/C head and the narrow-limits wrist in the thorough tier, where
    every geometry also gets 2000."""
    _mpmath_check(tool_built[key], 200, 31)


@pytest.mark.thorough
@pytest.mark.parametrize("key", list(GEOMETRIES))
def test_tool_kernels_match_mpmath_thoroughly(tool_built, key):
    _mpmath_check(tool_built[key], 2000, 32)


# --- tool_pose: the product of exponentials ----------------------------------------------------------


@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("key", list(GEOMETRIES))
def test_tool_pose_is_the_product_of_exponentials(tool_built, key, runner):
    """From the raw TOML numbers: T_3(p) exp([xi_1] theta_1) ... exp([xi_n] theta_n) T_tool0, the
    exponentials by a Taylor series (independent of the kernels' Rodrigues form)."""
    b = tool_built[key]
    raw = tomllib.loads(GEOMETRIES[key].read_text())
    axes = raw.get("wrist", {}).get("axes", [])
    T0 = np.eye(4)
    T0[:3, 3] = raw["tool"]["position"]
    T0[:3, :3] = raw["tool"].get("rotation", np.eye(3))
    p, theta = _poses(b.nm, 200, 3)
    p, theta = _cast(runner, p, theta)
    T, st = _call(b, runner, "tool_pose", p, *([theta] if b.nm.n else []))
    assert np.all(st == OK)
    L, u = _length(b.nm), _u(runner)
    worst_p = worst_r = 0.0
    for i in range(len(p)):
        A = _platform_from_angles(p[i])
        for j, ax in enumerate(axes):
            A = A @ _twist_exp(ax["direction"], np.array(ax["point"], float), theta[i, j])
        A = A @ T0
        worst_p = max(worst_p, float(np.max(np.abs(T[i, :3] - A[:3, 3]))))
        worst_r = max(worst_r, float(np.max(np.abs(T[i, 3:].reshape(3, 3) - A[:3, :3]))))
    assert worst_p <= GROWTH * u * L and worst_r <= GROWTH * u, (worst_p / (u * L), worst_r / u)


# --- tool_ik: the round trip on every branch ---------------------------------------------------------


def _branch_round_trip(b, runner, n, seed):
    nm = b.nm
    p, theta = _poses(nm, n, seed)
    T = nm.tool_pose(p, theta)
    T, p = _cast(runner, T, p)
    branches = nm.tool_ik_branches(T)["theta"]  # (n, 2, nw), principal angles
    legs = nm.legs(p)
    L, u = _length(nm), _u(runner)
    for k in range(2):
        ref = np.concatenate([legs, branches[:, k]], -1)
        joints, st = _call(b, runner, "tool_ik", T, ref)
        assert np.all((st == OK) | (st == OUTSIDE)), np.bincount(st)
        got = joints[:, 3:]
        # the branch asked for, modulo 2 pi, unless only the other fits the limits (limited_wrist)
        fits = [represent(branches[:, j], branches[:, k], nm.limits)[1] for j in range(2)]
        want = np.where(fits[k] | ~fits[1 - k], k, 1 - k)
        assert np.any(want == k)
        d = [np.max(np.abs(np.angle(np.exp(1j * (got - branches[:, j])))), -1) for j in range(2)]
        own, other = np.where(want == k, d[k], d[1 - k]), np.where(want == k, d[1 - k], d[k])
        assert np.all(own < other), np.flatnonzero(own >= other)
        Tb, _ = _call(b, runner, "tool_pose", p, got)
        dP, dR = _pose_error(nm, Tb, T)
        assert dP <= GROWTH * u * L and dR <= GROWTH * u, (k, dP / (u * L), dR / u)
        q, _ = _call(b, runner, "ik_p", p)
        assert np.max(np.abs(joints[:, :3] - q)) <= GROWTH * u * L


@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("key", WRISTS)
def test_tool_ik_round_trips_on_every_branch(tool_built, key, runner):
    _branch_round_trip(tool_built[key], runner, 200, 5)


@pytest.mark.thorough
@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("key", WRISTS)
def test_tool_ik_round_trips_on_every_branch_thoroughly(tool_built, key, runner):
    _branch_round_trip(tool_built[key], runner, 2000, 6)


@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("key", ("wrist", "ac"))
def test_null_ref_gives_theta2_nonnegative(tool_built, key, runner):
    """Without ref the branch whose theta_2 >= 0 (the shipped wrists are orthogonal: the branches
    have opposite theta_2), as the numpy reference, and the pose is reproduced."""
    b = tool_built[key]
    p, theta = _poses(b.nm, 200, 7)
    T = b.nm.tool_pose(p, theta)
    T, p = _cast(runner, T, p)
    joints, st = _call(b, runner, "tool_ik", T, None)
    assert np.all(st == OK) and np.all(joints[:, 4] >= 0)
    want = b.nm.tool_ik(T)
    assert np.max(np.abs(joints - want)) <= GROWTH * _u(runner) * _length(b.nm) * 10
    Tb, _ = _call(b, runner, "tool_pose", p, joints[:, 3:])
    dP, dR = _pose_error(b.nm, Tb, T)
    assert dP <= GROWTH * _u(runner) * _length(b.nm) and dR <= GROWTH * _u(runner)


@pytest.mark.parametrize("runner", RUNNERS)
def test_nearest_ref_modulo_two_pi(tool_built, runner):
    """A ref a whole turn away gives theta_1 a whole turn away: ref + wrap(theta_1 - ref), kept
    because the A/C head's C axis has two turns of travel ([-360, 360] deg)."""
    b = tool_built["ac"]
    p, theta = _poses(b.nm, 50, 8)
    theta[:, 0] = np.random.default_rng(8).uniform(-3.0, 3.0, 50)
    theta[:, 1] = np.clip(theta[:, 1], 0.2, 1.5)  # away from the singularity
    T = b.nm.tool_pose(p, theta)
    turn = np.where(theta[:, 0] < 0, 2 * np.pi, -2 * np.pi)
    ref = np.concatenate([b.nm.legs(p), np.stack([theta[:, 0] + turn + 0.01, theta[:, 1] - 0.01], -1)], -1)
    joints, st = _call(b, runner, "tool_ik", *_cast(runner, T, ref))
    assert np.all(st == OK)
    tol = 1e-4 if runner == "c float" else 1e-12
    np.testing.assert_allclose(joints[:, 3], theta[:, 0] + turn, atol=tol)
    np.testing.assert_allclose(joints[:, 4], theta[:, 1], atol=tol)


# --- tool_jacobian: against the derivative of the pose ---------------------------------------------


def _vee(S):
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2


@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("key", WRISTS)
def test_tool_jacobian_matches_finite_differences(tool_built, key, runner):
    """Column j of [v; omega] is (dP/dz_j, vee(dR/dz_j R^T)), by central differences of the Python
    tool_pose (double) with h = 1e-3 mm in p and 1e-6 rad in theta; the leg columns are (dT/dp) J,
    J the generated jacobian.  The differences carry truncation h^2 |T'''| / 6 < 1e-9 and rounding
    u |T| / h < 1e-9 relative to each block's size; the kernel its own 2^7 u kappa (kappa =
    cond_inf(J^-1) < 40 here), which in float is 2^7 2^-24 40 = 3e-4.  Bound: 1e-7 in double,
    2^7 u kappa + 1e-7 in float, per block relative to its size."""
    b = tool_built[key]
    p, theta = _poses(b.nm, 100, 9)
    p, theta = _cast(runner, p, theta)
    J, st = _call(b, runner, "tool_jacobian", p, theta)
    assert np.all(st == OK)
    Jpar = b.py.jacobian(p)
    Ji = b.py.jinv(p)
    kappa = np.linalg.norm(Ji, np.inf, axis=(-2, -1)) * np.linalg.norm(Jpar, np.inf, axis=(-2, -1))
    worst = 0.0
    for i in range(len(p)):
        cols = []
        for k in range(3 + b.nm.n):
            dp, dth = np.zeros(3), np.zeros(b.nm.n)
            h = 1e-3 if k < 3 else 1e-6
            (dp if k < 3 else dth)[k if k < 3 else k - 3] = h
            Tp, Tm = b.py.tool_pose(p[i] + dp, theta[i] + dth), b.py.tool_pose(p[i] - dp, theta[i] - dth)
            R = b.py.tool_pose(p[i], theta[i])[3:].reshape(3, 3)
            cols.append(
                np.concatenate([(Tp[:3] - Tm[:3]) / (2 * h), _vee((Tp[3:] - Tm[3:]).reshape(3, 3) / (2 * h) @ R.T)])
            )
        fd = np.stack(cols, -1)
        fd = np.concatenate([fd[:, :3] @ Jpar[i], fd[:, 3:]], -1)
        bound = 1e-7 + (GROWTH * _u(runner) * kappa[i] if runner == "c float" else 0.0)
        for rows in (slice(0, 3), slice(3, 6)):
            for cs in (slice(0, 3), slice(3, None)):
                size = float(np.max(np.abs(J[i][rows, cs])))
                err = float(np.max(np.abs(J[i][rows, cs] - fd[rows, cs]))) / size
                worst = max(worst, err / bound)
    assert worst <= 1.0, worst


# --- statuses: the wrist singularity, the limits, invalid input ----------------------------------------


@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("key", ("wrist", "ac"))
def test_wrist_singularity_is_singular_with_outputs_written(tool_built, key, runner):
    """theta_2 = 0 lines the first axis up with the last (z-y-z) or with the spindle (A/C): SINGULAR,
    theta_1 kept from ref exactly (0 without ref), the pose reproduced."""
    b = tool_built[key]
    p, theta = _poses(b.nm, 30, 10)
    theta[:, 1] = 0.0
    T = b.nm.tool_pose(p, theta)
    ref = np.concatenate([b.nm.legs(p), theta + 0.3], -1)
    T, ref, pc = _cast(runner, T, ref, p)
    for r, want in ((ref, ref[:, 3]), (None, np.zeros(len(p)))):
        joints, st = _call(b, runner, "tool_ik", T, r)
        assert np.all(st == SINGULAR)
        assert not np.any(joints == SENTINEL) and np.all(np.isfinite(joints))  # written
        np.testing.assert_array_equal(joints[:, 3], want)
        Tb, _ = _call(b, runner, "tool_pose", pc, joints[:, 3:])
        dP, dR = _pose_error(b.nm, Tb, T)
        assert dP <= GROWTH * _u(runner) * _length(b.nm) and dR <= GROWTH * _u(runner)


@pytest.mark.parametrize("runner", RUNNERS)
def test_near_the_singularity_the_pose_is_still_reproduced(tool_built, runner):
    """Just outside the singular band (|sin theta_2| = 1e-8 in double, 1e-4 in float) theta_1 and
    theta_3 are ill-conditioned (1/s), but theta_3 is computed from the theta_1 obtained: T is
    reproduced to rounding, status OK."""
    b = tool_built["wrist"]
    p, theta = _poses(b.nm, 30, 11)
    theta[:, 1] = 1e-4 if runner == "c float" else 1e-8
    T = b.nm.tool_pose(p, theta)
    T, pc = _cast(runner, T, p)
    joints, st = _call(b, runner, "tool_ik", T, None)
    assert np.all(st == OK)
    Tb, _ = _call(b, runner, "tool_pose", pc, joints[:, 3:])
    dP, dR = _pose_error(b.nm, Tb, T)
    assert dP <= GROWTH * _u(runner) * _length(b.nm) and dR <= GROWTH * _u(runner)


@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("key,angle", [("wrist", 115.0), ("ac", 105.0)])
def test_no_branch_in_the_limits_is_outside_with_outputs_written(tool_built, runner, key, angle):
    """theta_2 beyond its limit (110 deg z-y-z, 100 deg A): the other branch has -theta_2, beyond the
    other limit: OUTSIDE_WORKSPACE, the joints written and reproducing T."""
    b = tool_built[key]
    p, theta = _poses(b.nm, 20, 12)
    theta[:, 1] = math.radians(angle)
    T = b.nm.tool_pose(p, theta)
    T, pc = _cast(runner, T, p)
    for ref in (None, np.concatenate([b.nm.legs(p), theta], -1)):
        joints, st = _call(b, runner, "tool_ik", T, ref)
        assert np.all(st == OUTSIDE)
        Tb, _ = _call(b, runner, "tool_pose", pc, joints[:, 3:])
        dP, dR = _pose_error(b.nm, Tb, T)
        assert dP <= GROWTH * _u(runner) * _length(b.nm) and dR <= GROWTH * _u(runner)


@pytest.mark.parametrize("runner", RUNNERS)
def test_limits_choose_the_branch_that_fits(tool_built, runner):
    """limited_wrist: theta_1 in [-90, 90], theta_2 in [-30, 100] deg.  With theta = (40, 60, 10) deg
    the other branch (-140, -60, -170) leaves both limits: it is not returned even when ref sits on
    it, and the status is OK."""
    b = tool_built["limited"]
    p, _ = _poses(b.nm, 20, 13)
    theta = np.tile(np.radians([40.0, 60.0, 10.0]), (20, 1))
    T = b.nm.tool_pose(p, theta)
    other = np.radians([-140.0, -60.0, -170.0])
    ref = np.concatenate([b.nm.legs(p), np.tile(other, (20, 1))], -1)
    joints, st = _call(b, runner, "tool_ik", *_cast(runner, T, ref))
    assert np.all(st == OK)
    np.testing.assert_allclose(joints[:, 3:], theta, atol=1e3 * _u(runner) * 10)


@pytest.mark.parametrize("runner", RUNNERS)
def test_angle_shifted_into_its_limits(tool_built, runner):
    """limited_wrist, theta_3 in [-180, 180] deg: a ref 3 turns away is followed (ref + wrap), then
    shifted back by whole turns into the limits."""
    b = tool_built["limited"]
    p, _ = _poses(b.nm, 10, 14)
    theta = np.tile(np.radians([20.0, 50.0, 170.0]), (10, 1))
    T = b.nm.tool_pose(p, theta)
    ref = np.concatenate([b.nm.legs(p), theta + [0.0, 0.0, 6 * np.pi]], -1)
    joints, st = _call(b, runner, "tool_ik", *_cast(runner, T, ref))
    assert np.all(st == OK)
    np.testing.assert_allclose(joints[:, 5], theta[:, 2], atol=1e-4 if runner == "c float" else 1e-12)


@pytest.mark.parametrize("runner", RUNNERS)
def test_tool_pose_and_jacobian_outside(tool_built, runner):
    """An angle beyond its limit or p beyond the box: OUTSIDE_WORKSPACE, outputs computed."""
    b = tool_built["wrist"]
    p = np.array([[0.0, 0.0, 1200.0], [0.0, 0.0, 1700.0]])
    theta = np.array([[0.1, 2.0, 0.3], [0.1, 0.2, 0.3]])  # 2.0 rad > 110 deg
    for fn in ("tool_pose", "tool_jacobian"):
        out, st = _call(b, runner, fn, p, theta)
        assert np.all(st == OUTSIDE) and np.all(np.isfinite(out)), fn


def _invalid_targets(b):
    """Targets tool_ik must refuse: not orthonormal, a reflection, the wrist centre on the y axis,
    |W| <= h (for the wrists: W = P - d R e_z with d the wrist centre's distance to the tool)."""
    nm = b.nm
    d = float(np.linalg.norm(nm.t0 - nm.c))
    eye = np.eye(3).ravel()
    good = np.concatenate([[0.0, 0.0, 1200.0 + d], eye])
    scaled = good.copy()
    scaled[3:] *= 1.01
    reflected = good.copy()
    reflected[3:] = np.diag([1.0, 1.0, -1.0]).ravel()
    on_axis = np.concatenate([[0.0, 800.0, d], eye])
    inside = np.concatenate([[0.0, 0.0, d + 0.5 * nm.h], eye])
    return {"not orthonormal": scaled, "a reflection": reflected, "W on the y axis": on_axis, "|W| <= h": inside}


@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("key", WRISTS)
def test_invalid_targets_leave_outputs_untouched(tool_built, key, runner):
    b = tool_built[key]
    for what, T in _invalid_targets(b).items():
        joints, st = _call(b, runner, "tool_ik", T[None], None)
        assert st[0] == INVALID, what
        untouched = np.isnan(joints) if runner == "python" else joints == SENTINEL
        assert np.all(untouched), what


@pytest.mark.parametrize("precision", ("double", "float"))
@pytest.mark.parametrize("key", list(GEOMETRIES))
def test_non_finite_input_is_invalid(tool_built, key, precision):
    """NaN or +-inf in any entry of any input of every tool kernel (T, ref, p, theta): INVALID_INPUT,
    outputs untouched (tool_ik included: it writes only on SINGULAR)."""
    b = tool_built[key]
    inputs = verification.random_inputs(b.geo, 3, seed=11, spill=0.0)
    ik_q = b.py.ik_p(inputs["p"])
    if "ref_none" in inputs:
        inputs["ref_none"][:] = False  # ref given (NULL is not an entry to poison)
    for name, k in b.kernels.items():
        if not name.startswith("tool_"):
            continue
        good = verification.kernel_inputs(k, inputs, 1, ik_q)
        status, _ = b.c[precision].call(name, good)
        assert status in (OK, OUTSIDE), name
        for a in k.inputs:
            for j in range(a.size):
                for bad in (np.nan, np.inf, -np.inf):
                    args = {n: np.array(v, dtype=np.float64, copy=True) for n, v in good.items()}
                    args[a.name].reshape(-1)[j] = bad
                    status, outs = b.c[precision].call(name, args, sentinel=SENTINEL)
                    assert status == INVALID and all(np.all(o == SENTINEL) for o in outs), (name, a.name, j, bad)


@pytest.mark.parametrize("key", WRISTS)
def test_python_nan_and_statuses_like_c(tool_built, key):
    """The Python twins return the C's statuses, NaN where the C leaves the outputs untouched, and
    values (tool_ik on SINGULAR too)."""
    b = tool_built[key]
    bad = _invalid_targets(b)
    p, theta = _poses(b.nm, 4, 15)
    theta[1, 1] = 0.0
    T = np.concatenate([b.nm.tool_pose(p, theta), np.array(list(bad.values()))])
    T[0, 2] = np.nan
    joints, st = b.py.tool_ik(T, return_status=True)
    want = [INVALID, SINGULAR, OK, OK] + [INVALID] * len(bad)
    assert st.tolist() == want
    assert np.all(np.isnan(joints[st == INVALID])) and np.all(np.isfinite(joints[st != INVALID]))


def test_singular_tolerance_override(tool_built, tmp_path):
    """-DTRICEPT_SINGULAR_TOL=2.0 (above every sine and the Hadamard bound): tool_jacobian returns
    SINGULAR with J untouched; tool_ik returns SINGULAR with its joints written."""
    b = tool_built["wrist"]
    lib = tmp_path / "libsing.so"
    subprocess.run(
        [
            "gcc",
            *runtime.STRICT_FLAGS,
            "-O2",
            "-fPIC",
            "-shared",
            "-DTRICEPT_SINGULAR_TOL=2.0",
            "-o",
            str(lib),
            str(b.folder / "c" / "tricept.c"),
            "-lm",
        ],
        check=True,
    )
    ck = runtime.CLibrary(lib, b.name, b.gen.kernels, "double")
    p, theta = _poses(b.nm, 5, 16)
    T = b.nm.tool_pose(p, theta)
    for i in range(5):
        st, (J,) = ck.call("tool_jacobian", {"p": p[i], "theta": theta[i]}, sentinel=SENTINEL)
        assert st == SINGULAR and np.all(J == SENTINEL)
        st, (joints,) = ck.call("tool_ik", {"T": T[i], "ref": None}, sentinel=SENTINEL)
        assert st == SINGULAR and np.all(np.isfinite(joints)) and joints[3] == 0.0


# --- C against Python, tool_fk ---------------------------------------------------------------------


@pytest.mark.parametrize("key", list(GEOMETRIES))
def test_c_and_python_agree(tool_built, key):
    """Same statuses, values within a few rounding errors, over poses inside and outside the box."""
    b = tool_built[key]
    nm = b.nm
    p, theta = _poses(nm, 100, 17, spill=0.1)
    args = [p] + ([theta] if nm.n else [])
    T, _ = _call(b, "python", "tool_pose", *args)
    calls = {"tool_pose": args, "tool_ik": [T] + ([np.concatenate([nm.legs(p), theta], -1)] if nm.n else [])}
    if nm.n:
        calls["tool_jacobian"] = args
    for fn, a in calls.items():
        py, st_py = _call(b, "python", fn, *a)
        c, st_c = _call(b, "c double", fn, *a)
        assert np.array_equal(st_py, st_c), fn
        np.testing.assert_allclose(c, py, rtol=1e-12, atol=1e-9, err_msg=fn)


@pytest.mark.parametrize("runner", ("python", "c double", "c float"))
@pytest.mark.parametrize("key", WRISTS)
def test_tool_fk_inverts_tool_ik(tool_built, key, runner):
    """tool_fk = dk_newton then tool_pose: from tool_ik's joints back to T, to what dk_newton's tol
    allows (|dP| <= ||J_legs|| tol, tol = 1e-9 mm double, 1e-3 mm float), plus rounding."""
    b = tool_built[key]
    p, theta = _poses(b.nm, 40, 18)
    T = b.nm.tool_pose(p, theta)
    joints = b.nm.tool_ik(T)
    tol = 1e-3 if runner == "c float" else 1e-9
    if runner == "python":
        Tf, it, st = b.py.tool_fk(joints, return_status=True)
    else:
        res = [b.c[runner.split()[1]].tool_fk(j) for j in joints]
        Tf = np.array([t for _, t, _ in res])
        st = np.array([s for s, _, _ in res])
    assert np.all(st == OK)
    Jt = b.nm.tool_jacobian(p, theta)
    lever = float(np.max(np.sum(np.abs(Jt[:, :, :3]), -1)))
    dP, dR = _pose_error(b.nm, Tf, T)
    slack = lever * (tol + GROWTH * _u(runner) * 2000.0)
    assert dP <= slack + GROWTH * _u(runner) * _length(b.nm) and dR <= slack + GROWTH * _u(runner)


def test_tool_fk_statuses(tool_built):
    b = tool_built["wrist"]
    c = b.c["double"]
    p, theta = _poses(b.nm, 1, 19)
    joints = b.nm.tool_ik(b.nm.tool_pose(p, theta))[0]
    bad_theta = joints.copy()
    bad_theta[4] = np.nan
    st, T, _ = c.tool_fk(bad_theta)
    assert st == INVALID and T is None
    far = joints.copy()
    far[1] = far[0] + 5000.0  # no pose has these legs
    st, T, _ = c.tool_fk(far)
    assert st == NOT_CONVERGED and T is None
    outside = joints.copy()
    outside[4] = math.radians(150.0)  # theta_2 beyond 110 deg: the pose is computed
    st, T, _ = c.tool_fk(outside)
    assert st == OUTSIDE and T is not None
    Tp, _, stp = b.py.tool_fk(np.array([bad_theta, far, outside]), return_status=True)
    assert stp.tolist() == [INVALID, NOT_CONVERGED, OUTSIDE] and np.all(np.isnan(Tp[:2]))


# --- the rigid tool ---------------------------------------------------------------------------------


@pytest.mark.parametrize("runner", RUNNERS)
def test_rigid_tool_pose_and_ik(tool_built, runner):
    """[tool] without [wrist]: tool_pose(p) = (p + R t0, R R0); tool_ik(T) gives the legs of the
    platform pose that puts the tool point at T's position (the orientation is the platform's)."""
    b = tool_built["rigid"]
    nm = b.nm
    p, _ = _poses(nm, 200, 20)
    (pc,) = _cast(runner, p)
    T, st = _call(b, runner, "tool_pose", pc)
    assert np.all(st == OK)
    R = np.array([b.py.rotation(b.py.x_of_p(q)) for q in pc])
    u, L = _u(runner), _length(nm)
    assert np.max(np.abs(T[:, :3] - (pc + R @ nm.t0))) <= GROWTH * u * L
    assert np.max(np.abs(T[:, 3:].reshape(-1, 3, 3) - R @ nm.R0)) <= GROWTH * u
    Tq = T.copy()
    Tq[:, 3:] = 0.0  # the rotation is ignored (but must be finite)
    q, st = _call(b, runner, "tool_ik", *_cast(runner, Tq))
    assert np.all(st == OK)
    assert np.max(np.abs(q - nm.legs(pc))) <= GROWTH * u * L * 10


def test_rigid_tool_statuses(tool_built):
    b = tool_built["rigid"]
    eye = np.eye(3).ravel()
    for T, want in (
        (np.concatenate([[0.0, 0.0, 0.0], eye]), INVALID),  # out of reach
        (np.concatenate([[0.0, 900.0, 0.0], eye]), INVALID),  # on the y axis
        (np.concatenate([[0.0, 0.0, 2500.0], eye]), OUTSIDE),
    ):  # r > r_max
        for runner in RUNNERS:
            q, st = _call(b, runner, "tool_ik", T[None])
            assert st[0] == want, (runner, T[:3])


# --- the generated files ----------------------------------------------------------------------------


def test_header_declares_the_contract(tool_built):
    for key in WRISTS:
        h = (tool_built[key].folder / "c" / f"{tool_built[key].name}.h").read_text()
        n, N = tool_built[key].nm.n, tool_built[key].nm.N
        P = tool_built[key].name
        M = P.upper()
        assert f"#define {M}_WRIST_AXES {n}\n" in h and f"#define {M}_JOINTS {N}\n" in h
        for decl in (
            f"{P}_status {P}_tool_pose(const {P}_real p[3], const {P}_real theta[{M}_WRIST_AXES], {P}_real T[12]);",
            f"{P}_status {P}_tool_ik(const {P}_real T[12], const {P}_real ref[{M}_JOINTS], "
            f"{P}_real joints[{M}_JOINTS]);",
            f"{P}_status {P}_tool_jacobian(const {P}_real p[3], const {P}_real theta[{M}_WRIST_AXES], "
            f"{P}_real J[6 * {M}_JOINTS]);",
        ):
            assert decl in h, decl
        assert re.search(
            rf"{P}_status {P}_tool_fk\(const {P}_real joints\[{M}_JOINTS\], const {P}_real p_seed\[3\],"
            rf"\s+{P}_real T\[12\], int \*iterations\);",
            h,
        )
        assert "tool_ik (the one function that writes" in h
    h = (tool_built["rigid"].folder / "c" / "rigid.h").read_text()
    assert "rigid_status rigid_tool_pose(const rigid_real p[3], rigid_real T[12]);" in h
    assert "rigid_status rigid_tool_ik(const rigid_real T[12], rigid_real joints[3]);" in h
    assert "WRIST_AXES" not in h and "tool_jacobian" not in h and "tool_fk" not in h
    default = (ROOT / "generated" / "c" / "tricept.h").read_text()
    assert "tool_" not in default and "WRIST_AXES" not in default


@pytest.mark.parametrize("flags", [["-O0"], ["-O3"], ["-Os", "-DTRICEPT_USE_FLOAT"], ["-O2", "-DTRICEPT_USE_FLOAT"]])
@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_wrist_c_builds_warning_free(tool_built, tmp_path, flags, cc):
    subprocess.run(
        [
            cc,
            *runtime.STRICT_FLAGS,
            *flags,
            "-c",
            str(tool_built["wrist"].folder / "c" / "tricept.c"),
            "-o",
            str(tmp_path / "t.o"),
        ],
        check=True,
    )


def test_wrist_c_calls_no_libm_beyond_sqrt_and_trig(tool_built):
    """tool_ik's reduction modulo 2 pi has no floor or fmod: the only libm calls are sqrt, sin, cos, atan2
    (atan2 for the plus branch's three angles and the singular branch's two: the minus branch's
    mirror the plus branch's, derive.machine.mirror)."""
    text = (tool_built["wrist"].folder / "c" / "tricept.c").read_text()
    calls = set(re.findall(r"\b(floor|ceil|fmod|remainder|rint|round|nearbyint|pow|exp|log)[fl]?\s*\(", text))
    assert not calls, calls
    body = text.split("tricept_status tricept_tool_ik(")[1].split("\n}\n")[0]
    assert body.count("TRICEPT_ATAN2(") == 5 and body.count("TRICEPT_SIN(") == 1 and body.count("TRICEPT_COS(") == 1


def test_header_usable_from_cplusplus(tool_built, tmp_path):
    src = tmp_path / "use.cc"
    src.write_text(
        'extern "C" {\n#include "tricept.h"\n}\nint main() { tricept_real j[TRICEPT_JOINTS];\n'
        "  const tricept_real T[12] = {0, 0, 1600, 1, 0, 0, 0, 1, 0, 0, 0, 1};\n"
        "  return tricept_tool_ik(T, nullptr, j) == TRICEPT_OK ? 0 : 1; }\n"
    )
    subprocess.run(
        [
            "g++",
            "-std=c++11",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-I",
            str(tool_built["wrist"].folder / "c"),
            "-c",
            str(src),
            "-o",
            str(tmp_path / "use.o"),
        ],
        check=True,
    )


# --- hostile inputs: finite but extreme ---------------------------------------------------------------


def _extreme_cases(precision):
    t, h = (1e-20, 1e37) if precision == "float" else (1e-160, 1e300)
    eye = np.eye(3).ravel()
    return [
        ("huge T", {"T": np.full(12, h)}),
        ("huge tool point", {"T": np.concatenate([[h, -h, h], eye])}),
        ("tiny tool point", {"T": np.concatenate([[t, 0.0, t], eye])}),
        ("tiny rotation", {"T": np.concatenate([[0.0, 0.0, 1600.0], eye * t])}),
        ("huge ref", {"ref": np.full(6, h)}),
        ("huge ref angles", {"ref": np.array([1000.0, 1000.0, 1000.0, h, -h, h])}),
        ("tiny p", {"p": np.array([t, 0.0, t])}),
        ("huge p", {"p": np.array([h, h, h])}),
        ("huge theta", {"theta": np.array([h, -h, h])}),
    ]


@pytest.mark.parametrize("precision", ("double", "float"))
@pytest.mark.parametrize("key", list(GEOMETRIES))
def test_extreme_finite_inputs_keep_the_invariants(tool_built, key, precision):
    """The fuzz target's invariants (tools/firmware/fuzz_target.c) on finite inputs far outside any
    machine: a status of the enum; OK and OUTSIDE_WORKSPACE (and tool_ik's SINGULAR) give finite
    outputs; every other status leaves them untouched.  The same in the Python twins (NaN)."""
    b = tool_built[key]
    inputs = verification.random_inputs(b.geo, 1, seed=7, spill=0.0)
    if "ref_none" in inputs:
        inputs["ref_none"][:] = False
    base = {}
    for k in b.kernels.values():
        ik_q = b.py.ik_p(inputs["p"])
        base.update(
            {
                n: np.asarray(v, dtype=float)
                for n, v in verification.kernel_inputs(k, inputs, 0, ik_q).items()
                if v is not None
            }
        )
    for label, change in _extreme_cases(precision):
        for name, k in b.kernels.items():
            names = {a.name for a in k.inputs}
            if not name.startswith("tool_") or not set(change) & names:
                continue
            args = {**base, **{n: v[: a.size] for n, v in change.items() for a in k.inputs if a.name == n}}
            args = {a.name: args[a.name] for a in k.inputs}
            with np.errstate(all="ignore"):
                st, outs = b.c[precision].call(name, args, sentinel=SENTINEL)
            written = (OK, OUTSIDE) + tuple(int(s) for s in k.written_on)
            assert st in (OK, OUTSIDE, SINGULAR, INVALID), (name, label, st)
            if st in written:
                assert all(np.all(np.isfinite(o)) for o in outs), (name, label, st, outs)
            else:
                assert all(np.all(o == SENTINEL) for o in outs), (name, label, st)
            if precision == "double":
                res = getattr(b.py, name)(*[args[a.name] for a in k.inputs], return_status=True)
                out, st_py = res[0], int(res[-1])
                assert st_py == st, (name, label, st_py, st)
                assert np.all(np.isfinite(out)) if st in written else np.all(np.isnan(out)), (name, label)


# --- docs/machine.md quotes measured numbers only ---------------------------------------------------

DOCS = ROOT / "docs" / "machine.md"


def _table(text, first_cell_pattern):
    return [
        [c.strip() for c in ln.strip().strip("|").split("|")]
        for ln in text.splitlines()
        if ln.startswith("| ") and re.match(first_cell_pattern, ln.strip("| "))
    ]


def test_docs_numbers_are_the_checks():
    """Every number of docs/machine.md's "Measured" tables is the one in the check's JSON that the
    page names (written by make machine CHECK_JSON=docs/machine-check, which the page runs in the
    thorough tier), to the digits printed; each JSON covers every tool kernel in each language."""
    import json

    text = DOCS.read_text()
    checks = {
        g: json.loads((ROOT / "docs" / "machine-check" / f"{g}.json").read_text())
        for g in ("tricept_hp1_wrist", "tricept_hp1_ac_head")
    }
    for d in checks.values():
        assert d["made_by"] == "tricept-derive" and all(k["status"] == "pass" for k in d["kernels"] + d["casadi"])
        assert all(i["status"] == "pass" for i in d["identities"])
        tool = {
            (k["function"], k["language"], k["precision"]) for k in d["kernels"] if k["function"].startswith("tool_")
        }
        assert tool == {
            (f, lang, prec)
            for f in ("tool_pose", "tool_ik", "tool_jacobian")
            for lang, prec in (("c", "double"), ("c", "float"), ("python", "double"))
        }
        assert {"tool_pose", "tool_ik", "tool_jacobian"} <= {k["function"] for k in d["casadi"]}
        assert set(d["tool"]["round_trip"]) == {"python double", "c double", "c float"}
    errors = {
        (k["function"], f"{k['language']} {k['precision']}", g): k
        for g, d in checks.items()
        for k in d["kernels"] + d["casadi"]
    }
    rows = _table(text, r"`tool_\w+` \| (c|python|casadi) ")
    assert len(rows) == 12
    for fn, lp, wrist, ac in rows:
        for g, cell in (("tricept_hp1_wrist", wrist), ("tricept_hp1_ac_head", ac)):
            assert cell == f"{errors[(fn.strip('`'), lp, g)]['max_error_ulps']:.2f}", (fn, lp, g)
    undecided = {g: errors[("tool_ik", "c float", g)]["undecided"] for g in checks}
    assert (
        f"In float {undecided['tricept_hp1_wrist']} (three-axis wrist) and {undecided['tricept_hp1_ac_head']} "
        "(A/C head) of the 1000 tool_ik points" in " ".join(text.split())
    )
    assert all(errors[(f, lp, g)]["undecided"] == 0 for f, lp, g in errors if lp != "c float")
    fmt = {
        "position (u L)": ("position_u_L", "{:.2f}"),
        "rotation (u)": ("rotation_u", "{:.2f}"),
        "legs (u L)": ("legs_u_L", "{:.2f}"),
        "tool_fk position (mm)": ("tool_fk_position_mm", "{:.2e}"),
    }
    trips = _table(text, r"tricept_hp1_(wrist|ac_head) \| [a-z]")
    assert len(trips) == 8
    for g, what, *cells in trips:
        key, f = fmt[what]
        for runner, cell in zip(("python double", "c double", "c float"), cells):
            assert cell == f.format(checks[g]["tool"]["round_trip"][runner][key]), (g, what, runner)
    flat = " ".join(text.split())
    assert (
        f"{checks['tricept_hp1_wrist']['tool']['jacobian_vs_differences']:.2e} (three-axis wrist) and "
        f"{checks['tricept_hp1_ac_head']['tool']['jacobian_vs_differences']:.2e} (A/C head)"
    ) in flat


def test_docs_op_counts_are_the_manifests(tool_built):
    import json

    rows = _table(DOCS.read_text(), r"(tricept_hp1_wrist|tricept_hp1_ac_head|rigid_tool) \| `tool_")
    assert len(rows) == 8
    key = {"tricept_hp1_wrist": "wrist", "tricept_hp1_ac_head": "ac", "rigid_tool": "rigid"}
    for g, fn, *counts in rows:
        ops = json.loads(tool_built[key[g]].gen.files["manifest.json"])["functions"][fn.strip("`")]
        assert [int(c) for c in counts] == [ops[o] for o in ("add", "mul", "div", "sqrt", "sin", "cos", "atan2")], (
            g,
            fn,
        )
