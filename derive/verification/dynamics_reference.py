"""What a dynamics kernel must return for one call, from the second formulation
(:class:`derive.dynamics.reference.DynamicsReference`): the outputs, their scales and kappa (the
rules: :mod:`derive.verification.dynamics`), and the status with whether it is decided beyond
rounding.  Shared by the verification and the firmware harness's vectors."""
from __future__ import annotations

import mpmath

from ..dynamics.reference import DIGITS, DynamicsReference
from ..kernels.tool_references import box_margin, limit_margin
from ..status import Status

_REFERENCES: dict = {}


def reference(geo) -> DynamicsReference:
    """The geometry's second formulation, made once."""
    if geo.sha256 not in _REFERENCES:
        _REFERENCES[geo.sha256] = DynamicsReference(geo)
    return _REFERENCES[geo.sha256]


def status(geo, s, u: float) -> tuple[int, bool]:
    """(the status a correct kernel returns at state s, whether it is decided beyond rounding)."""
    inside, margin = box_margin(geo, s[:3])
    if geo.wrist:
        ok, gap = limit_margin(geo, s[3:])
        inside, margin = inside and ok, min(margin, gap)
    return (Status.OK if inside else Status.OUTSIDE_WORKSPACE), margin > 1e3 * u


def _cond(A) -> mpmath.mpf:
    return mpmath.mnorm(A, "inf") * mpmath.mnorm(mpmath.inverse(A), "inf")


def expected(ref: DynamicsReference, name: str, args: dict):
    """(flat reference outputs, elementwise scales, kappa) of one call."""
    s = [float(c) for c in args["s"]]
    n = ref.n
    with mpmath.workdps(DIGITS):
        if name == "inertia_matrix":
            Mm = ref.inertia_matrix(s)
            mag = ref.last_magnitude
            # |J_i . J_j| <= |J_i| |J_j|: sqrt(mag_ii mag_jj) bounds the size of an entry's terms
            return [Mm[i, j] for i in range(3 + n) for j in range(3 + n)], \
                [mag[i, j] + mpmath.sqrt(mag[i, i] * mag[j, j]) for i in range(3 + n) for j in range(3 + n)], 1
        sd = [float(c) for c in args["s_dot"]] if "s_dot" in args else [0.0] * (3 + n)
        if name == "forward_dynamics":
            tau = [float(c) for c in args["tau"]]
            out = ref.forward_dynamics(s, sd, tau)
            h, jinv, qdot = ref.generalized(s, sd, [0.0] * (3 + n))
            hmag = list(ref.last_magnitude)
            fr = ref.friction(qdot)
            Ji_abs = mpmath.matrix([[abs(jinv[i, j]) for j in range(3)] for i in range(3)])
            applied = list(Ji_abs.T * mpmath.matrix([abs(t) + abs(f) for t, f in zip(tau[:3], fr[:3])])) + \
                [abs(t) + abs(f) for t, f in zip(tau[3:], fr[3:])]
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
        scales = [sum(abs(J[j, i]) * mag[j] for j in range(3)) + abs(fr[i]) for i in range(3)] + \
            [mag[3 + j] + abs(fr[3 + j]) for j in range(n)]
        return out, _groupwise(scales, n), _cond(jinv)


def _groupwise(scales, n):
    """The legs' entries scaled by the largest of them, the wrist's likewise (an entry whose terms
    vanish, as a torque about an axis through a body's centre of mass, still rounds like its group)."""
    legs, wrist = max(scales[:3]), max(scales[3:], default=0)
    # nothing summed (no gravity, at rest): the result is 0, and the error absolute
    return [legs or 1] * 3 + [wrist or 1] * n


