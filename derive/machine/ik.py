"""The closed-form inverse kinematics of the whole machine (steps 1-6 of the package docstring):
the wrist centre, the platform position from it, the legs, and the wrist angles by Paden-Kahan
subproblems, every branch explicit; and the rigid tool's four branches.  ``m`` is the
:class:`derive.machine.model.Machine`."""

from __future__ import annotations

import math
from typing import Any

import sympy as sp

from ..model import parallel as M
from .common import (
    INVALID_INPUT,
    ORTHONORMAL_TOL,
    REACH_TOL,
    SINGULAR,
    SINGULAR_TOL,
    T_IN,
    THETA_FREE,
    rodrigues,
    rotation_of,
    subproblem1,
    unit,
)
from .program import Branch, Check, InverseKinematics, Step


class _Steps:
    """The straight-line program being written: ``let`` appends a named step and returns its symbol."""

    def __init__(self):
        self.steps: list[Step] = []

    def let(self, name, expr, doc=""):
        sym = sp.Symbol(name, real=True)
        self.steps.append(Step(sym, sp.sympify(expr), doc))
        return sym

    def take(self) -> tuple:
        """The steps written since the last take."""
        out, self.steps = tuple(self.steps), []
        return out


def _target_checks(Rt) -> list[Check]:
    """T finite, its rotation orthonormal and proper."""
    checks = [Check("finite", sp.Matrix(T_IN), "finite", None, INVALID_INPUT, "T must be finite")]
    gram = Rt.T * Rt - sp.eye(3)
    for i in range(3):
        for j in range(i, 3):
            checks.append(
                Check(
                    f"orthonormal{i}{j}",
                    gram[i, j],
                    "abs<=",
                    ORTHONORMAL_TOL,
                    INVALID_INPUT,
                    "the rotation of T is not orthonormal",
                )
            )
    checks.append(Check("det", Rt.det(), ">", 0, INVALID_INPUT, "the rotation of T is a reflection"))
    return checks


def _platform(m, prog: _Steps, P, Rt, checks: list):
    """Steps 1-3: the wrist centre W, the platform's pose from it (p along W) and the legs.
    Returns (u, W, rho, r, p, R, legs) with u the axis that the wrist turns onto the target."""
    let = prog.let
    if m.n == 3:
        u = m.w[2]
        Wv = P - Rt * (m.R0inv * (m.t0 - m.c))
    else:
        u = m.R0[:, 2]
        ell = (m.t0 - m.c).dot(u) / u.dot(u)
        Wv = P - ell * Rt[:, 2]
    W = [let(f"W{i}", Wv[i], "wrist centre W (mm, frame 0)") for i in range(3)]
    rho2 = let("Wrho2", W[0] ** 2 + W[2] ** 2)
    n2 = let("Wn2", rho2 + W[1] ** 2)
    checks.append(Check("axis", rho2, ">", 0, INVALID_INPUT, "W on the y axis (alpha undefined)"))
    if m.h > 0:
        checks.append(Check("centre", n2, ">", m.h**2, INVALID_INPUT, "|W| <= h: no r > 0"))
    rho = let("Wrho", sp.sqrt(rho2))
    nW = let("Wn", sp.sqrt(n2))
    sa, ca = let("sa", W[0] / rho), let("ca", W[2] / rho)
    sb, cb = let("sb", W[1] / nW), let("cb", rho / nW)
    r = let("r", nW - m.h, "radial length |p| = |W| - h")
    p = (r * sa * cb, r * sb, r * ca * cb)
    R = rotation_of(sa, ca, sb, cb)
    Rs = sp.Matrix(3, 3, [let(f"R{i}{j}", R[i, j]) for i in range(3) for j in range(3)])
    legs = [m.model.Q[i].xreplace(M.TRIG).xreplace({M.r: r, M.sa: sa, M.ca: ca, M.sb: sb, M.cb: cb}) for i in range(3)]
    qs = [let(f"q{i}", sp.sqrt(nonnegative(let(f"Q{i}", Q))), "leg length (mm)") for i, Q in enumerate(legs)]
    return u, W, rho, r, p, Rs, qs


def _reach(m, prog: _Steps, u, Rs, Rt, checks: list):
    """Step 4: the axis v wanted in frame 3, the wrist's reach N and its singularity; the common
    part (a, b, g) of both regular branches' intermediate axis z = a w_1 + b w_2 +- g w_1 x w_2."""
    let, w = prog.let, m.w
    if m.n == 3:
        Qd_expr = Rs.T * Rt * m.R0inv
        Qd = sp.Matrix(3, 3, [let(f"Qd{i}{j}", Qd_expr[i, j]) for i in range(3) for j in range(3)])
        vv = Qd * w[2]
    else:
        Qd = None
        vv = Rs.T * Rt[:, 2]
    v = sp.Matrix(
        [let(f"v{i}", vv[i], "the last axis (n = 3) or tool axis (n = 2) wanted in frame 3") for i in range(3)]
    )
    c12 = w[0].dot(w[1])
    den = 1 - c12**2
    bu = w[1].dot(u)
    av = let("av", w[0].dot(v))
    a = let("a", (av - c12 * bu) / den)
    b = let("b", (bu - c12 * av) / den)
    cross = w[0].cross(v)
    x2 = let("x2", cross.dot(cross), "|w_1 x v|^2")
    # N = |u|^2 - |a w_1 + b w_2|^2, the squared out-of-plane part of z, written as
    # |w_1 x v|^2 - (z . e_2)^2 with e_2 the unit vector of the plane orthogonal to w_1: no
    # cancellation near the singularity (for orthogonal wrists N = |w_1 x v|^2 exactly)
    N = let("N", x2 - (bu - c12 * av) ** 2 / den, "reach: N >= 0")
    checks.append(Check("reach", N, ">=", -REACH_TOL, INVALID_INPUT, "the orientation is out of the wrist's reach"))
    s2 = let("s2", x2 / v.dot(v), "singularity: sin^2 of the angle between w_1 and v")
    checks.append(
        Check(
            "singular",
            s2,
            ">",
            SINGULAR_TOL**2,
            SINGULAR,
            "the first axis and the last (tool) axis are aligned: theta_1 undetermined",
        )
    )
    g = let("g", sp.sqrt(nonnegative(N) / den))
    return v, Qd, a, b, g


def _regular_branch(m, prog: _Steps, sign: int, u, v, Qd, a, b, g, ef, qs) -> Branch:
    """One of the two regular branches: z, then theta_2 and theta_1 by subproblem 1 (and theta_3)."""
    let, w = prog.let, m.w
    tag = "p" if sign > 0 else "m"
    zv = a * w[0] + b * w[1] + sign * g * w[0].cross(w[1])
    z = sp.Matrix([let(f"z{i}_{tag}", zv[i]) for i in range(3)])
    Y2, X2 = subproblem1(w[1], u, z)
    Y2, X2 = let(f"Y2_{tag}", Y2), let(f"X2_{tag}", X2)
    Y1, X1 = subproblem1(w[0], z, v)
    Y1, X1 = let(f"Y1_{tag}", Y1), let(f"X1_{tag}", X1)
    angles = [sp.atan2(Y1, X1), sp.atan2(Y2, X2)]
    if m.n == 3:
        # n1 = |z'| |v'| vanishes at the singularity, where this branch is not selected: the
        # guard keeps the division finite when both branches are computed and one selected
        n1 = let(f"n1_{tag}", sp.Piecewise((sp.sqrt(X1**2 + Y1**2), X1**2 + Y1**2 > 0), (1, True)))
        n2_ = let(f"n2_{tag}", sp.sqrt(X2**2 + Y2**2))
        rot1 = rodrigues(w[0], X1 / n1, Y1 / n1)
        rot2 = rodrigues(w[1], X2 / n2_, Y2 / n2_)
        angles.append(_theta3(let, tag, rot1, rot2, Qd, *ef))
    return Branch("+" if sign > 0 else "-", prog.take(), tuple(qs) + tuple(angles))


def _singular_branch(m, prog: _Steps, u, v, Qd, ef, qs) -> Branch:
    """theta_1 given (ref's), theta_2 by subproblem 1, theta_3 from M_3."""
    let, w = prog.let, m.w
    c1, s1 = let("c1_s", sp.cos(THETA_FREE)), let("s1_s", sp.sin(THETA_FREE))
    rot1 = rodrigues(w[0], c1, s1)
    v1e = rot1.T * v
    v1 = sp.Matrix([let(f"v1{i}_s", v1e[i]) for i in range(3)])
    Y2, X2 = subproblem1(w[1], u, v1)
    Y2, X2 = let("Y2_s", Y2), let("X2_s", X2)
    angles = [THETA_FREE, sp.atan2(Y2, X2)]
    if m.n == 3:
        n2_ = let("n2_s", sp.sqrt(X2**2 + Y2**2))
        rot2 = rodrigues(w[1], X2 / n2_, Y2 / n2_)
        angles.append(_theta3(let, "s", rot1, rot2, Qd, *ef))
    return Branch("singular", prog.take(), tuple(qs) + tuple(angles), THETA_FREE)


def wrist_ik(m) -> InverseKinematics:
    """tool_ik of a geometry with a [wrist], every branch explicit (see the package docstring)."""
    prog = _Steps()
    P = sp.Matrix(T_IN[0:3])
    Rt = sp.Matrix(3, 3, T_IN[3:12])
    checks = _target_checks(Rt)
    u, W, rho, r, p, Rs, qs = _platform(m, prog, P, Rt, checks)
    v, Qd, a, b, g = _reach(m, prog, u, Rs, Rt, checks)
    base = prog.take()
    ef = None
    if m.n == 3:
        e = unit(m.w[1] - m.w[1].dot(m.w[2]) * m.w[2])
        ef = (e, m.w[2].cross(e))
    branches = tuple(_regular_branch(m, prog, sign, u, v, Qd, a, b, g, ef, qs) for sign in (1, -1))
    singular = _singular_branch(m, prog, u, v, Qd, ef, qs)
    ws = box_conditions(m.geo, W, rho, r)
    return InverseKinematics(T_IN, base, tuple(checks), p, ws, branches, singular, m.n)


def _theta3(let, tag, rot1, rot2, Qd, e, f):
    m3e = rot2.T * (rot1.T * (Qd * e))
    m = sp.Matrix([let(f"m3{i}_{tag}", m3e[i]) for i in range(3)])
    return sp.atan2(f.dot(m), e.dot(m))


def nonnegative(x):
    """x where x > 0, else 0: the guard of a square root whose argument is a sum of squares (a leg,
    N for the orthogonal wrists) or may round below 0 only where the solution is singular
    (N >= -REACH_TOL): every branch is computed, and none may produce a NaN."""
    return sp.Piecewise((x, x > 0), (0, True))


def box_conditions(geo: Any, direction: Any, rho: Any, r: Any) -> tuple[Any, ...]:
    """The (r, alpha, beta) box as conditions on r and on a vector along p."""
    g = geo
    X, Y, Z = direction
    tan = lambda v: sp.Float(math.tan(v), 17)  # noqa: E731
    return (
        sp.Ge(r, sp.Float(g.r_range[0], 17)),
        sp.Le(r, sp.Float(g.r_range[1], 17)),
        sp.Gt(Z, 0),
        sp.Ge(X, tan(g.alpha_range[0]) * Z),
        sp.Le(X, tan(g.alpha_range[1]) * Z),
        sp.Ge(Y, tan(g.beta_range[0]) * rho),
        sp.Le(Y, tan(g.beta_range[1]) * rho),
    )


def rigid_ik(m) -> InverseKinematics:
    """tool_ik of a tool rigidly on the platform ([tool] without [wrist]): four branches."""
    steps: list[Step] = []

    def let(name, expr, doc=""):
        sym = sp.Symbol(name, real=True)
        steps.append(Step(sym, sp.sympify(expr), doc))
        return sym

    tx, ty, tz = m.t0
    Px, Py, Pz = T_IN[0:3]
    checks = [Check("finite", sp.Matrix(T_IN), "finite", None, INVALID_INPUT, "T must be finite")]
    S = let("S", Px**2 + Py**2 + Pz**2 - tx**2 - ty**2, "(r + t_z)^2")
    D = let("D", Px**2 + Pz**2 - tx**2)
    rhoP2 = let("rhoP2", Px**2 + Pz**2)
    checks += [
        Check("reach_r", S, ">=", 0, INVALID_INPUT, "|P|^2 < t_x^2 + t_y^2: out of reach"),
        Check("reach_beta", D, ">=", 0, INVALID_INPUT, "P_x^2 + P_z^2 < t_x^2: out of reach"),
        Check("axis", rhoP2, ">", 0, INVALID_INPUT, "P on the y axis"),
    ]
    rS, rD = let("rS", sp.sqrt(S)), let("rD", sp.sqrt(D))
    L = let("L", ty**2 + S, "t_y^2 + (r + t_z)^2")
    checks.append(Check("reach_L", L, ">", 0, INVALID_INPUT, "|P| = |t_x| with t_y = 0: beta undefined"))

    base = steps.copy()
    branches = []
    for eps in (1, -1):
        for kap in (-1, 1):
            steps.clear()
            tag = f"{'p' if eps > 0 else 'm'}{'p' if kap > 0 else 'm'}"
            s = eps * rS
            r = let(f"r_{tag}", s - tz)
            cb = let(f"cb_{tag}", (Py * ty - kap * s * rD) / L)
            sb = let(f"sb_{tag}", (Py * s + kap * ty * rD) / L)
            u3 = let(f"u3_{tag}", cb * s - sb * ty)
            ca = let(f"ca_{tag}", (Px * tx + Pz * u3) / rhoP2)
            sa = let(f"sa_{tag}", (Px * u3 - Pz * tx) / rhoP2)
            legs = [
                m.model.Q[i].xreplace(M.TRIG).xreplace({M.r: r, M.sa: sa, M.ca: ca, M.sb: sb, M.cb: cb})
                for i in range(3)
            ]
            qs = [let(f"q{i}_{tag}", sp.sqrt(nonnegative(let(f"Q{i}_{tag}", Q)))) for i, Q in enumerate(legs)]
            adm = (
                Check("r", r, ">", 0, INVALID_INPUT, "r > 0"),
                Check("cb", cb, ">", 0, INVALID_INPUT, "|beta| < 90 deg"),
                Check("ca", ca, ">", 0, INVALID_INPUT, "|alpha| < 90 deg"),
            )
            p = (r * sa * cb, r * sb, r * ca * cb)
            branches.append(
                Branch(f"eps={eps:+d},kappa={kap:+d}", tuple(steps), tuple(qs), None, adm, p, (r, sa, ca, sb, cb))
            )
    return InverseKinematics(T_IN, tuple(base), tuple(checks), None, (), tuple(branches), None, 0)
