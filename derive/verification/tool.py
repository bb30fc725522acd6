"""The whole machine's identities, checked on the generated code for `make check` (geometries with
a ``[wrist]``; the kernels themselves are held to mpmath by :mod:`.kernels`):

* the round trip on every branch: for targets T = tool_pose(p, theta) at random poses inside the
  workspace and the wrist's limits, tool_ik with ref on either branch (the branches as the
  executable specification :class:`derive.machine.NumpyMachine` gives them) returns that branch,
  its legs are q(p), and tool_pose(p, its angles) = T, in C (double, float) and Python; with ref
  NULL the branch with theta_2 >= 0;
* tool_jacobian against central differences of the generated tool_pose (Python, double): the
  wrist columns in theta, the leg columns as (dT/dp) J with J the generated jacobian;
* tool_fk(tool_ik(T)) = T to the tolerance dk_newton meets.

Errors are in units of u (2^-53 double, 2^-24 float): positions relative to L = r_max + |h| +
|t0 - c| (the longest lever), rotation entries absolute; each is held to 2^7 u, the kernels' bound.
Returns Identity results and the measured numbers (for the check's JSON and docs/machine.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import runtime
from ..conventions.status import DEFINED, Status
from ..geometry import Geometry, p_of_x
from ..machine import NumpyMachine
from ..paper.check import Identity
from .kernels import ERROR_GROWTH, UNIT_ROUNDOFF

FD_STEP_P = 1e-3  # mm
FD_STEP_THETA = 1e-6  # rad


def random_targets(geo: Geometry, n: int, seed: int = 2026):
    """p inside the workspace box, wrist angles inside the limits, and T = tool_pose(p, theta)."""
    nm = NumpyMachine(geo)
    rng = np.random.default_rng(seed)
    x = np.stack([rng.uniform(*geo.r_range, n), rng.uniform(*geo.alpha_range, n), rng.uniform(*geo.beta_range, n)], -1)
    p = p_of_x(x)
    theta = rng.uniform(nm.limits[:, 0], nm.limits[:, 1], (n, nm.n))
    return p, theta, nm.tool_pose(p, theta)


def length_scale(nm: NumpyMachine) -> float:
    return nm.geo.r_range[1] + abs(nm.h) + float(np.max(np.abs(nm.t0 - nm.c)))


def pose_error(nm: NumpyMachine, T1, T2) -> tuple[float, float]:
    """(max |dP| in mm, max rotation-entry error): for a two-axis wrist only the tool's z axis."""
    rot = [5, 8, 11] if nm.n == 2 else list(range(3, 12))
    return float(np.max(np.abs(T1[..., :3] - T2[..., :3]), initial=0.0)), float(
        np.max(np.abs(T1[..., rot] - T2[..., rot]), initial=0.0)
    )


def _runners(out_dir: Path, geo: Geometry, kernels):
    """(language, precision, tool_ik(T, ref), tool_pose(p, theta), ik_p(p), tool_fk(joints)), the
    C built into (or taken from) the build cache."""
    py = runtime.load_python(out_dir, geo.name)
    out = [
        (
            "python",
            "double",
            lambda T, ref: py.tool_ik(T, ref, return_status=True),
            lambda p, th: py.tool_pose(p, th),
            lambda p: py.ik_p(p),
            lambda j: py.tool_fk(j, return_status=True),
        )
    ]
    for prec in ("double", "float"):
        c = runtime.load_c(Path(out_dir), geo.name, prec, kernels)
        out.append(
            (
                "c",
                prec,
                _vectorised_ik(c),
                _vectorised(c, "tool_pose", ("p", "theta")),
                _vectorised(c, "ik_p", ("p",)),
                _vectorised_fk(c),
            )
        )
    return out


def _vectorised(c, fn, names):
    def call(*arrays):
        rows = [c.call(fn, dict(zip(names, args)))[1][0] for args in zip(*arrays)]
        return np.array(rows)

    return call


def _vectorised_ik(c):
    def call(T, ref):
        res = [
            c.call("tool_ik", {"T": t, "ref": None if ref is None else r})
            for t, r in zip(T, ref if ref is not None else [None] * len(T))
        ]
        return np.array([o[0] for _, o in res]), np.array([s for s, _ in res])

    return call


def _vectorised_fk(c):
    def call(joints):
        res = [c.tool_fk(j) for j in joints]
        T = np.array([t if t is not None else np.full(12, np.nan) for _, t, _ in res])
        return T, np.array([it for _, _, it in res]), np.array([s for s, _, _ in res])

    return call


def round_trips(out_dir: Path, geo: Geometry, kernels, n: int = 200, seed: int = 2026):
    """The round trip on every branch and with ref NULL, and tool_fk after tool_ik, per language
    and precision: (Identity list, measured numbers)."""
    nm = NumpyMachine(geo)
    p, theta, T = random_targets(geo, n, seed)
    L = length_scale(nm)
    branches = nm.tool_ik_branches(T)["theta"]  # (n, 2, nw) principal angles
    legs = nm.legs(p)
    results, numbers = [], {}
    for lang, prec, ik, pose, ik_p, fk in _runners(out_dir, geo, kernels):
        u = UNIT_ROUNDOFF[prec]
        cast = np.float32 if prec == "float" else np.float64
        Tc, pc = T.astype(cast).astype(np.float64), p.astype(cast).astype(np.float64)
        trip_identity, trip = _ik_round_trip(nm, (ik, pose, ik_p), Tc, pc, branches, legs, u, L, f"{lang} {prec}")
        fk_identity, after_ik = _fk_after_ik(nm, ik, fk, Tc, pc, legs, u, L, prec, f"{lang} {prec}")
        results += [trip_identity, fk_identity]
        numbers[f"{lang} {prec}"] = {**trip, **after_ik, "points": n}
    return results, numbers


def _ik_round_trip(nm, kernels, Tc, pc, branches, legs, u: float, L: float, label: str):
    """tool_pose(p, tool_ik(T)) = T with ref on each branch (the branch asked for returned) and with
    ref NULL (the larger principal theta_2), for one language and precision: (Identity, numbers)."""
    ik, pose, ik_p = kernels
    n = len(Tc)
    worst = {"position_u_L": 0.0, "rotation_u": 0.0, "legs_u_L": 0.0}
    wrong_branch, bad_status = 0, 0
    for b in range(2):
        ref = np.concatenate([legs, branches[:, b]], -1)
        joints, status = ik(Tc, ref)
        bad_status += int(np.sum(~np.isin(status, DEFINED)))
        got = joints[:, 3:]
        # the branch returned is the one asked for: nearer it than the other, modulo 2 pi
        d_own = np.sum(np.abs(np.angle(np.exp(1j * (got - branches[:, b])))), -1)
        d_other = np.sum(np.abs(np.angle(np.exp(1j * (got - branches[:, 1 - b])))), -1)
        wrong_branch += int(np.sum(d_own >= d_other))
        dP, dR = pose_error(nm, pose(pc, got), Tc)
        worst["position_u_L"] = max(worst["position_u_L"], dP / (u * L))
        worst["rotation_u"] = max(worst["rotation_u"], dR / u)
        worst["legs_u_L"] = max(worst["legs_u_L"], float(np.max(np.abs(joints[:, :3] - ik_p(pc)))) / (u * L))
    joints, status = ik(Tc, None)
    # ref NULL: the branch with the larger principal theta_2 (>= 0 for the orthogonal wrists)
    larger = np.max(branches[:, :, 1], -1)
    null_ok = bool(np.all(np.abs(np.angle(np.exp(1j * (joints[:, 4] - larger)))) < 1e-3))
    null_min = float(np.min(joints[:, 4]))
    dP, dR = pose_error(nm, pose(pc, joints[:, 3:]), Tc)
    worst["position_u_L"] = max(worst["position_u_L"], dP / (u * L))
    worst["rotation_u"] = max(worst["rotation_u"], dR / u)
    ok = (
        max(worst.values()) <= ERROR_GROWTH
        and wrong_branch == 0
        and bad_status == 0
        and null_ok
        and bool(np.all(np.isin(status, DEFINED)))
    )
    identity = Identity(
        f"tool_pose(p, tool_ik(T)) = T on both branches and with ref NULL ({label})",
        ok,
        f"{n} random targets inside the workspace and the wrist limits, ref on each branch; "
        f"bound {ERROR_GROWTH:.0f} u (positions in u L, L = {L:.0f} mm)",
        f"max |dP| {worst['position_u_L']:.2f} u L, max |dR| {worst['rotation_u']:.2f} u, legs "
        f"{worst['legs_u_L']:.2f} u L; wrong branch {wrong_branch}, other status {bad_status}, "
        f"ref NULL gives the larger theta_2: {null_ok} (its least {null_min:.3g} rad)",
    )
    return identity, {**worst, "wrong_branch": wrong_branch, "null_ref_theta2_min": null_min}


def _fk_after_ik(nm, ik, fk, Tc, pc, legs, u: float, L: float, prec: str, label: str):
    """tool_fk(tool_ik(T)) = T within the bound dk_newton's tolerance on the legs allows, for one
    language and precision: (Identity, numbers)."""
    n = len(Tc)
    # tool_fk after tool_ik: dk_newton meets tol on the legs, so |dP| <= |J_tool| (tol + 2^7 u |q|)
    joints, _ = ik(Tc, None)
    Tf, iters, st = fk(joints)
    tol = 1e-3 if prec == "float" else 1e-9
    dP, dR = pose_error(nm, Tf, Tc)
    Jt = nm.tool_jacobian(pc, joints[:, 3:])
    lever = float(np.max(np.sum(np.abs(Jt[:, :3, :3]), -1)))
    turn = float(np.max(np.sum(np.abs(Jt[:, 3:, :3]), -1)))
    q_err = tol + ERROR_GROWTH * u * float(np.max(legs))
    bound_P, bound_R = lever * q_err + ERROR_GROWTH * u * L, turn * q_err + ERROR_GROWTH * u
    fk_ok = bool(np.all(np.isin(st, DEFINED))) and dP <= bound_P and dR <= bound_R
    identity = Identity(
        f"tool_fk(tool_ik(T)) = T ({label})",
        fk_ok,
        f"{n} targets, dk_newton from the default seed to tol {tol:g} mm",
        f"max |dP| {dP:.2e} mm (bound {bound_P:.2e}), max |dR| {dR:.2e} "
        f"(bound {bound_R:.2e}), at most {int(np.max(iters))} iterations",
    )
    return identity, {
        "tool_fk_position_mm": dP,
        "tool_fk_rotation": dR,
        "tool_fk_iterations_max": int(np.max(iters)),
    }


def _vee(S):
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2


def jacobian_differences(out_dir: Path, geo: Geometry, n: int = 200, seed: int = 2027):
    """tool_jacobian (Python, double) against central differences of the generated tool_pose:
    column j of [v; omega] is (dP/dz_j, vee(dR/dz_j R^T)) for z = theta_j; the leg columns are
    (dT/dp) J.  Truncation h^2 |T'''| / 6 and rounding u |T| / h are both below 1e-9 of each
    block's size with h = 1e-3 mm and 1e-6 rad; the bound 1e-7 relative leaves a hundredfold
    margin and catches any wrong term (an O(1) difference)."""
    py = runtime.load_python(out_dir, geo.name)
    p, theta, _ = random_targets(geo, n, seed)
    J = py.tool_jacobian(p, theta)
    Jpar = py.jacobian(p)
    worst = 0.0
    for i in range(n):
        cols = []
        for k in range(3 + theta.shape[1]):
            dp, dth = np.zeros(3), np.zeros(theta.shape[1])
            if k < 3:
                dp[k] = FD_STEP_P
            else:
                dth[k - 3] = FD_STEP_THETA
            h = FD_STEP_P if k < 3 else FD_STEP_THETA
            Tp, Tm = py.tool_pose(p[i] + dp, theta[i] + dth), py.tool_pose(p[i] - dp, theta[i] - dth)
            R = py.tool_pose(p[i], theta[i])[3:].reshape(3, 3)
            dR = (Tp[3:] - Tm[3:]).reshape(3, 3) / (2 * h)
            cols.append(np.concatenate([(Tp[:3] - Tm[:3]) / (2 * h), _vee(dR @ R.T)]))
        fd = np.stack(cols, -1)  # (6, 3 + n): per unit p, then theta
        fd = np.concatenate([fd[:, :3] @ Jpar[i], fd[:, 3:]], -1)
        for rows in (slice(0, 3), slice(3, 6)):
            for cs in (slice(0, 3), slice(3, None)):
                size = max(float(np.max(np.abs(J[i][rows, cs]))), 1e-300)
                worst = max(worst, float(np.max(np.abs(J[i][rows, cs] - fd[rows, cs]))) / size)
    ok = worst <= 1e-7
    return [
        Identity(
            "tool_jacobian = central differences of tool_pose (Python double)",
            ok,
            f"{n} random poses inside the workspace and the wrist limits, h = {FD_STEP_P:g} mm and "
            f"{FD_STEP_THETA:g} rad, per block relative to its size, bound 1e-7",
            f"max {worst:.2e}",
        )
    ], {"jacobian_vs_differences": worst, "points": n}


def singular_statuses(out_dir: Path, geo: Geometry, kernels):
    """At the wrist singularity (theta_2 = 0 for the orthogonal wrists) tool_ik returns SINGULAR
    with the outputs written, theta_1 = ref's (0 with ref NULL), and the pose reproduced."""
    nm = NumpyMachine(geo)
    p, theta, _ = random_targets(geo, 20, 2028)
    theta[:, 1] = 0.0
    T = nm.tool_pose(p, theta)
    ref = np.concatenate([nm.legs(p), theta + 0.1], -1)
    lines, ok = [], True
    for lang, prec, ik, pose, _, _ in _runners(out_dir, geo, kernels):
        u = UNIT_ROUNDOFF[prec]
        cast = np.float32 if prec == "float" else np.float64
        Tc, pc = T.astype(cast).astype(np.float64), p.astype(cast).astype(np.float64)
        for r in (ref, None):
            joints, status = ik(Tc, r)
            want1 = np.zeros(len(T)) if r is None else r[:, 3].astype(cast).astype(np.float64)
            dP, dR = pose_error(nm, pose(pc, joints[:, 3:]), Tc)
            good = (
                bool(np.all(status == Status.SINGULAR))
                and bool(np.all(joints[:, 3] == want1))
                and dP <= ERROR_GROWTH * u * length_scale(nm) + 1e-9 * length_scale(nm)
                and dR <= ERROR_GROWTH * u + 1e-9
            )
            ok &= good
            lines.append(
                f"{lang} {prec} ref {'NULL' if r is None else 'given'}: "
                f"{'ok' if good else 'FAIL'} (|dP| {dP:.1e} mm, |dR| {dR:.1e})"
            )
    return [
        Identity(
            "tool_ik at the wrist singularity: SINGULAR, outputs written, theta_1 from ref (0 for NULL)",
            ok,
            "20 targets with theta_2 = 0; the pose reproduced to 2^7 u plus O(s) = 1e-9",
            "; ".join(lines),
        )
    ]


def verify(out_dir: Path, geo: Geometry, kernels, n: int = 200) -> tuple[list[Identity], dict]:
    """Every identity above for a geometry with a [wrist]: (Identity results, measured numbers)."""
    trips, numbers = round_trips(out_dir, geo, kernels, n)
    jac, jac_numbers = jacobian_differences(out_dir, geo, n)
    results = trips + jac
    nm = NumpyMachine(geo)
    if np.linalg.norm(np.cross(nm.w[0], nm.u)) < 1e-12:  # singular at theta_2 = 0 (the shipped wrists)
        results += singular_statuses(out_dir, geo, kernels)
    return results, {"round_trip": numbers, **jac_numbers}
