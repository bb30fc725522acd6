"""What a dynamics kernel must return for one call, from the second formulation
(:class:`derive.dynamics.reference.DynamicsReference`): the outputs, their scales and kappa (the
rules: :mod:`derive.verification.dynamics`), and the status with whether it is decided beyond
rounding.  Shared by the verification and the firmware harness's vectors."""

from __future__ import annotations

import mpmath

from ..conventions.status import Status
from ..dynamics.reference import DIGITS, DynamicsReference
from ..kernels.tool_references import box_margin, limit_margin

_REFERENCES: dict = {}


def reference(geo) -> DynamicsReference:
    """The geometry's second formulation, made once."""
    if geo.sha256 not in _REFERENCES:
        _REFERENCES[geo.sha256] = DynamicsReference(geo)
    return _REFERENCES[geo.sha256]


def status(geo, s, u: float) -> tuple[int, bool]:
    """(the status a correct kernel returns at state s, whether it is decided beyond rounding)."""
    inside, margin = box_margin(geo, s[:3])
    if geo.wrist and len(s) > 3:
        ok, gap = limit_margin(geo, s[3:])
        inside, margin = inside and ok, min(margin, gap)
    return (Status.OK if inside else Status.OUTSIDE_WORKSPACE), margin > 1e3 * u


def _cond(A) -> mpmath.mpf:
    return mpmath.mnorm(A, "inf") * mpmath.mnorm(mpmath.inverse(A), "inf")


def state(args: dict) -> list:
    """The state a call's status depends on: s, or p for p_motion."""
    return [float(c) for c in (args["s"] if "s" in args else args["p"])]


def expected(ref: DynamicsReference, name: str, args: dict):
    """(flat reference outputs, elementwise scales, kappa) of one call (p_motion: p_dot, then p_ddot)."""
    if name == "p_motion":
        return _p_motion(ref, args)
    s = [float(c) for c in args["s"]]
    n = ref.n
    with mpmath.workdps(DIGITS):
        if name == "inertia_matrix":
            Mm = ref.inertia_matrix(s)
            mag = ref.last_magnitude
            # |J_i . J_j| <= |J_i| |J_j|: sqrt(mag_ii mag_jj) bounds the size of an entry's terms
            return (
                [Mm[i, j] for i in range(3 + n) for j in range(3 + n)],
                [mag[i, j] + mpmath.sqrt(mag[i, i] * mag[j, j]) for i in range(3 + n) for j in range(3 + n)],
                1,
            )
        sd = [float(c) for c in args["s_dot"]] if "s_dot" in args else [0.0] * (3 + n)
        if name == "forward_dynamics":
            tau = [float(c) for c in args["tau"]]
            out = ref.forward_dynamics(s, sd, tau)
            h, jinv, qdot = ref.generalized(s, sd, [0.0] * (3 + n))
            hmag = list(ref.last_magnitude)
            fr = ref.friction(qdot)
            Ji_abs = mpmath.matrix([[abs(jinv[i, j]) for j in range(3)] for i in range(3)])
            applied = list(Ji_abs.T * mpmath.matrix([abs(t) + abs(f) for t, f in zip(tau[:3], fr[:3])])) + [
                abs(t) + abs(f) for t, f in zip(tau[3:], fr[3:])
            ]
            Mm = ref.inertia_matrix(s)
            Minv = mpmath.inverse(Mm)
            rhs = [a + b for a, b in zip(applied, hmag)]
            size = [sum(abs(Minv[i, j]) * rhs[j] for j in range(3 + n)) for i in range(3 + n)]
            scales = [1000 * size[i] for i in range(3)] + size[3:]
            d = [1 / mpmath.sqrt(Mm[i, i]) for i in range(3 + n)]
            scaled = mpmath.matrix([[Mm[i, j] * d[i] * d[j] for j in range(3 + n)] for i in range(3 + n)])
            return out, _groupwise(scales, n), _cond(scaled) * _cond(jinv)
        sdd = [float(c) for c in args["s_ddot"]] if "s_ddot" in args else [0.0] * (3 + n)
        friction = name == "inverse_dynamics"
        out = ref.inverse_dynamics(s, sd, sdd, friction=friction)
        Q, jinv, qdot = ref.generalized(s, sd, sdd)
        mag = list(ref.last_magnitude)
        J = mpmath.inverse(jinv)
        fr = ref.friction(qdot) if friction else [0] * (3 + n)
        scales = [sum(abs(J[j, i]) * mag[j] for j in range(3)) + abs(fr[i]) for i in range(3)] + [
            mag[3 + j] + abs(fr[3 + j]) for j in range(n)
        ]
        return out, _groupwise(scales, n), _cond(jinv)


def _p_motion(ref: DynamicsReference, args: dict):
    """p_dot = J q_dot: scale |J| |q_dot|; p_ddot = M^-1 (q o q_ddot + q_dot o q_dot - p_dot^T H p_dot)
    (the kernel's sum): scale |J| (|q_ddot| + q_dot^2 / q + |a|), a the legs' accelerations at
    p_ddot = 0; normwise over the three, kappa cond_inf(J^-1) (both solve with J^-1)."""
    p, qd, qdd = ([float(c) for c in args[key]] for key in ("p", "q_dot", "q_ddot"))
    with mpmath.workdps(DIGITS):
        pd, pdd, jinv, a = ref.p_motion(p, qd, qdd)
        J = mpmath.inverse(jinv)
        q = ref.leg_lengths(p)
        terms = [abs(qdd[j]) + qd[j] ** 2 / q[j] + 1000 * abs(a[j]) for j in range(3)]
        s_pd = max(sum(abs(J[i, j]) * abs(qd[j]) for j in range(3)) for i in range(3))
        s_pdd = max(sum(abs(J[i, j]) * terms[j] for j in range(3)) for i in range(3))
        return pd + pdd, [s_pd or 1] * 3 + [s_pdd or 1] * 3, _cond(jinv)


def _groupwise(scales, n):
    """The legs' entries scaled by the largest of them, the wrist's likewise (an entry whose terms
    vanish, as a torque about an axis through a body's centre of mass, still rounds like its group)."""
    legs, wrist = max(scales[:3]), max(scales[3:], default=0)
    # nothing summed (no gravity, at rest): the result is 0, and the error absolute
    return [legs or 1] * 3 + [wrist or 1] * n
