"""What the whole machine's kernels must compute, in mpmath: the reference outputs of tool_pose,
tool_ik and tool_jacobian at the very inputs a kernel received, with their scales, kappa, the
status a correct kernel returns and whether that status (and, for tool_ik, the values) is decided
beyond rounding.

Each function takes ``mref``, the machine evaluated in mpmath (:class:`derive.machine.MachineReference`),
``args`` (the call's arguments as lists of floats, None for an absent optional input) and the
precision, and returns an :class:`Outcome`.  The rules are those of the generated code and of
:class:`derive.machine.numpy_reference.NumpyMachine`, evaluated here on the exact branches:

* tool_ik reports each angle as ref + wrap(theta - ref), shifted into its limits, and chooses a
  branch; each of those is a decision with a threshold.  A decision within ``AMBIGUOUS`` u kappa
  (times the size of the angle) of its threshold could go either way after rounding: the point
  then counts for neither the status nor the values (``decided`` False).  Random test points meet
  one with probability of the order of that width (below 1e-9 in double).
* kappa: 1 for tool_pose; cond_inf(J^-1) for tool_jacobian (it inverts J^-1, as jacobian);
  1/s for tool_ik away from the wrist singularity (s = |w_1 x v| / |v|: theta_1 and theta_3 move
  by |dT| / s), 1 on the singular branch.
* scales: positions sum lengths of the size |p| + |h| + |t0 - c| (the tool point) or
  |P| + |q| (the legs from the tool point); angles of the size pi + |angle| (a reported angle is
  ref + wrap(...) + 2 pi k); rotation entries and Jacobian blocks their own size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mpmath

from ..conventions.status import Status
from ..conventions.tolerances import UNIT_ROUNDOFF
from ..geometry import Geometry
from .ir import TOLERANCES

AMBIGUOUS = 2.0**7  # decisions within the error bound (u kappa, scaled) of a threshold: not judged


@dataclass
class Outcome:
    refs: list[Any] | None  # one flat list per output argument (None: outputs untouched)
    scales: list[Any] | None
    kappa: float
    status: int
    strict: bool  # the status is decided beyond rounding
    decided: bool = True  # the values are decided (tool_ik: every choice beyond rounding)


def _tol(precision: str, key: str) -> float:
    return float(TOLERANCES[precision][key])


def _norm(v: Any) -> Any:
    return max(abs(c) for c in v)


def box_margin(geo: Geometry, p: Any) -> tuple[bool, float]:
    """p inside the workspace box, and the relative margin to its nearest bound (as the parallel
    kernels' reference does on x)."""
    X, Y, Z = (mpmath.mpf(c) for c in p)
    rho = mpmath.sqrt(X * X + Z * Z)
    x = (mpmath.sqrt(X * X + Y * Y + Z * Z), mpmath.atan2(X, Z), mpmath.atan2(Y, rho))
    margins = []
    for v, (lo, hi), s in (
        (x[0], geo.r_range, geo.r_range[1]),
        (x[1], geo.alpha_range, 1.0),
        (x[2], geo.beta_range, 1.0),
    ):
        margins.append(min(float(v - lo), float(hi - v)) / s)
    return min(margins) >= 0, min(abs(m) for m in margins)


def limit_margin(geo: Geometry, theta: Any) -> tuple[bool, float]:
    """Every wrist angle (as given) within its limits, and the margin (rad) to the nearest limit."""
    margins = [min(float(t - lo), float(hi - t)) for t, (lo, hi) in zip(theta, (a.limits for a in geo.wrist or ()))]
    return all(m >= 0 for m in margins), min((abs(m) for m in margins), default=float("inf"))


def _frame_scale(mref: Any, p: Any) -> float:
    m = mref.machine
    centre = float(m.h) if m.n else 0.0
    reach = max(abs(float(m.t0[i] - (m.c[i] if m.n else 0))) for i in range(3))
    return float(_norm(p)) + abs(centre) + reach


def tool_pose(mref: Any, args: Any, precision: str) -> Outcome:
    p, theta = args["p"], args.get("theta") or []
    T = mref.tool_pose(p, theta)
    u = UNIT_ROUNDOFF[precision]
    inside, margin = box_margin(mref.machine.geo, p)
    fits, lim = limit_margin(mref.machine.geo, theta) if theta else (True, float("inf"))
    ok = inside and fits
    strict = margin > 1e3 * u and lim > 1e3 * u
    scales = [[_frame_scale(mref, p)] * 3 + [1.0] * 9]
    return Outcome([T], scales, 1.0, Status.OK if ok else Status.OUTSIDE_WORKSPACE, strict)


def tool_jacobian(mref: Any, args: Any, precision: str) -> Outcome:
    m = mref.machine
    p, theta = args["p"], args["theta"]
    u = UNIT_ROUNDOFF[precision]
    full, kappa = mref.tool_jacobian(p, theta)
    with mpmath.workdps(40):
        Ji = mref.jinv(p)
        ratio = abs(mpmath.det(Ji)) / mpmath.fprod(mpmath.norm(Ji[i, :], 2) for i in range(3))
    singular = ratio <= _tol(precision, "SINGULAR_TOL")
    inside, margin = box_margin(m.geo, p)
    fits, lim = limit_margin(m.geo, theta)
    T = mref.tool_pose(p, theta)
    lever = max(abs(T[i] - mpmath.mpf(p[i])) for i in range(3))  # |P - p|
    N = m.joints

    def block(rows: range, cols: range) -> Any:
        return max(abs(full[i, j]) for i in rows for j in cols)

    legs_v, legs_w = block(range(3), range(3)), block(range(3, 6), range(3))
    # v of the legs is J - [P - p]x (Omega J): the second term's size is |P - p| |Omega J|
    scale = {
        (0, 0): legs_v + 3 * lever * legs_w,
        (1, 0): legs_w,
        (0, 1): block(range(3), range(3, N)),
        (1, 1): block(range(3, 6), range(3, N)),
    }
    scales = [[float(scale[(i // 3, 0 if j < 3 else 1)]) for i in range(6) for j in range(N)]]
    status = Status.SINGULAR if singular else (Status.OK if inside and fits else Status.OUTSIDE_WORKSPACE)
    strict = margin > 1e3 * u and lim > 1e3 * u and abs(float(ratio) - _tol(precision, "SINGULAR_TOL")) > 1e3 * u
    refs = None if singular else [[full[i, j] for i in range(6) for j in range(N)]]
    return Outcome(refs, None if singular else scales, float(kappa), status, strict)


def p_of_pose(mref: Any, args: Any, precision: Any) -> Outcome:
    """p = W (|W| - h) / |W|, W = P - R_tool d; INVALID_INPUT where |W| <= max(h, 0).  Scale: the
    sizes summed into W (|P| + |d|) and h."""
    m = mref.machine
    u = UNIT_ROUNDOFF[precision]
    with mpmath.workdps(40):
        T = [mpmath.mpf(v) for v in args["T"]]
        h = mpmath.mpf(str(m.h.evalf(50)))
        d = [mpmath.mpf(str(e.evalf(50))) for e in m.R0.T * (m.t0 - m.c)]
        W = [T[i] - sum(T[3 + 3 * i + j] * d[j] for j in range(3)) for i in range(3)]
        w = mpmath.sqrt(sum(e * e for e in W))
        bound = max(h, 0)
        size = float(_norm(T[:3]) + _norm(d) + abs(h))
        strict = abs(w - bound) > AMBIGUOUS * u * size
        if w <= bound:
            return Outcome(None, None, 1.0, Status.INVALID_INPUT, strict)
        return Outcome([[e * (w - h) / w for e in W]], [[size] * 3], 1.0, Status.OK, strict)


# --- tool_ik ----------------------------------------------------------------------------------

TWO_PI = 2 * mpmath.pi


def wrap_with_margin(x: Any) -> tuple[Any, Any]:
    """x - 2 pi k in [-pi, pi) (the range of :func:`derive.geometry.wrap`, in mpmath), and the
    distance of x + pi from the nearest multiple of 2 pi."""
    y = (x + mpmath.pi) / TWO_PI
    return x - TWO_PI * mpmath.floor(y), abs(y - mpmath.nint(y)) * TWO_PI


def _circle_distance(a: Any, b: Any) -> Any:
    """|a - b| modulo 2 pi (the distance on the circle)."""
    return abs(wrap_with_margin(a - b)[0])


def _represent(th: Any, ref: Any, limits: Any) -> tuple[Any, ...]:
    """(reported angle, fits, margin of the value, margin of the fit) of one principal angle: the
    value's margin (rad) is the distance to the nearest decision that changes it (the wrap of
    th - ref, atan2's cut without ref, the turns into the limits), the fit's margin the distance of
    th, modulo 2 pi, to a limit (the fit does not depend on the turns)."""
    if ref is None:
        rep, near = th, mpmath.pi - abs(th)  # atan2's cut at +-pi
    else:
        d, near = wrap_with_margin(th - ref)
        rep = ref + d
    lo, hi = (mpmath.mpf(v) for v in limits)
    if rep < lo:
        k = mpmath.ceil((lo - rep) / TWO_PI)
    elif rep > hi:
        k = mpmath.floor((hi - rep) / TWO_PI)
    else:
        k = 0
    shifted = rep + TWO_PI * k
    fits = lo <= shifted <= hi
    near_fit = min(_circle_distance(th, lo), _circle_distance(th, hi))
    near = min(near, abs(rep - lo), abs(rep - hi), near_fit)
    return (shifted if fits else rep), fits, near, near_fit


def tool_ik(mref: Any, args: Any, precision: str) -> Outcome:
    m = mref.machine
    return _wrist_ik(mref, args, precision) if m.n else _rigid_ik(mref, args, precision)


def _checks_fail(mref: Any, checks: Any, precision: str) -> tuple[bool, bool]:
    """(some INVALID_INPUT check of tool_ik fails, one is within rounding of its threshold), with
    the tolerances of the precision as the kernel's macros set them."""
    u = UNIT_ROUNDOFF[precision]
    fail, near = False, False
    for c in mref.ik.checks:
        if c.op == "finite" or c.name == "singular":
            continue
        v = checks[c.name]
        if isinstance(v, mpmath.mpc) or mpmath.isnan(v):
            return True, False
        if c.name.startswith("orthonormal"):
            bound = mpmath.mpf(_tol(precision, "ORTHONORMAL_TOL"))
        elif c.name == "reach":
            bound = -mpmath.mpf(_tol(precision, "REACH_TOL"))
        else:
            bound = mpmath.mpf(float(c.bound))
        holds = {"abs<=": abs(v) <= bound, ">": v > bound, ">=": v >= bound}[c.op]
        fail |= not holds
        near |= abs((abs(v) if c.op == "abs<=" else v) - bound) < AMBIGUOUS * u * max(1, abs(bound))
    return fail, near


def _readings(geo: Geometry, lengths: Any) -> list[Any]:
    """The encoder readings |d_i| - o_i that tool_ik reports for the leg lengths (the [legs] offsets)."""
    return [q - mpmath.mpf(o) for q, o in zip(lengths, geo.leg_offsets)]


def _wrist_ik(mref: Any, args: Any, precision: str) -> Outcome:
    m = mref.machine
    u = UNIT_ROUNDOFF[precision]
    T, ref = args["T"], args.get("ref")
    parts = mref.tool_ik_parts(T)
    fail, near = _checks_fail(mref, parts["checks"], precision)
    if fail:
        return Outcome(None, None, 1.0, Status.INVALID_INPUT, not near, False)
    limits = [a.limits for a in m.geo.wrist]
    wref = None if ref is None else [mpmath.mpf(c) for c in ref[3:]]
    s = mpmath.sqrt(parts["checks"]["singular"])
    tol = _tol(precision, "SINGULAR_TOL")
    singular = s <= tol
    near_singular = abs(s - tol) < AMBIGUOUS * u
    kappa = 1.0 if singular else max(1.0, float(1 / s))
    size = mpmath.pi + (0 if wref is None else max(abs(c) for c in wref))
    eps = AMBIGUOUS * u * kappa * size
    lengths = parts["branches"][0][:3]
    legs = _readings(m.geo, lengths)
    if singular:
        free = 0 if wref is None else wref[0]
        js = mref.tool_ik_singular(T, free)
        lo, hi = (mpmath.mpf(v) for v in limits[0])
        angles, fits, margin = [free], [lo <= free <= hi], min(abs(free - lo), abs(free - hi))
        for j in range(1, m.n):
            out, fit, near_j, _ = _represent(js[3 + j], None if wref is None else wref[j], limits[j])
            angles.append(out)
            fits.append(fit)
            margin = min(margin, near_j)
        fit, decided = all(fits), margin > eps
    else:
        cands = []
        for br in parts["branches"]:
            outs, fits, value_margin, fit_margin, dist = [], [], mpmath.inf, mpmath.inf, 0
            for j in range(m.n):
                out, fit, near_j, near_fit = _represent(br[3 + j], None if wref is None else wref[j], limits[j])
                outs.append(out)
                fits.append(fit)
                value_margin, fit_margin = min(value_margin, near_j), min(fit_margin, near_fit)
                if wref is not None:
                    dist += wrap_with_margin(br[3 + j] - wref[j])[0] ** 2  # wrap's +-pi ambiguity leaves d^2 alike
            key = dist if wref is not None else -br[4]
            cut = mpmath.inf if wref is not None else mpmath.pi - abs(br[4])  # -theta_2 jumps at the cut
            cands.append((outs, all(fits), value_margin, min(fit_margin, cut), key))
        (op, fp, vp, fmp, kp), (om, fm, vm, fmm, km) = cands
        if fp != fm:
            minus = fm
        elif km != kp:
            minus = km < kp
        else:
            minus = parts["branches"][1][4] > parts["branches"][0][4]
        angles, fit = (om, fm) if minus else (op, fp)
        # decided: the values of the branch returned, both fits, and the keys' order when it counts
        key_gap = abs(km - kp) if fp == fm else mpmath.inf
        decided = (vm if minus else vp) > eps and min(fmp, fmm) > eps and key_gap > eps * (1 + 4 * size)
    inside, box = box_margin(m.geo, parts["p"])
    status = Status.SINGULAR if singular else (Status.OK if inside and fit else Status.OUTSIDE_WORKSPACE)
    decided = decided and not near_singular and not near
    strict = decided and box > 1e3 * u
    P = [mpmath.mpf(c) for c in T[:3]]
    scales = [[float(_norm(P) + _norm(lengths))] * 3 + [float(size + abs(a)) for a in angles]]
    return Outcome([list(legs) + angles], scales, kappa, status, strict, decided)


def _rigid_ik(mref: Any, args: Any, precision: str) -> Outcome:
    m = mref.machine
    u = UNIT_ROUNDOFF[precision]
    T = args["T"]
    parts = mref.tool_ik_parts(T)
    fail, near = _checks_fail(mref, parts["checks"], precision)
    if fail:
        return Outcome(None, None, 1.0, Status.INVALID_INPUT, not near, False)
    chosen, inside, margin = None, False, mpmath.inf
    for want_box in (True, False):
        for br in parts["branches"]:
            if not br["physical"]:
                continue
            ins, box = box_margin(m.geo, br["p"])
            margin = min(margin, box)
            if ins or not want_box:
                chosen, inside = br, ins
                break
        if chosen is not None:
            break
    if chosen is None:
        return Outcome(None, None, 1.0, Status.INVALID_INPUT, True, False)
    legs = _readings(m.geo, chosen["joints"])
    P = [mpmath.mpf(c) for c in T[:3]]
    scales = [[float(_norm(P) + _norm(chosen["joints"]))] * 3]
    decided = margin > 1e3 * u
    return Outcome([list(legs)], scales, 1.0, Status.OK if inside else Status.OUTSIDE_WORKSPACE, decided, decided)
