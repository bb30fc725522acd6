"""The calibration from data to a result: checks, identification, robust solve, uncertainty,
cross-validation.  Everything that can be wrong with the data is found here before anything is
solved, and raised as :class:`derive.conventions.errors.UsageError` (one line); data that cannot identify
what this target can identify on this geometry raise :class:`NotIdentified` (one line) unless a
partial calibration is asked for."""

from __future__ import annotations

import math

import numpy as np

from ..conventions.errors import UsageError
from ..geometry import Geometry
from . import MIN_POSES, SAME_POSE_MM, design, digits
from . import measurement as ms
from . import solve as sv

REACH_MARGIN = 0.05  # the workspace box widened by 5 % of each range on each side
GRID = (5, 6, 6)  # the workspace grid on which a known truth is compared (as derive.optimize.problem)


def spherical(P: np.ndarray) -> np.ndarray:
    P = np.atleast_2d(P)
    rho = np.hypot(P[:, 0], P[:, 2])
    return np.stack([np.linalg.norm(P, axis=1), np.arctan2(P[:, 0], P[:, 2]), np.arctan2(P[:, 1], rho)], axis=1)


def in_reach(geo: Geometry, P: np.ndarray, margin: float = REACH_MARGIN) -> np.ndarray:
    x = spherical(P)
    ok = np.all(np.isfinite(x), axis=1)
    for j, (lo, hi) in enumerate((geo.r_range, geo.alpha_range, geo.beta_range)):
        w = (hi - lo) * margin
        ok &= (x[:, j] >= lo - w) & (x[:, j] <= hi + w)
    return ok


class NotIdentified(Exception):
    """The data identify fewer combinations than the target can on this geometry (one line)."""


def repeated_poses(q: np.ndarray, tol: float = SAME_POSE_MM) -> list[tuple[int, int]]:
    """(k, j) for every row k whose three readings all lie within tol (mm) of an earlier row j's
    (the earliest such j): one pose measured twice, or a copied row."""
    order = np.argsort(q[:, 0], kind="stable")
    qs = q[order]
    earlier: dict[int, int] = {}
    for a in range(len(qs)):
        b = a + 1
        while b < len(qs) and qs[b, 0] - qs[a, 0] <= tol:
            if np.all(np.abs(qs[b] - qs[a]) <= tol):
                i, k = sorted((int(order[a]), int(order[b])))
                earlier[k] = min(earlier.get(k, i), i)
            b += 1
    return sorted(earlier.items())


def refuse_repeated_poses(data: ms.Data) -> None:
    """UsageError naming the lines of rows that repeat a pose.  They are refused, not merged: a
    copied row and a second measurement of one pose cannot be told apart in the file, and they
    call for different fits (a copy counts once; repeated measurements average to one pose whose
    noise is smaller than one measurement's), so the user decides (docs/calibration.md)."""
    pairs = repeated_poses(data.q)
    if not pairs:
        return
    shown_pairs = ", ".join(f"line {data.line(k)} repeats line {data.line(j)}" for k, j in pairs[:3])
    more = f" and {len(pairs) - 3} more" if len(pairs) > 3 else ""
    rows = f"{len(pairs)} rows repeat" if len(pairs) > 1 else "1 row repeats"
    raise UsageError(
        f"--data {data.source}: {rows} an earlier pose (all three readings within {SAME_POSE_MM:g} mm): "
        f"{shown_pairs}{more}; keep one row per pose (average repeated measurements of a pose "
        "into one row)"
    )


def identifiable(model: ms.MeasurementModel, t) -> int:
    """How many combinations this target can identify on this geometry: those above the threshold
    over the whole `--suggest` candidate grid (405 poses spanning the workspace).  For a tracked
    position (three coordinates per pose) on this structure: 18 of 21 (docs/calibration.md)."""
    return sv.identify(design.blocks(model, design.candidates(model.geo), t)).k


def reach(model: ms.MeasurementModel, data: ms.Data) -> np.ndarray:
    """The poses of the target's measured positions under the nominal geometry (the seeds of
    every direct kinematics below); UsageError naming the poses that the nominal geometry cannot
    reach: a measured position that is no pose of the target, or outside the widened workspace;
    readings that no pose has, or only one outside the widened workspace."""
    geo = model.geo
    seeds, ok_m = model.inverse_target(data.m, data.t)
    inside_m = ok_m & in_reach(geo, seeds)
    theta0 = ms.theta_of(geo)
    start = np.where(inside_m[:, None], seeds, spherical_to_p(_centre(geo)))
    p_q, ok_q = model.direct(data.q, theta0, start)
    retry = ~ok_q
    if retry.any():  # from the workspace centre, as the generated dk_newton does
        p2, ok2 = model.direct(data.q[retry], theta0, np.repeat(spherical_to_p(_centre(geo)), retry.sum(), 0))
        p_q[retry], ok_q[retry] = p2, ok2
    inside_q = ok_q & in_reach(geo, p_q)
    bad = np.flatnonzero(~(inside_m & inside_q))
    if bad.size:
        why = []
        for k in bad[:3]:
            if not inside_m[k]:
                x = spherical(seeds[k : k + 1])[0] if ok_m[k] else None
                where = (
                    f"the measured position is at r = {x[0]:.1f} mm, alpha = {math.degrees(x[1]):.1f} deg, "
                    f"beta = {math.degrees(x[2]):.1f} deg"
                    if x is not None and np.all(np.isfinite(x))
                    else "the measured position is no position of the target"
                )
            elif not ok_q[k]:
                where = "no pose of the nominal geometry has these readings"
            else:
                x = spherical(p_q[k : k + 1])[0]
                where = (
                    f"the readings put O_3 at r = {x[0]:.1f} mm, alpha = {math.degrees(x[1]):.1f} deg, "
                    f"beta = {math.degrees(x[2]):.1f} deg"
                )
            why.append(f"line {data.line(k)} ({where})")
        more = f" and {bad.size - 3} more" if bad.size > 3 else ""
        raise UsageError(
            f"--data {data.source}: {bad.size} pose{'s' if bad.size > 1 else ''} outside the reach of "
            f"the nominal geometry (its workspace widened by {REACH_MARGIN:.0%}): "
            f"{'; '.join(why)}{more}"
        )
    return seeds


def _centre(geo: Geometry) -> np.ndarray:
    return np.array([[0.5 * sum(geo.r_range), 0.5 * sum(geo.alpha_range), 0.5 * sum(geo.beta_range)]])


def spherical_to_p(x: np.ndarray) -> np.ndarray:
    x = np.atleast_2d(x)
    r, al, be = x[:, 0], x[:, 1], x[:, 2]
    return np.stack([r * np.sin(al) * np.cos(be), r * np.sin(be), r * np.cos(al) * np.cos(be)], axis=1)


def leg_angles(model: ms.MeasurementModel, theta, P) -> list[list[float]]:
    """Per leg, the smallest and largest angle (deg) between the leg and the radial link (z_3)
    over the poses P: the less it varies, the less an offset differs from a shift of b_i along
    z_3 (the weak combinations of this structure)."""
    base, plat, _ = ms.split(theta)
    ev = model.evaluate(P, theta, np.zeros(3))
    out = []
    for i in range(3):
        # leg i's vector d_i = p + R b_i - a_i: R b_i = m(p; t = b_i) - p
        mi = model.evaluate(P, theta, plat[i])["m"]
        d = mi - base[i]
        z3 = ev["m"] / np.linalg.norm(ev["m"], axis=1)[:, None]  # R e_z = p / |p|
        cos = np.sum(d * z3, axis=1) / np.linalg.norm(d, axis=1)
        ang = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        out.append([float(ang.min()), float(ang.max())])
    return out


def combination_text(w: np.ndarray, cut: float = 0.1) -> str:
    terms = [(c, n) for c, n in zip(w, ms.NAMES) if abs(c) >= cut]
    text = " ".join(f"{'-' if c < 0 else '+'} {abs(c):.2f} {n}" for c, n in terms)
    return text[2:] if text.startswith("+ ") else text


def _combo(idn: sv.Identification, j: int) -> dict:
    w = idn.direction(j)
    return {
        "relative_singular_value": float(idn.relative[j]),
        "text": combination_text(w),
        "combination": {n: round(float(c), 4) for n, c in zip(ms.NAMES, w) if abs(c) >= 1e-3},
    }


# the weak combinations this structure is expected to have (docs/calibration.md): platform point i
# moved along the radial link (z_3) together with the same encoder offset
NAMED = {f"b{i}z + o{i}": {f"b{i}z": 1.0, f"o{i}": 1.0} for i in (1, 2, 3)}


def named_shares(idn: sv.Identification) -> dict:
    """For each named combination c, the share of it that lies in the unidentified subspace:
    |projection of D c onto the unidentified v_j| / |D c| (1: entirely unseen, 0: fully identified)."""
    out = {}
    for label, coefs in NAMED.items():
        c = np.array([coefs.get(n, 0.0) for n in ms.NAMES])
        zeta = idn.scale * c
        un = idn.V[idn.k :]
        out[label] = float(np.linalg.norm(un @ zeta) / np.linalg.norm(zeta)) if len(un) else 0.0
    return out


def _involved(idn: sv.Identification, cut: float = 0.1) -> np.ndarray:
    """Which parameters take part (|coefficient| >= cut, largest 1) in an unidentified combination."""
    out = np.zeros(ms.N_PARAMS, dtype=bool)
    for j in idn.unidentified():
        out |= np.abs(idn.direction(j)) >= cut
    return out


def _identify(model, data, theta0, seeds):
    e, J, p, ok = ms.residuals(model, data, theta0, seeds)
    if not ok.all():
        raise UsageError(
            f"--data {data.source}: the nominal direct kinematics failed at line "
            f"{data.line(int(np.flatnonzero(~ok)[0]))}"
        )
    return e, J, p, sv.identify(J)


def _fit(model, data, theta0, seeds):
    """Identify at the nominal over these poses, then solve in the identified subspace."""
    e0, J0, _, idn = _identify(model, data, theta0, seeds)
    f = sv.fit(model, data, theta0, idn.basis, seeds)
    return f, idn, e0


def cross_validate(model, data, theta0, seeds, folds: int = sv.FOLDS) -> dict:
    """k-fold prediction: pose k is in fold k mod folds; each fold is predicted (the target's
    position from the readings, through the direct kinematics) by a calibration on the others."""
    n = len(data)
    folds = min(folds, n)
    err = np.full((n, 3), np.nan)
    for f in range(folds):
        test = np.arange(n) % folds == f
        train = ~test
        fit, _, _ = _fit(model, data.subset(train), theta0, seeds[train])
        e, _, _, ok = ms.residuals(model, data.subset(test), fit.theta, seeds[test], jacobian=False)
        err[test] = np.where(ok[:, None], e, np.nan)
    e_nom, _, _, _ = ms.residuals(model, data, theta0, seeds, jacobian=False)
    good = np.all(np.isfinite(err), axis=1)
    return {
        "folds": folds,
        "rms": sv.rms(err[good]),
        "max": sv.max_norm(err[good]),
        "failed": int((~good).sum()),
        "nominal_rms": sv.rms(e_nom),
        "nominal_max": sv.max_norm(e_nom),
    }


def calibrate(
    geo: Geometry, data: ms.Data, truth: Geometry | None = None, folds: int = sv.FOLDS, allow_partial: bool = False
) -> dict:
    """The whole calibration; returns the result (plain data, see derive.calibration.report), its
    numbers rounded as the files write them (derive.calibration.digits)."""
    model = ms.MeasurementModel(geo)
    theta0 = ms.theta_of(geo)
    n = _require_poses(data)
    seeds = reach(model, data)
    target_k = identifiable(model, data.t)
    e_nom, J0, _, idn_all = _identify(model, data, theta0, seeds)
    _require(idn_all.k, target_k, n, allow_partial)
    fit, idn, use, flagged, sigma_r, warnings = _robust_fit(model, data, theta0, seeds)
    _require(idn.k, target_k, int(use.sum()), allow_partial)
    theta = digits.lengths(fit.theta)  # the report describes the file that is written
    e_all, _, _, _ = ms.residuals(model, data, theta, seeds, jacobian=False)
    used = data.subset(use)
    e_fit, J_fit, _, _ = ms.residuals(model, used, theta, seeds[use])
    dof = 3 * int(use.sum()) - idn.k
    sigma = float(np.sqrt(np.sum(e_fit * e_fit) / dof)) if dof > 0 else float("nan")
    cov = sv.covariance(J_fit, idn.basis, sigma)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    cv = cross_validate(model, used, theta0, seeds[use], folds)
    finite = np.all(np.isfinite(e_all), axis=1)  # False where the calibrated kinematics failed
    result = {
        "poses": n,
        "poses_used": int(use.sum()),
        "target": [float(v) for v in data.t],
        "identifiability": _identifiability(model, idn, target_k, theta0, seeds[use]),
        "residuals": {
            "before": {"rms": sv.rms(e_nom), "max": sv.max_norm(e_nom)},
            "after": {"rms": sv.rms(e_fit), "max": sv.max_norm(e_fit)},
            "after_all_poses": {
                "rms": sv.rms(e_all[finite]),
                "max": sv.max_norm(e_all[finite]),
                "failed": int((~finite).sum()),
            },
            "sigma": sigma,
            "sigma_robust": sigma_r,
            "definition": "|e_k| = |m_k - m(p(q_k))| in mm; rms = sqrt(mean |e_k|^2) (per coordinate: / sqrt 3)",
        },
        "parameters": _parameters(theta0, theta, std, idn),
        "cross_validation": cv,
        "outliers": _outliers(data, e_all, flagged, sigma_r),
        "outlier_rule": f"|e_k| > {sv.K_OUTLIER:g} sigma_robust, sigma_robust = median |e_k| / {sv.CHI3_MEDIAN:.4f} "
        "* sqrt(3n / (3n - k)) over the poses used",
        "solver": {
            "method": "Levenberg-Marquardt in the identified subspace, CasADi AD Jacobians through the "
            "implicit function theorem",
            "iterations": fit.iterations,
            "converged": fit.converged,
            "cost_before": float(np.sum(e_nom * e_nom)),
            "cost_after": float(np.sum(e_fit * e_fit)),
        },
        "warnings": warnings,
        "theta": [float(v) for v in theta],
    }
    if truth is not None:
        result["truth"] = compare_truth(model, theta0, theta, truth, data.t, idn)
    return digits.rounded(result)


def _require_poses(data: ms.Data) -> int:
    """The number of distinct poses; repeated poses, or fewer than calibrate needs, refused."""
    refuse_repeated_poses(data)
    n = len(data)
    if n < MIN_POSES:
        raise UsageError(
            f"--data {data.source}: {n} distinct pose{'s' if n != 1 else ''}, fewer than the {MIN_POSES} "
            f"that calibrate needs; `calibrate --suggest {MIN_POSES}` proposes poses"
        )
    return n


def _robust_fit(model, data: ms.Data, theta0, seeds):
    """The robust loop: fit, flag |e_k| > K sigma_robust, refit without the flagged, until the flags
    are stable; every pose kept (with a warning) when too many would be dropped.  Returns the fit, its
    identifiability, the poses used, the flagged, sigma_robust and the warnings."""
    n = len(data)
    use = np.ones(n, dtype=bool)
    flagged = np.zeros(n, dtype=bool)
    warnings = []
    for _ in range(5):
        fit, idn, _ = _fit(model, data.subset(use), theta0, seeds[use])
        e_all, _, _, ok_all = ms.residuals(model, data, fit.theta, seeds, jacobian=False)
        sigma_r = sv.robust_sigma(e_all[use], idn.k)
        new = ~ok_all | (np.linalg.norm(e_all, axis=1) > sv.K_OUTLIER * sigma_r)
        if np.array_equal(new, flagged):
            break
        if n - new.sum() < max(MIN_POSES, (n + 1) // 2):
            warnings.append(
                f"{int(new.sum())} of {n} poses exceed {sv.K_OUTLIER:g} sigma: too many to drop; "
                "the fit keeps every pose (is the data consistent with the geometry?)"
            )
            use[:] = True
            fit, idn, _ = _fit(model, data, theta0, seeds)
            e_all, _, _, ok_all = ms.residuals(model, data, fit.theta, seeds, jacobian=False)
            sigma_r = sv.robust_sigma(e_all, idn.k)
            flagged = ~ok_all | (np.linalg.norm(e_all, axis=1) > sv.K_OUTLIER * sigma_r)
            break
        flagged = new
        use = ~flagged
    else:  # the flags kept changing: the fit of the last flags
        fit, idn, _ = _fit(model, data.subset(use), theta0, seeds[use])
        e_all, _, _, _ = ms.residuals(model, data, fit.theta, seeds, jacobian=False)
    return fit, idn, use, flagged, sigma_r, warnings


def _identifiability(model, idn, target_k: int, theta0, seeds_used) -> dict:
    """What the data identify (the report's Identifiability section)."""
    return {
        "column_scaling": "unit 2-norm columns (J D^-1, D = column norms at the nominal parameters)",
        "threshold": sv.TAU,
        "identified": idn.k,
        "identifiable": target_k,
        "partial": idn.k < target_k,
        "parameters": ms.N_PARAMS,
        "singular_values_relative": [float(s) for s in idn.relative],
        "condition_number": idn.condition_all,
        "condition_number_identified": idn.condition_identified,
        "unidentified": [_combo(idn, j) for j in idn.unidentified()],
        "weakest_identified": _combo(idn, idn.k - 1) if idn.k else None,
        "unidentified_share_of": named_shares(idn),
        "leg_angle_to_radial_link_deg": leg_angles(model, theta0, seeds_used),
    }


def _parameters(theta0, theta, std, idn) -> list:
    """Each parameter: nominal, estimate, change, std, and whether it takes part in an unidentified
    combination."""
    return [
        {
            "name": nm,
            "nominal": float(a),
            "estimate": float(b),
            "change": float(b - a),
            "std": float(s),
            "in_unidentified": bool(u),
        }
        for nm, a, b, s, u in zip(ms.NAMES, theta0, theta, std, _involved(idn))
    ]


def _outliers(data: ms.Data, e_all, flagged, sigma_r: float) -> list:
    """The flagged poses with their line in the data and residual (None where the kinematics failed)."""
    return [
        {
            "pose": int(k) + 1,
            "line": data.line(int(k)),
            "residual": float(np.linalg.norm(e_all[k])) if np.all(np.isfinite(e_all[k])) else None,
            "sigmas": float(np.linalg.norm(e_all[k]) / sigma_r) if np.all(np.isfinite(e_all[k])) else None,
        }
        for k in np.flatnonzero(flagged)
    ]


def _require(k: int, target_k: int, n: int, allow_partial: bool) -> None:
    if k < target_k and not allow_partial:
        raise NotIdentified(
            f"{n} distinct pose{'s' if n != 1 else ''} identif{'y' if n != 1 else 'ies'} {k} of "
            f"{target_k} combinations; `calibrate --suggest` proposes poses "
            "(or --allow-partial keeps the others at their nominal values)"
        )


def compare_truth(model, theta0, theta, truth: Geometry, t, idn: sv.Identification) -> dict:
    """Against a known geometry (the --simulate truth): parameter errors, split into the part in
    the identified subspace and the part along the unidentified combinations (orthogonal in the
    scaled coordinates), and the target's position predicted from the true readings on a
    workspace grid (inset 2 %)."""
    from .design import candidates

    theta_t = ms.theta_of(truth)
    P = candidates(truth, GRID)
    q = model.readings(P, theta_t)
    m_true = model.evaluate(P, theta_t, t)["m"]
    out = {
        "parameter_error": {nm: float(v) for nm, v in zip(ms.NAMES, theta - theta_t)},
        "nominal_parameter_error": {nm: float(v) for nm, v in zip(ms.NAMES, theta0 - theta_t)},
        "grid": list(GRID),
    }
    for label, th in (("calibrated", theta), ("nominal", theta0)):
        p, ok = model.direct(q, th, P)
        e = model.evaluate(p, th, t)["m"] - m_true
        out[f"{label}_grid_rms"] = sv.rms(e[ok])
        out[f"{label}_grid_max"] = sv.max_norm(e[ok])
    err = theta - theta_t
    zeta = idn.scale * err
    ident = (idn.V[: idn.k].T @ (idn.V[: idn.k] @ zeta)) / idn.scale
    out["max_parameter_error_identified_part"] = float(np.max(np.abs(ident)))
    out["max_parameter_error_unidentified_part"] = float(np.max(np.abs(err - ident)))
    out["max_parameter_error"] = float(np.max(np.abs(err)))
    out["rms_parameter_error"] = float(np.sqrt(np.mean(err * err)))
    out["max_nominal_parameter_error"] = float(np.max(np.abs(theta0 - theta_t)))
    return out
