"""What the world-angle kernels must compute, in mpmath (the rules of :mod:`derive.kernels.world`
evaluated at 40 digits, at the very inputs a kernel received).

Each function takes ``mref`` (the machine in mpmath; only its geometry is read: a three- or a
two-axis wrist), ``args`` (the call's arguments as lists of floats, None for an absent prev) and
the precision, and returns a :class:`derive.kernels.tool_references.Outcome`.

* kappa is 1: world_rotation evaluates sines and cosines of the given angles, world_angles atan2
  of the given entries; the error is that of the final sums.
* scales: the rotation's entries 1 + |angle| (rad; the conversion from degrees rounds the angle
  relative to its size); an angle 360 + |angle| + |prev| (deg: it is prev + the remainder of
  angle - prev, a sum of those sizes).
* world_angles makes three decisions with a threshold: degenerate or not (cb against GIMBAL),
  the solution nearer prev, and each angle's turns (the remainder's tie).  A call within
  AMBIGUOUS u of one (scaled) counts for neither values nor status (``decided`` False).
"""

from __future__ import annotations

from typing import Any

import mpmath

from ..conventions.status import Status
from ..conventions.tolerances import UNIT_ROUNDOFF
from .ir import TOLERANCES
from .tool_references import AMBIGUOUS, Outcome

GIMBAL = mpmath.mpf("1e-9")  # as world.GIMBAL


def _axes(mref: Any) -> int:
    return 3 if len(mref.machine.geo.wrist) == 3 else 2


def rotation_of(angles_deg: Any) -> Any:
    """Rz(C) Ry(B) Rx(A) (C = 0 for two angles) in mpmath, row-major."""
    a, b = (mpmath.radians(mpmath.mpf(v)) for v in angles_deg[:2])
    c = mpmath.radians(mpmath.mpf(angles_deg[2])) if len(angles_deg) == 3 else mpmath.mpf(0)
    sa, ca, sb, cb, sc, cc = mpmath.sin(a), mpmath.cos(a), mpmath.sin(b), mpmath.cos(b), mpmath.sin(c), mpmath.cos(c)
    return [
        cc * cb,
        cc * sb * sa - sc * ca,
        cc * sb * ca + sc * sa,
        sc * cb,
        sc * sb * sa + cc * ca,
        sc * sb * ca - cc * sa,
        -sb,
        cb * sa,
        cb * ca,
    ]


def world_rotation(mref: Any, args: Any, precision: Any) -> Any:
    with mpmath.workdps(40):
        ang = args["angles"]
        R = rotation_of(ang)
        scale = 1.0 + max(abs(float(mpmath.radians(v))) for v in ang)
        return Outcome([R], [[scale] * 9], 1.0, Status.OK, True)


def _near(angle: Any, prev: Any) -> Any:
    """(angle + the multiple of 360 nearest prev, the distance (deg) of angle - prev from a tie)."""
    if prev is None:
        return angle, mpmath.inf
    y = (angle - prev) / 360
    m = mpmath.nint(y)
    return angle - 360 * m, 360 * abs(abs(y - m) - mpmath.mpf(0.5))


def _orthonormal(R: Any, tol: Any) -> Any:
    """(orthonormal with det > 0, the distance of max |R^T R - I| from tol)."""
    M = mpmath.matrix([R[0:3], R[3:6], R[6:9]])
    G = M.T * M - mpmath.eye(3)
    worst = max(abs(G[i, j]) for i in range(3) for j in range(3))
    return worst <= tol and mpmath.det(M) > 0, abs(worst - tol)


def world_angles(mref: Any, args: Any, precision: Any) -> Any:
    u = UNIT_ROUNDOFF[precision]
    n = _axes(mref)
    with mpmath.workdps(40):
        R = [mpmath.mpf(v) for v in args["R"]]
        prev = None if args.get("prev") is None else [mpmath.mpf(v) for v in args["prev"]]
        ok, gap = _orthonormal(R, mpmath.mpf(TOLERANCES[precision]["ORTHONORMAL_TOL"]))
        if not ok:
            return Outcome(None, None, 1.0, Status.INVALID_INPUT, gap > AMBIGUOUS * u)
        deg = mpmath.degrees
        if n == 3:
            g = mpmath.sqrt(R[0] ** 2 + R[3] ** 2)
            principal = (deg(mpmath.atan2(R[7], R[8])), deg(mpmath.atan2(-R[6], g)), deg(mpmath.atan2(R[3], R[0])))
            other = (principal[0] + 180, 180 - principal[1], principal[2] + 180)
        else:
            g = mpmath.sqrt(R[2] ** 2 + R[8] ** 2)
            principal = (deg(mpmath.atan2(-R[5], g)), deg(mpmath.atan2(R[2], R[8])))  # type: ignore[assignment]
            other = (180 - principal[0], principal[1] + 180)  # type: ignore[assignment]
        ties = []  # (distance from a decision's threshold, its scale in units of size)
        gimbal = abs(g - GIMBAL)
        if g > GIMBAL:
            cands = []
            for sol in (principal, other):
                near = [_near(v, None if prev is None else prev[j]) for j, v in enumerate(sol)]
                ties += [t for _, t in near]
                cands.append([v for v, _ in near])
            if prev is None:
                out = cands[0]
            else:
                d1, d2 = (sum((v - p) ** 2 for v, p in zip(c, prev)) for c in cands)
                ties.append(abs(d1 - d2) / (360 + max(abs(p) for p in prev)))
                out = cands[1] if d2 < d1 else cands[0]
        else:
            if n == 3:
                up = -R[6] > 0
                a = prev[0] if prev is not None else mpmath.mpf(0)
                mix = deg(mpmath.atan2(R[1], R[4]) if up else mpmath.atan2(-R[1], R[4]))
                b, tb = _near(mpmath.mpf(90 if up else -90), None if prev is None else prev[1])
                c, tc = _near(a - mix if up else mix - a, None if prev is None else prev[2])
                out, ties = [a, b, c], ties + [tb, tc]
            else:
                a, ta = _near(mpmath.mpf(90 if R[5] < 0 else -90), None if prev is None else prev[0])
                out, ties = [a, prev[1] if prev is not None else mpmath.mpf(0)], ties + [ta]
        size = 360 + max(abs(v) for v in list(out) + (prev or []))
        # the turns' and the solutions' ties (deg, deg^2 / deg) against the angles' size, the gimbal
        # test (an entry of R) against 1
        decided = gimbal > AMBIGUOUS * u and all(t > AMBIGUOUS * u * size for t in ties)
        return Outcome([out], [[float(size)] * n], 1.0, Status.OK, gap > AMBIGUOUS * u, decided)
