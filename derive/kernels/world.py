"""The world angles of a machine with a wrist (LinuxCNC's A, B, C): the rotation they name and,
back, the angles of a rotation kept continuous with the previous ones.  Built as straight-line
programs for a geometry with a ``[wrist]``.

* world_rotation: a three-axis wrist: R = Rz(C) Ry(B) Rx(A), A, B, C in degrees (frame 0's
  axes, A first); a two-axis head: R = Ry(B) Rx(A), whose last column is the tool axis
  (sin B cos A, -sin A, cos B cos A).
* world_angles: the inverse.  A wrist: A = atan2(R21, R22), B = atan2(-R20, cb), C =
  atan2(R10, R00), cb = |(R00, R10)|; a head, from the tool axis a = R e_z: A = atan2(-a_y,
  |(a_x, a_z)|), B = atan2(a_x, a_z).  Each angle is reported as the representative nearest its
  previous value (prev + the remainder of angle - prev modulo 360, :data:`ir.NEAREST`), and of the
  two solutions, (A, B, C) and (A + 180, 180 - B, C + 180) (a head: (A, B) and (180 - A, B + 180)),
  the one nearer prev (the sum of squared differences; the first on a tie).  Where cb (a head:
  |(a_x, a_z)|) is at most :data:`GIMBAL` the angles are degenerate: a wrist keeps A at prev's
  (0 without prev) and completes C from A - C (B = 90) or A + C (B = -90); a head keeps B.
  Without prev (NULL) each angle is its principal value and the first solution is taken.
"""

from __future__ import annotations

import math
from typing import Any

import sympy as sp

from ..conventions.status import Status
from .builder import Builder
from .ir import ATAN2, NEAREST, ORTHONORMAL_TOL, Arg, Cond, Kernel, finite, present, select, symbols_of

DEG_PER_RAD = sp.Float(180.0 / math.pi, 17)
RAD_PER_DEG = sp.Float(math.pi / 180.0, 17)
GIMBAL = sp.Float(1e-9, 17)  # below this cos B (a head: the tool axis's |(a_x, a_z)|) the angles are degenerate
HALF = sp.Float(180.0, 17)
TURN = sp.Float(360.0, 17)
INV_TURN = sp.Float(1.0 / 360.0, 17)

R_DOC = "rotation matrix, row-major (frame 0)"


def applies(geo: Any) -> bool:
    """The world angles exist for a [wrist] (a three-axis wrist: A, B, C; a two-axis head: A, B)."""
    return geo.wrist is not None


def _letters(b: Builder) -> str:
    return "ABC" if len(b.geo.wrist or ()) == 3 else "AB"


def _angles_doc(letters: str) -> str:
    return "world angles {" + ", ".join(letters) + "} (deg)"


def world_rotation(b: Builder) -> Kernel:
    letters = _letters(b)
    n = len(letters)
    ang = symbols_of("angle", n)
    form = "Rz(C) Ry(B) Rx(A)" if n == 3 else "Ry(B) Rx(A) (its last column the tool axis)"
    k = Kernel(
        "world_rotation",
        f"The rotation of the world angles: R = {form}",
        "",
        [Arg("angles", ang, _angles_doc(letters), (n,))],
        notes=("INVALID_INPUT: NaN/inf.",),
    )
    k.require(finite(*ang), Status.INVALID_INPUT, "the angles must be finite")
    cs = []
    for j, a in enumerate(ang):
        t = k.let(f"t{j}", a * RAD_PER_DEG)
        cs.append((k.let(f"c{j}", sp.cos(t)), k.let(f"s{j}", sp.sin(t))))
    (ca, sa), (cb, sb) = cs[0], cs[1]
    cc, sc = cs[2] if n == 3 else (sp.Integer(1), sp.Integer(0))
    rows = [
        [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
        [-sb, cb * sa, cb * ca],
    ]
    k.output("R", [e for row in rows for e in row], R_DOC, (3, 3))
    return k


def _near(k: Kernel, tag: str, angle: Any, prev: Any, has_prev: Any) -> Any:
    """angle plus the multiple of 360 nearest prev: prev + (angle - prev) - 360 nearest((angle -
    prev) / 360); angle itself without prev."""
    x = k.let(f"{tag}_x", angle - prev)
    y = k.let(f"{tag}_y", x * INV_TURN)
    m = k.let(f"{tag}_n", NEAREST(y))
    return k.let(f"{tag}_r", select(has_prev > 0, prev + (x - TURN * m), angle))


def _pick(k: Kernel, one: Any, two: Any, prev: Any, has_prev: Any) -> Any:
    """1 where ``two`` lies nearer prev than ``one`` (sum of squares), 0 on a tie or without prev."""
    d1 = k.let("dist1", sum((u - p) ** 2 for u, p in zip(one, prev)))
    d2 = k.let("dist2", sum((u - p) ** 2 for u, p in zip(two, prev)))
    return k.let("second", select(has_prev > 0, select(d2 < d1, 1, 0), 0))


def world_angles(b: Builder) -> Kernel:
    letters = _letters(b)
    n = len(letters)
    rs = tuple(sp.Symbol(f"R{i}{j}", real=True) for i in range(3) for j in range(3))
    prev = symbols_of("prev", n)
    has_prev = present("prev")
    if n == 3:
        solutions = "(A, B, C) and (A + 180, 180 - B, C + 180)"
        degenerate = "cos B <= 1e-9: A is prev's (0 with prev NULL), C from A -+ C"
    else:
        solutions = "(A, B) and (180 - A, B + 180)"
        degenerate = "the tool axis within 1e-9 of frame 0's y axis: A = -+90, B is prev's (0 with prev NULL)"
    k = Kernel(
        "world_angles",
        "The world angles of a rotation, continuous with the previous ones",
        "",
        [
            Arg("R", rs, R_DOC, (3, 3)),
            Arg("prev", prev, "the previous world angles (deg), or NULL", (n,), optional=True),
        ],
        notes=(
            "Each angle the representative nearest prev's (mod 360); of the two solutions",
            f"{solutions} the one nearer prev (sum of squares; the first on a tie or with prev NULL);",
            f"degenerate where {degenerate}.",
            "INVALID_INPUT: NaN/inf in R or prev; R not orthonormal (max |R^T R - I| > {NAME}_ORTHONORMAL_TOL)",
            "or det R <= 0.",
        ),
    )
    k.require(finite(*rs), Status.INVALID_INPUT, "R must be finite")
    k.require(finite(*prev), Status.INVALID_INPUT, "prev must be finite (NULL reads as zeros)")
    R = sp.Matrix(3, 3, rs)
    gram = R.T * R - sp.eye(3)
    for i in range(3):
        for j in range(i, 3):
            g = k.let(f"gram{i}{j}", gram[i, j])
            k.require(
                [Cond(g, "<=", ORTHONORMAL_TOL), Cond(g, ">=", -ORTHONORMAL_TOL)],
                Status.INVALID_INPUT,
                "R is not orthonormal",
            )
    k.require([Cond(k.let("det", R.det()), ">")], Status.INVALID_INPUT, "R is a reflection")
    out = (_wrist_angles if n == 3 else _head_angles)(k, R, prev, has_prev)
    k.output("angles", out, _angles_doc(letters), (n,))
    return k


def _wrist_angles(k: Kernel, R: Any, prev: Any, has_prev: Any) -> Any:
    cb = k.let("cb", sp.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2))
    a = k.let("a", ATAN2(R[2, 1], R[2, 2]) * DEG_PER_RAD)
    b = k.let("b", ATAN2(-R[2, 0], cb) * DEG_PER_RAD)
    c = k.let("c", ATAN2(R[1, 0], R[0, 0]) * DEG_PER_RAD)
    one = [_near(k, f"one{j}", v, prev[j], has_prev) for j, v in enumerate((a, b, c))]
    two = [_near(k, f"two{j}", v, prev[j], has_prev) for j, v in enumerate((a + HALF, HALF - b, c + HALF))]
    second = _pick(k, one, two, prev, has_prev)
    # B = +-90: R determines only A - C (B = 90) or A + C (B = -90); A stays
    a_kept = k.let("a_kept", select(has_prev > 0, prev[0], 0))
    up = k.let("up", select(-R[2, 0] > 0, 1, 0))
    mix = k.let("mix", select(up > 0, ATAN2(R[0, 1], R[1, 1]), ATAN2(-R[0, 1], R[1, 1])) * DEG_PER_RAD)
    b_deg = _near(k, "degb", select(up > 0, sp.Integer(90), sp.Integer(-90)), prev[1], has_prev)
    c_deg = _near(k, "degc", select(up > 0, a_kept - mix, mix - a_kept), prev[2], has_prev)
    regular = k.let("regular", select(cb > GIMBAL, 1, 0))
    degenerate = (a_kept, b_deg, c_deg)
    return [
        k.let(f"angle{j}", select(regular > 0, select(second > 0, two[j], one[j]), degenerate[j])) for j in range(3)
    ]


def _head_angles(k: Kernel, R: Any, prev: Any, has_prev: Any) -> Any:
    ch = k.let("ch", sp.sqrt(R[0, 2] ** 2 + R[2, 2] ** 2))  # the tool axis is R's last column
    a = k.let("a", ATAN2(-R[1, 2], ch) * DEG_PER_RAD)
    b = k.let("b", ATAN2(R[0, 2], R[2, 2]) * DEG_PER_RAD)
    one = [_near(k, f"one{j}", v, prev[j], has_prev) for j, v in enumerate((a, b))]
    two = [_near(k, f"two{j}", v, prev[j], has_prev) for j, v in enumerate((HALF - a, b + HALF))]
    second = _pick(k, one, two, prev, has_prev)
    # the tool axis along frame 0's y axis: A = -+90, B undetermined; B stays
    a_deg = _near(k, "dega", select(R[1, 2] < 0, sp.Integer(90), sp.Integer(-90)), prev[0], has_prev)
    b_kept = k.let("b_kept", select(has_prev > 0, prev[1], 0))
    regular = k.let("regular", select(ch > GIMBAL, 1, 0))
    degenerate = (a_deg, b_kept)
    return [
        k.let(f"angle{j}", select(regular > 0, select(second > 0, two[j], one[j]), degenerate[j])) for j in range(2)
    ]
