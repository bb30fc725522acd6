"""The SymPy derivation of the Tricept parallel structure: the one source of truth.

Everything here follows from the attachment points and the rotations; no formula of the
paper is typed in.  Names follow the paper: x = (r, alpha, beta) are the spherical
coordinates (mm, rad), p = (p_x, p_y, p_z) the position of O_3 in frame 0 (mm).

    R      = R_y(alpha) R_x(-beta)             orientation of frame 3, eq. (3)
    p      = r R e_z                            the radial link is the z axis of frame 3, eq. (2)
    d_i    = p + R b_i - a_i                    leg vectors
    Q_i    = d_i . d_i,  q_i = sqrt(Q_i)        inverse kinematics, eq. (4)
    JAinv  = dq/dx                              analytic inverse Jacobian, eq. (6)
    TA     = dx/dp                              eq. (9); here also as (dp/dx)^-1 in x
    Jinv   = JAinv TA                           geometric inverse Jacobian, eq. (8)
    J      = Jinv^-1,  f = Jinv^T tau           statics, eq. (11)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import sympy as sp

from ..geometry import Geometry, equilateral_points

r = sp.Symbol("r", positive=True)
alpha, beta = sp.symbols("alpha beta", real=True)
X = sp.Matrix([r, alpha, beta])
px, py, pz = sp.symbols("p_x p_y p_z", real=True)
P = sp.Matrix([px, py, pz])
a, b = sp.symbols("a b", positive=True)

# sin/cos of alpha and beta as plain symbols: the polynomial view used for reduction
sa, ca, sb, cb = sp.symbols("s_alpha c_alpha s_beta c_beta", real=True)
TRIG = {sp.sin(alpha): sa, sp.cos(alpha): ca, sp.sin(beta): sb, sp.cos(beta): cb}
UNTRIG = {v: k for k, v in TRIG.items()}


def rot_x(t):
    return sp.Matrix([[1, 0, 0], [0, sp.cos(t), -sp.sin(t)], [0, sp.sin(t), sp.cos(t)]])


def rot_y(t):
    return sp.Matrix([[sp.cos(t), 0, sp.sin(t)], [0, 1, 0], [-sp.sin(t), 0, sp.cos(t)]])


def pythagorean_reduce(expr):
    """Canonical form of a polynomial in sin/cos: degree <= 1 in each sine."""
    e = sp.expand(sp.sympify(expr).xreplace(TRIG))
    if e.is_zero:
        return sp.Integer(0)
    poly = sp.Poly(e, sa, sb)
    out = 0
    for (i, j), coeff in poly.terms():
        out += coeff * sa ** (i % 2) * (1 - ca**2) ** (i // 2) * sb ** (j % 2) * (1 - cb**2) ** (j // 2)
    return sp.expand(out).xreplace(UNTRIG)


def symbolic_triangle(side):
    """The equilateral layout (:func:`derive.geometry.equilateral_points`) with a symbolic side."""
    return [sp.Matrix(pt) for pt in equilateral_points(side, sp.sqrt, sp.Integer(0))]


def exact(value: float):
    """A float from the geometry file as the exact decimal it was written as."""
    return sp.Rational(repr(float(value)))


def numeric_points(points):
    return [sp.Matrix([exact(c) for c in pt]) for pt in points]


@dataclass(frozen=True)
class Model:
    """Derived kinematics for attachment points a_i (frame 0) and b_i (frame 3)."""

    base: tuple  # three sympy 3-vectors a_i
    platform: tuple  # three sympy 3-vectors b_i

    @cached_property
    def R(self) -> sp.Matrix:
        return rot_y(alpha) * rot_x(-beta)

    @cached_property
    def p(self) -> sp.Matrix:
        return r * self.R[:, 2]

    @cached_property
    def legs(self) -> list[sp.Matrix]:
        return [self.p + self.R * bi - ai for ai, bi in zip(self.base, self.platform)]

    @cached_property
    def Q(self) -> sp.Matrix:
        """Squared leg lengths q_i^2, reduced with sin^2 + cos^2 = 1."""
        return sp.Matrix([pythagorean_reduce(d.dot(d)) for d in self.legs])

    @cached_property
    def mirrored_legs(self) -> tuple[int, int] | None:
        """The first pair of legs (i, j) that the layout mirrors in y (as the equilateral one does):
        Q_j(r, alpha, beta) = Q_i(r, alpha, -beta), p_y = r sin(beta) changing sign and p_x, p_z
        not.  Exact: both sides are the canonical polynomials of :func:`pythagorean_reduce`.
        The kernels then take Q_i, Q_j = E +- O with O the terms odd in p_y; ``make check`` states
        the symmetry as a zero test.  None where no pair is mirrored."""
        for i in range(3):
            for j in range(i + 1, 3):
                if sp.expand(self.Q[j] - self.Q[i].subs(beta, -beta)) == 0:
                    return (i, j)
        return None

    @cached_property
    def leg_turns(self) -> list[tuple[sp.Expr, sp.Expr]]:
        """(dg_i/dalpha, dg_i/dbeta) of g_i = a_i . R b_i, per leg.  With p . R b_i = r b_iz (p is r
        times the z axis of frame 3), Q_i = r^2 + |a_i|^2 + |b_i|^2 + 2 r b_iz - 2 a_i . p - 2 g_i, and
        since grad r = R e_z, grad alpha = R e_x / rho, grad beta = R e_y / r (rho = r cos beta):

            (1/2) dQ_i/dp = p + b_iz R e_z - a_i - (dg_i/dalpha) R e_x / rho - (dg_i/dbeta) R e_y / r

        (:meth:`half_dq_dp_turns`; ``make check`` sets it against (1/2) dQ/dx T_A)."""
        out = []
        for ai, bi in zip(self.base, self.platform):
            g = ai.dot(self.R * bi)
            out.append((sp.diff(g, alpha), sp.diff(g, beta)))
        return out

    def half_dq_dp_turns(self) -> sp.Matrix:
        """(1/2) dQ/dp in the form of :attr:`leg_turns`, as a function of x."""
        rho = r * sp.cos(beta)
        rows = []
        for (ga, gb), ai, bi in zip(self.leg_turns, self.base, self.platform):
            row = self.p + bi[2] * self.R[:, 2] - ai - ga / rho * self.R[:, 0] - gb / r * self.R[:, 1]
            rows.append(row.T)
        return sp.Matrix.vstack(*rows)

    @cached_property
    def q(self) -> sp.Matrix:
        return self.Q.applyfunc(sp.sqrt)

    @cached_property
    def jinv_analytic(self) -> sp.Matrix:
        return self.q.jacobian(X)

    @cached_property
    def dp_dx(self) -> sp.Matrix:
        return self.p.jacobian(X)

    @cached_property
    def x_of_p(self) -> sp.Matrix:
        rho = sp.sqrt(px**2 + pz**2)
        return sp.Matrix([sp.sqrt(px**2 + py**2 + pz**2), sp.atan2(px, pz), sp.atan2(py, rho)])

    @cached_property
    def ta_p(self) -> sp.Matrix:
        """T_A = dx/dp, as a function of p (the form printed as eq. (9))."""
        return self.x_of_p.jacobian(P)

    @cached_property
    def ta(self) -> sp.Matrix:
        """T_A as a function of x: (dp/dx)^-1 by adjugate and determinant, reduced."""
        det = sp.factor(pythagorean_reduce(self.dp_dx.det()))
        adj = self.dp_dx.adjugate().applyfunc(pythagorean_reduce)
        return adj.applyfunc(lambda e: sp.factor(sp.cancel(e / det)))

    @cached_property
    def jinv(self) -> sp.Matrix:
        """Geometric inverse Jacobian J^-1 = J_A^-1 T_A, eq. (8), as a function of x."""
        return self.jinv_analytic * self.ta

    @cached_property
    def q_p(self) -> sp.Matrix:
        """Leg lengths as functions of p (x replaced by x(p))."""
        return self.q.subs(dict(zip(X, self.x_of_p)), simultaneous=True)

    @cached_property
    def jinv_direct(self) -> sp.Matrix:
        """dq/dp differentiated directly, to be set against J_A^-1 T_A."""
        return self.q_p.jacobian(P)

    def substitute(self, values: dict) -> Model:
        return Model(tuple(v.subs(values) for v in self.base), tuple(v.subs(values) for v in self.platform))


@dataclass(frozen=True)
class Derivation:
    """What the rest of the pipeline needs: the numeric model, and the symbolic one when the
    geometry is equilateral (so that it can be set against the printed formulas)."""

    geometry: Geometry
    numeric: Model
    symbolic: Model | None


def symbolic_equilateral() -> Model:
    return Model(tuple(symbolic_triangle(a)), tuple(symbolic_triangle(b)))


def derive(geo: Geometry) -> Derivation:
    if geo.equilateral:
        sym = symbolic_equilateral()
        num = sym.substitute({a: exact(geo.base_side), b: exact(geo.platform_side)})
        return Derivation(geo, num, sym)
    model = Model(tuple(numeric_points(geo.base_points)), tuple(numeric_points(geo.platform_points)))
    return Derivation(geo, model, None)
