"""The two regular wrist branches of tool_ik as one another's mirror image, where the geometry
makes them so.

The branches differ only in the sign of g in the intermediate axis z = a w_1 + b w_2 +- g w_1 x w_2
(:mod:`derive.machine.ik`).  For a wrist whose common part a w_1 + b w_2 drops out of an angle's
subproblem (b = 0 and w_1 . u = 0, as on the orthogonal roll-pitch-roll and A/C heads), that
angle's atan2 arguments (Y, X) on the minus branch are (s_Y Y, s_X X) of the plus branch's, with
fixed signs s_Y, s_X = +-1.  Then the minus branch's angle follows from the plus branch's without
its own steps, square roots, divisions or atan2:

    (+, +): theta          (-, +): -theta   (atan2 is odd in Y, in IEEE arithmetic too)
    (+, -): pi - theta for theta >= 0, else -pi - theta
    (-, -): theta - pi for theta > 0, else theta + pi

(in (-pi, pi], the principal value; at Y = 0 the value of an unsigned zero, as in mpmath).

Whether a sign pair holds is decided per geometry, as an identity in the shared steps' symbols
(those the geometry makes constant substituted): :func:`mirrored_angles` finds the pairs, and
:func:`mirror_identities` states each as a symbolic zero test for ``make check``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import sympy as sp

from .program import InverseKinematics

SIGNS = ((1, 1), (-1, 1), (1, -1), (-1, -1))


@dataclass(frozen=True)
class Mirror:
    """The minus branch's angle j: atan2(s_y Y, s_x X) with (Y, X) the plus branch's arguments."""

    joint: int  # index among the wrist angles
    s_y: int
    s_x: int


def _definitions(ik: InverseKinematics, branch: Any) -> dict[Any, Any]:
    """Each of the branch's step symbols as an expression of the shared steps' symbols, with the
    shared steps the geometry makes constant (e.g. b = 0) substituted."""
    full = {st.sym: st.expr for st in ik.steps if sp.sympify(st.expr).is_number}
    for st in branch.steps:
        full[st.sym] = sp.sympify(st.expr).xreplace(full)
    return full


def _arguments(ik: InverseKinematics, branch: Any) -> list[tuple[Any, Any]]:
    """(Y, X) of each wrist angle atan2(Y, X) of ``branch``, expanded in the shared symbols."""
    full = _definitions(ik, branch)
    out = []
    for angle in branch.joints[3:]:
        y, x = sp.sympify(angle).args
        out.append((sp.expand(y.xreplace(full)), sp.expand(x.xreplace(full))))
    return out


def mirrored_angles(ik: InverseKinematics) -> list[Mirror]:
    """The minus branch's wrist angles that are the plus branch's mirror image (module docstring)."""
    if ik.n == 0 or len(ik.branches) != 2:
        return []
    plus, minus = (_arguments(ik, br) for br in ik.branches)
    found = []
    for j, ((yp, xp), (ym, xm)) in enumerate(zip(plus, minus)):
        for s_y, s_x in SIGNS:
            if sp.expand(ym - s_y * yp) == 0 and sp.expand(xm - s_x * xp) == 0:
                found.append(Mirror(j, s_y, s_x))
                break
    return found


def mirror_differences(ik: InverseKinematics, mirrors: list[Mirror]) -> list[tuple[str, Any]]:
    """(what, expression that must vanish) per mirrored angle: Y_m - s_Y Y_p and X_m - s_X X_p."""
    plus, minus = (_arguments(ik, br) for br in ik.branches)
    out = []
    for mr in mirrors:
        (yp, xp), (ym, xm) = plus[mr.joint], minus[mr.joint]
        out.append((f"theta_{mr.joint + 1}: Y_- = {mr.s_y:+d} Y_+", ym - mr.s_y * yp))
        out.append((f"theta_{mr.joint + 1}: X_- = {mr.s_x:+d} X_+", xm - mr.s_x * xp))
    return out


def mirrored(theta: Any, mr: Mirror, select: Any, pi: Any = None) -> Any:
    """The minus branch's principal angle from the plus branch's ``theta`` (module docstring);
    ``select(cond, a, b)`` is the kernels' branch-free choice."""
    pi = sp.Float(math.pi, 17) if pi is None else pi
    if (mr.s_y, mr.s_x) == (1, 1):
        return theta
    if (mr.s_y, mr.s_x) == (-1, 1):
        return -theta
    if (mr.s_y, mr.s_x) == (1, -1):
        return select(theta >= 0, pi - theta, -pi - theta)
    return select(theta > 0, theta - pi, theta + pi)
