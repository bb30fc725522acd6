"""Every real direct-kinematics solution for given leg lengths (the command: ``python -m derive dk``).

The unknowns are x = (r, alpha, beta) over the whole configuration space: r of either sign,
alpha and beta over the whole circle (cos(beta) < 0 is the universal joint's other branch).
The equations are the model's own, Q_i(x) = q_i^2 (:mod:`derive.model.parallel`), with the geometry's
points as exact rationals.  The method is complete:

1. With E_i = Q_i - q_i^2 = r^2 + B_i r + C_i (the r^2 coefficient is |R e_z|^2 = 1), the
   differences E_2 - E_1 = L_2 r + N_2 and E_3 - E_1 = L_3 r + N_3 are linear in r.
   Eliminating r:  F = L_2 N_3 - L_3 N_2 = 0  and  G = N_2^2 - B_1 L_2 N_2 + C_1 L_2^2 = 0.
2. Sines and cosines become rational in t_a = tan(alpha'/2), t_b = tan(beta'/2), where
   alpha' = alpha - delta_a and beta' = beta - delta_b are shifted by fixed angles with
   rational sine and cosine (3/5, 4/5 and 5/13, 12/13), so that a solution at the parameter's
   pole alpha' = pi is non-generic (and is checked for when the degree drops).
   F has bidegree (4, 4) and G (6, 6) in (t_a, t_b).
3. The resultant of F and G in t_b is one polynomial in t_a, of degree 4*6 + 6*4 = 48, computed
   exactly over the rationals (python-flint).  Every solution's t_a is one of its real roots,
   which flint isolates with certified error bounds.  Its factors that also divide the
   resultant of L_2 and N_2 belong to points where r is undetermined (L_2 = N_2 = 0), and the
   factor 1 + t_a^2 to the circle's points at infinity: both are spurious and appear squared.
4. For each real root, t_b is a real root of F(t_a, .) (or G), r follows from the linear
   equations, and Newton on the three original equations polishes the candidate; candidates
   that do not converge to a residual below 1e-6 mm are not solutions.

For the HP1 geometry the resultant factors as (degree 28) x (1 + t_a^2)^2 x (degree 8)^2: the
spurious factors account for 20, so there are at most 28 complex solutions (with finite t_a;
the degree drop that a solution at alpha' = pi would cause is checked), and the real ones are
all found.  The count of real ones is what the command reports; the
paper's "up to eight" is set against it in the README.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import sympy as sp

from ..geometry import Geometry, wrap
from ..model import parallel as M

TA, TB = sp.symbols("t_a t_b")
QSQ = sp.symbols("Q1:4")  # q_i^2, the parameters
SHIFT_A = (sp.Rational(3, 5), sp.Rational(4, 5))  # cos, sin of delta_a
SHIFT_B = (sp.Rational(5, 13), sp.Rational(12, 13))  # cos, sin of delta_b
ACCEPT = 1e-6  # mm: residual of a solution after Newton


def _half_angle(t, shift):
    """Numerators of cos and sin of (2 atan t + delta), over the common denominator 1 + t^2."""
    c, s = shift
    cos_, sin_ = 1 - t**2, 2 * t
    return sp.expand(cos_ * c - sin_ * s), sp.expand(sin_ * c + cos_ * s), 1 + t**2


def _rationalise(expr):
    """A polynomial in sa, ca, sb, cb as a polynomial in t_a, t_b (denominators cleared by
    (1 + t^2)^d for d its degree in each angle's sine and cosine); returns (poly, d_a, d_b)."""
    ca_n, sa_n, den_a = _half_angle(TA, SHIFT_A)
    cb_n, sb_n, den_b = _half_angle(TB, SHIFT_B)
    poly = sp.Poly(sp.expand(expr), M.sa, M.ca, M.sb, M.cb)
    da = max(i + j for (i, j, _, _), _c in poly.terms())
    db = max(k + m for (_, _, k, m), _c in poly.terms())
    out = 0
    for (i, j, k, m), c in poly.terms():
        out += c * sa_n**i * ca_n**j * den_a ** (da - i - j) * sb_n**k * cb_n**m * den_b ** (db - k - m)
    return sp.expand(out), da, db


@dataclass(frozen=True)
class Elimination:
    """The eliminated system of one geometry, with q_i^2 as parameters (built once)."""

    F: object  # flint fmpq_mpoly in (t_a, t_b, Q1, Q2, Q3)
    G: object
    L2: object
    N2: object
    bezout: int  # the resultant's degree in t_a for generic q
    ctx: object
    Q: object  # lambdified Q(x) and its Jacobian, for Newton
    dQ: object
    p_of_x: object


@lru_cache(maxsize=8)
def elimination(geo: Geometry) -> Elimination:
    import flint

    model = M.Model(tuple(M.numeric_points(geo.base_points)), tuple(M.numeric_points(geo.platform_points)))
    E = [sp.expand(model.Q[i].xreplace(M.TRIG) - QSQ[i]) for i in range(3)]
    coeffs = [sp.Poly(e, M.r).all_coeffs() for e in E]
    if any(len(c) != 3 or sp.simplify(c[0] - 1) != 0 for c in coeffs):
        raise ValueError("expected each Q_i to be r^2 + B_i r + C_i")
    (_, B1, C1), (_, B2, C2), (_, B3, C3) = coeffs
    L2, N2, L3, N3 = sp.expand(B2 - B1), sp.expand(C2 - C1), sp.expand(B3 - B1), sp.expand(C3 - C1)
    ctx = flint.fmpq_mpoly_ctx.get(("t_a", "t_b", "Q1", "Q2", "Q3"), "lex")
    gens = (TA, TB, *QSQ)

    def to_flint(expr):
        poly = sp.Poly(expr, *gens, domain=sp.QQ)
        return ctx.from_dict({m: flint.fmpq(int(c.p), int(c.q)) for m, c in poly.terms()})

    F, fa, fb = _rationalise(L2 * N3 - L3 * N2)
    G, ga, gb = _rationalise(N2**2 - B1 * L2 * N2 + C1 * L2**2)
    l2, _, _ = _rationalise(L2)
    n2, _, _ = _rationalise(N2)
    x = sp.symbols("x0:3")
    subs = dict(zip(M.X, x))
    Qx = model.Q.subs(subs)
    return Elimination(
        to_flint(F),
        to_flint(G),
        to_flint(l2),
        to_flint(n2),
        4 * (fa * gb + ga * fb),
        ctx,
        sp.lambdify([x], list(Qx), "numpy"),
        sp.lambdify([x], Qx.jacobian(sp.Matrix(x)).tolist(), "numpy"),
        sp.lambdify([x], list(model.p.subs(subs)), "numpy"),
    )


@dataclass
class Solution:
    x: tuple
    p: tuple
    in_workspace: bool
    residual: float

    def as_json(self):
        return {"p": list(self.p), "x": list(self.x), "in_workspace": self.in_workspace, "residual": self.residual}


@dataclass
class Solutions:
    q: tuple
    solutions: list
    resultant_degree: int
    bezout: int
    factors: list  # (degree, multiplicity, real roots, spurious)

    @property
    def eliminant_degree(self) -> int:
        return sum(d * m for d, m, _n, spurious in self.factors if not spurious)

    def counts(self) -> dict:
        s = self.solutions
        return {
            "real": len(s),
            "r_positive": sum(x.x[0] > 0 for x in s),
            "physical_branch": sum(math.cos(x.x[2]) > 0 for x in s),
            "r_positive_and_physical_branch": sum(x.x[0] > 0 and math.cos(x.x[2]) > 0 for x in s),
            "in_workspace": int(sum(x.in_workspace for x in s)),
        }


def _univariate(poly, ctx):
    """An fmpq_mpoly in t_a only -> primitive fmpz_poly."""
    import flint

    terms = poly.to_dict()
    deg = max((m[0] for m in terms), default=0)
    coeffs = [flint.fmpq(0)] * (deg + 1)
    for m, c in terms.items():
        if any(m[1:]):
            raise ValueError("the resultant still depends on another variable")
        coeffs[m[0]] = c
    return flint.fmpq_poly(coeffs).numer()


def _real_roots(fz) -> list[float]:
    return [float(r.real.mid()) for r, _m in fz.complex_roots() if r.imag.contains(0) and float(r.imag.rad()) == 0.0]


def _poly_in_tb(poly, ta: float) -> np.ndarray:
    """Coefficients (highest first) of poly(ta, t_b) as floats."""
    terms = poly.to_dict()
    deg = int(max(m[1] for m in terms))
    out = np.zeros(deg + 1)
    for m, c in terms.items():
        out[deg - int(m[1])] += float(c) * ta ** int(m[0])
    return out


def _angle(t: float, shift) -> float:
    c, s = (float(v) for v in shift)
    return _wrapped((math.pi if math.isinf(t) else 2.0 * math.atan(t)) + math.atan2(s, c))


def _wrapped(a: float) -> float:
    return float(wrap(a))


def _newton(el: Elimination, x, qsq, iters: int = 40):
    x = np.array(x, dtype=np.float64)
    for _ in range(iters):
        f = np.array(el.Q(x)) - qsq
        J = np.array(el.dQ(x), dtype=np.float64)
        try:
            dx = np.linalg.solve(J, f)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(dx)):
            return None
        x = x - dx
        if np.max(np.abs(dx) / np.array([max(1.0, abs(x[0])), 1.0, 1.0])) < 1e-15:
            break
    return x


def _candidate_tb(el: Elimination, Fq, Gq, ta: float):
    out = []
    for poly in (Fq, Gq):
        c = _poly_in_tb(poly, ta)
        scale = np.max(np.abs(c))
        if scale == 0 or np.all(np.abs(c) <= 1e-12 * scale):
            continue
        nz = np.flatnonzero(np.abs(c) > 1e-13 * scale)
        if nz[0] > 0:  # leading coefficients vanish: t_b = infinity (beta' = pi)
            out.append(math.inf)
        roots = np.roots(c[nz[0] :])
        out += [float(z.real) for z in roots if abs(z.imag) <= 1e-6 * (1 + abs(z))]
        if out:
            break
    return out


def solve(geo: Geometry, readings) -> Solutions:
    """Every real solution x of Q(x) = l^2, l = q + o the leg lengths of the joint values q (the
    encoder readings of the geometry's [legs] offsets o; see the module docstring)."""
    import flint

    readings = tuple(float(v) for v in readings)
    exact = [sp.Rational(repr(v)) + sp.Rational(repr(float(o))) for v, o in zip(readings, geo.leg_offsets)]
    q = tuple(float(v) for v in exact)
    if len(q) != 3 or not all(math.isfinite(v) and v > 0 for v in q):
        raise ValueError(f"--q: expected three finite leg lengths > 0 mm, got {q}")
    el = elimination(geo)
    qsq_exact = [flint.fmpq(int(r.p), int(r.q)) for r in (e**2 for e in exact)]
    sub = dict(zip(("Q1", "Q2", "Q3"), qsq_exact))
    Fq, Gq = el.F.subs(sub), el.G.subs(sub)
    res = _univariate(Fq.resultant(Gq, "t_b"), el.ctx)
    spurious_poly = _univariate(el.L2.subs(sub).resultant(el.N2.subs(sub), "t_b"), el.ctx)
    _, factors = res.factor()
    CIRCLE_AT_INFINITY = flint.fmpz_poly([1, 0, 1])
    info, ta_roots = [], []
    for f, mult in factors:
        # r undetermined (L_2 = N_2 = 0), or the circle's points at infinity t_a = +-i
        spurious = f.degree() > 0 and ((spurious_poly != 0 and spurious_poly % f == 0) or f == CIRCLE_AT_INFINITY)
        roots = _real_roots(f)
        info.append((f.degree(), mult, len(roots), bool(spurious)))
        ta_roots += roots
    if res.degree() < el.bezout:
        ta_roots.append(math.inf)  # the degree dropped: check alpha' = pi as well
    qsq = np.array([v * v for v in q])
    found: list[Solution] = []
    for ta in ta_roots:
        al = _angle(ta, SHIFT_A)
        # t_b candidates need F(t_a, .) at finite t_a; at alpha' = pi scan beta via the original equations
        tbs = _candidate_tb(el, Fq, Gq, ta) if math.isfinite(ta) else list(np.tan(np.linspace(-1.5, 1.5, 13)))
        for tb in tbs:
            be = _angle(tb, SHIFT_B)
            for r0 in _r_candidates(el, al, be, qsq):
                x = _newton(el, (r0, al, be), qsq)
                if x is None:
                    continue
                x = np.array([x[0], _wrapped(x[1]), _wrapped(x[2])])
                Qv = np.array(el.Q(x))
                if np.any(Qv < 0):
                    continue
                resid = float(np.max(np.abs(np.sqrt(Qv) - np.array(q))))
                if resid > ACCEPT or any(_same(x, s.x) for s in found):
                    continue
                p = tuple(float(v) for v in el.p_of_x(x))
                found.append(Solution(tuple(float(v) for v in x), p, _inside(geo, x), resid))
    found.sort(key=lambda s: (not s.in_workspace, -s.x[0], s.x[1], s.x[2]))
    return Solutions(readings, found, res.degree(), el.bezout, info)


def _r_candidates(el: Elimination, al: float, be: float, qsq) -> list[float]:
    """r from E_2 - E_1 = L_2 r + N_2 = 0 (or leg 3), or both roots of E_1 = 0 when L vanishes."""
    x0 = np.array([0.0, al, be])
    x1 = np.array([1.0, al, be])
    e0, e1 = np.array(el.Q(x0)) - qsq, np.array(el.Q(x1)) - qsq
    lin = (e1 - e0) - 1.0  # B_i (since E_i(1) - E_i(0) = 1 + B_i)
    out = []
    for i in (1, 2):
        L, N = lin[i] - lin[0], e0[i] - e0[0]
        if abs(L) > 1e-9 * max(1.0, abs(N)):
            out.append(-N / L)
            break
    b, c = lin[0], e0[0]
    disc = b * b - 4 * c
    if disc >= 0:
        out += [(-b + math.sqrt(disc)) / 2, (-b - math.sqrt(disc)) / 2]
    return out


def _same(x, y) -> bool:
    d = [abs(x[0] - y[0]) / max(1.0, abs(x[0])), abs(_wrapped(x[1] - y[1])), abs(_wrapped(x[2] - y[2]))]
    return max(d) < 1e-7


def _inside(geo: Geometry, x) -> bool:
    return bool(geo.contains(x))
