"""The kernels of the generated API built as straight-line programs (:mod:`derive.kernels.ir`)
over the model's expressions.

The expressions come from :mod:`derive.model.parallel`; this module only rewrites them into a form worth
computing:

* functions of p are trig-free: with rho = sqrt(p_x^2 + p_z^2) and r = |p|,
  sin(alpha) = p_x/rho, cos(alpha) = p_z/rho, sin(beta) = p_y/r, cos(beta) = rho/r;
* each leg length is one square root and its reciprocal one division, shared by all entries;
  two legs the layout mirrors in y share the even part of Q_i (``Model.mirrored_legs``);
* J^-1 = diag(1/q) M with M = (1/2) dQ/dp, factored by p . R b_i = r b_iz (``half_dq_dp``), so
  J = M^-1 diag(q) needs no reciprocal of a leg length and M is ready before the q_i are;
* the 3x3 inverse is the adjugate times one reciprocal of the determinant.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import sympy as sp

from ..conventions.status import Status
from ..geometry import Geometry
from ..machine.model import Machine
from ..model import parallel as M
from ..model.algebra import name_radicals
from .ir import (
    ATAN2,
    F_DOC,
    P_DOC,
    Q_DOC,
    SINGULAR_TOL2,
    TAU_DOC,
    X_DOC,
    Arg,
    Cond,
    Kernel,
    Let,
    Workspace,
    finite,
    select,
    symbols_of,
)

# --- rewriting the model's expressions --------------------------------------------------


@dataclass(frozen=True)
class Spherical:
    """The symbols standing for r, sin/cos of alpha and beta inside one kernel."""

    subs: dict[Any, Any]  # model symbol or trig call -> kernel expression
    powers: dict[Any, Any]  # base symbol -> (square symbol or None, reciprocal symbol or None)

    def __call__(self, expr: Any, powers: Any = None) -> Any:
        e = sp.sympify(expr).xreplace(M.TRIG).xreplace(self.subs)
        left = e.free_symbols & {M.alpha, M.beta, M.px, M.py, M.pz}
        if left:
            raise ValueError(f"expression still depends on {left}: {e}")
        return _normalise_powers(e, self.powers if powers is None else powers)


def _normalise_powers(expr: Any, powers: Any) -> Any:
    """r**n -> r2**(n//2) * r**(n%2), r**-n -> ir**n, for the bases that have those symbols."""

    def match(e: Any) -> bool:
        return e.is_Pow and e.base in powers and e.exp.is_Integer and (e.exp < 0 or e.exp >= 2)

    def rewrite(e: Any) -> Any:
        square, recip = powers[e.base]
        n = int(e.exp)
        if n < 0:
            return recip ** (-n) if recip is not None else e
        if square is None:
            return e
        return square ** (n // 2) * e.base ** (n % 2)

    return expr.replace(match, rewrite)


class Builder:
    """Builds the kernels of one geometry from its derivation."""

    def __init__(self, deriv: M.Derivation, structured: bool = True) -> None:
        """``structured=False`` builds J^-1 from the model's J_A^-1 T_A entry by entry, rewritten
        trig-free (the benchmark gives that formulation to the rival generators)."""
        self.geo: Geometry = deriv.geometry
        self.model: M.Model = deriv.numeric
        self.structured = structured

    @functools.cached_property
    def machine(self) -> Machine:
        """The geometry's whole-machine model (wrist and tool), made once per builder."""
        return Machine(self.geo)

    @property
    def q_doc(self) -> str:
        if any(self.geo.leg_offsets):
            return "joint values {q1, q2, q3}: encoder readings |d_i| - o_i (mm), o_i the [legs] offsets"
        return Q_DOC

    # -- preludes ---------------------------------------------------------------------

    def from_p(self, k: Kernel, p_syms: Any) -> Any:
        """Validate p, compute r and rho once, flag the workspace; return the rewriter."""
        X, Y, Z = p_syms
        k.require(finite(X, Y, Z), Status.INVALID_INPUT, "p must be finite")
        rho2 = k.let("rho2", X**2 + Z**2, nonnegative=True)
        r2 = k.let("r2", rho2 + Y**2, nonnegative=True)
        k.require(
            [Cond(rho2, ">"), Cond(r2, "finite")],
            Status.INVALID_INPUT,
            "p on the y axis (alpha undefined) or too large",
        )
        rho = k.let("rho", sp.sqrt(rho2), positive=True)
        r = k.let("r", sp.sqrt(r2), positive=True)
        irho = k.let("irho", 1 / rho, positive=True)
        ir = k.let("ir", 1 / r, positive=True)
        g = self.geo
        ta_lo, ta_hi = (sp.Float(math.tan(v), 17) for v in g.alpha_range)
        tb_lo, tb_hi = (sp.Float(math.tan(v), 17) for v in g.beta_range)
        k.body.append(
            Workspace(
                (
                    Cond(r2, ">=", _f(g.r_range[0] ** 2)),
                    Cond(r2, "<=", _f(g.r_range[1] ** 2)),
                    Cond(Z, ">"),
                    Cond(X, ">=", ta_lo * Z),
                    Cond(X, "<=", ta_hi * Z),
                    Cond(Y, ">=", tb_lo * rho),
                    Cond(Y, "<=", tb_hi * rho),
                ),
                domain="p",
            )
        )
        subs = {M.r: r, M.sa: X / rho, M.ca: Z / rho, M.sb: Y / r, M.cb: rho / r}
        return Spherical(subs, {r: (r2, ir), rho: (rho2, irho)})

    def from_x(self, k: Kernel, x_syms: Any) -> Any:
        """Validate x, take the four sines and cosines; return the rewriter."""
        R, A, B = x_syms
        k.require(finite(R, A, B), Status.INVALID_INPUT, "x must be finite")
        k.require([Cond(R, ">")], Status.INVALID_INPUT, "r must be > 0")
        s_a, c_a = k.let("sa", sp.sin(A)), k.let("ca", sp.cos(A))
        s_b, c_b = k.let("sb", sp.sin(B)), k.let("cb", sp.cos(B), positive=True)
        k.require([Cond(c_b, ">")], Status.INVALID_INPUT, "cos(beta) must be > 0 (|beta| < 90 deg)")
        g = self.geo
        k.body.append(
            Workspace(
                (
                    Cond(R, ">=", _f(g.r_range[0])),
                    Cond(R, "<=", _f(g.r_range[1])),
                    Cond(A, ">=", _f(g.alpha_range[0])),
                    Cond(A, "<=", _f(g.alpha_range[1])),
                    Cond(B, ">=", _f(g.beta_range[0])),
                    Cond(B, "<=", _f(g.beta_range[1])),
                )
            )
        )
        return Spherical({M.r: R, M.sa: s_a, M.ca: c_a, M.sb: s_b, M.cb: c_b}, {})

    def legs(self, k: Kernel, sph: Spherical, reciprocal: bool = True) -> Any:
        """Leg lengths q_i = sqrt(Q_i), with 1/q_i; returns the rewriter extended by them."""
        exprs = [sph(self.model.Q[i]) for i in range(3)]
        pair = self.model.mirrored_legs
        if pair is not None:
            # legs the layout mirrors in y: Q_i = E + O and Q_j = E - O share their even part E
            # (exactly, for any pair; the mirror leaves O only the terms odd in p_y)
            i, j = pair
            e = k.let("Qe", sp.expand((exprs[i] + exprs[j]) / 2))
            o = k.let("Qo", sp.expand((exprs[i] - exprs[j]) / 2))
            exprs[i], exprs[j] = e + o, e - o
        Qs = [k.let(f"Q{i}", exprs[i]) for i in range(3)]
        op = ">" if reciprocal else ">="
        k.require([Cond(Q, op) for Q in Qs] + finite(*Qs), Status.SINGULAR, "a leg length is zero")
        qs = [k.let(f"q{i}", sp.sqrt(Q), positive=True) for i, Q in enumerate(Qs)]
        radicals = [(q, self.model.Q[i]) for i, q in enumerate(qs)]
        powers = dict(sph.powers)
        if reciprocal:
            iqs = [k.let(f"iq{i}", 1 / q, positive=True) for i, q in enumerate(qs)]
            powers.update({q: (Q, iq) for q, Q, iq in zip(qs, Qs, iqs)})

        def rewrite(expr: Any) -> Any:
            return sph(name_radicals(expr, radicals), powers)

        return qs, rewrite

    def readings(self, qs: Any) -> list[Any]:
        """The joint values the API takes and gives for leg lengths ``qs``: the encoder readings
        q_i = |d_i| - o_i of the geometry's [legs] offset (the lengths themselves when o_i = 0)."""
        return [q - M.exact(o) if o else q for q, o in zip(qs, self.geo.leg_offsets)]

    def half_dq_dp(self, k: Kernel, sph: Spherical, ps: Any, prefix: Any = "M") -> Any:
        """Lets of M = diag(q) J^-1 = (1/2) dQ/dp.  J^-1 = diag(1/q) M and J = M^-1 diag(q): the leg
        lengths' reciprocals enter only as one factor per row, or not at all, and M is ready as
        soon as the prelude is, while the square roots of Q_i run.

        M is kept factored by the structure (:attr:`derive.model.parallel.Model.leg_turns`): p is r
        times the z axis of frame 3, so p . R b_i = r b_iz and each row is p + b_iz R e_z - a_i
        minus two scalars per leg, (dg_i/dalpha) / rho and (dg_i/dbeta) / r with g_i = a_i . R b_i,
        times the columns R e_x and R e_y, which all legs share.  On every shipped and test
        geometry this leaves fewer operations after CSE than either expanded derivation (the
        chain rule on Q_i(p) through rho, r, 1/rho, 1/r, or (1/2) dQ/dx T_A rewritten in p)."""
        rows, scalars = self._half_dq_dp_turns(k, sph, ps)
        for sym, e in scalars:
            k.body.append(Let(sym, e))
        return [[k.let(f"{prefix}{3 * i + j}", rows[i][j]) for j in range(3)] for i in range(3)]

    def _half_dq_dp_turns(self, k: Kernel, sph: Spherical, ps: Any) -> Any:
        """M in the factored form of ``leg_turns``, and the per-leg scalars it names (symbol,
        expression): (dg_i/dalpha) / rho and (dg_i/dbeta) / r, expanded so that legs mirrored in
        the layout share their terms, each left out where it is zero.  The sines and cosines of
        alpha and beta are named first, so that the columns of R and the scalars are products of
        them and CSE finds the products the legs share."""
        irho, ir = _sym(k, "irho"), _sym(k, "ir")
        names = ((M.sa, "sin_a"), (M.ca, "cos_a"), (M.sb, "sin_b"), (M.cb, "cos_b"))
        trig = Spherical({**sph.subs, **{s: k.let(name, sph(s)) for s, name in names}}, sph.powers)
        cols = [[trig(self.model.R[j, c]) for j in range(3)] for c in range(3)]
        rows: list[list[Any]] = []
        scalars: list[tuple[sp.Symbol, Any]] = []
        for i, ((d_a, d_b), a, b) in enumerate(zip(self.model.leg_turns, self.model.base, self.model.platform)):
            named: list[Any] = []
            for name, e in ((f"ga{i}", sp.expand(trig(d_a) * irho)), (f"gb{i}", sp.expand(trig(d_b) * ir))):
                if e == 0:
                    named.append(sp.Integer(0))
                    continue
                sym = sp.Symbol(name, real=True)
                scalars.append((sym, e))
                named.append(sym)
            ga, gb = named
            rows.append([ps[j] + b[2] * cols[2][j] - a[j] - ga * cols[0][j] - gb * cols[1][j] for j in range(3)])
        return rows, scalars

    def jinv_factors(self, k: Kernel, sph: Spherical, ps: Any, rewrite: Any) -> Any:
        """J^-1 = diag(d) m and J = m^-1 diag(1/d), after ``legs`` (which gave ``rewrite``):
        (m, d, 1/d) = (M, 1/q, q) when structured, else (J^-1, 1, 1)."""
        if self.structured:
            return self.half_dq_dp(k, sph, ps), _legs_reciprocals(k), [_sym(k, f"q{i}") for i in range(3)]
        return self.jinv_lets(k, rewrite), [1] * 3, [1] * 3

    def jinv_matrix(self, k: Kernel, sph: Spherical, ps: Any, rewrite: Any, prefix: Any = "Ji") -> Any:
        """Lets of the entries of J^-1 = diag(d) m, in the formulation of ``jinv_factors``."""
        m, d, _ = self.jinv_factors(k, sph, ps, rewrite)
        return [[k.let(f"{prefix}{3 * i + j}", d[i] * m[i][j]) for j in range(3)] for i in range(3)]

    def jinv_lets(self, k: Kernel, rewrite: Any, prefix: Any = "Ji") -> Any:
        return [[k.let(f"{prefix}{3 * i + j}", rewrite(self.model.jinv[i, j])) for j in range(3)] for i in range(3)]

    def inverse(self, k: Kernel, m: Any) -> Any:
        """Adjugate and one reciprocal of the determinant, after a scale-free singularity test."""
        adj = sp.Matrix(m).adjugate()
        det = k.let("det", sum(m[0][j] * adj[j, 0] for j in range(3)))
        norms = [k.let(f"n{i}", sum(e**2 for e in m[i]), nonnegative=True) for i in range(3)]
        # Hadamard: |det| <= n0 n1 n2 (row norms); the ratio is 0 when singular, 1 when orthogonal
        k.require(
            [Cond(det**2, ">", SINGULAR_TOL2 * norms[0] * norms[1] * norms[2])],
            Status.SINGULAR,
            "J^-1 is singular here (|det| below the tolerance times the product of row norms)",
        )
        idet = k.let("idet", 1 / det)
        return [[adj[i, j] * idet for j in range(3)] for i in range(3)]

    # -- the API (the list and its order: derive.kernels.registry) --------------------

    def p_of_x(self) -> Kernel:
        xs = symbols_of("x")
        k = Kernel("p_of_x", "Position of O_3 from the spherical coordinates", "2", [Arg("x", xs, X_DOC)])
        sph = self.from_x(k, xs)
        k.output("p", [sph(e) for e in self.model.p], P_DOC)
        return k

    def x_of_p(self) -> Kernel:
        ps = symbols_of("p")
        k = Kernel(
            "x_of_p", "Spherical coordinates from the position (the inverse of p_of_x)", "2", [Arg("p", ps, P_DOC)]
        )
        self.from_p(k, ps)
        r, rho = _sym(k, "r"), _sym(k, "rho")
        k.output("x", [r, ATAN2(ps[0], ps[2]), ATAN2(ps[1], rho)], X_DOC)
        return k

    def rotation(self) -> Kernel:
        xs = symbols_of("x")
        k = Kernel("rotation", "Orientation R_3^0 of the mobile base", "3", [Arg("x", xs, X_DOC)])
        sph = self.from_x(k, xs)
        k.output("R", [sph(e) for e in self.model.R], "rotation matrix R_3^0, row-major", (3, 3))
        return k

    def ik_x(self) -> Kernel:
        xs = symbols_of("x")
        k = Kernel("ik_x", "Inverse kinematics: leg lengths from x", "4", [Arg("x", xs, X_DOC)])
        qs, _ = self.legs(k, self.from_x(k, xs), reciprocal=False)
        k.output("q", self.readings(qs), self.q_doc)
        return k

    def ik_p(self) -> Kernel:
        ps = symbols_of("p")
        k = Kernel("ik_p", "Inverse kinematics: leg lengths from p", "4", [Arg("p", ps, P_DOC)])
        qs, _ = self.legs(k, self.from_p(k, ps), reciprocal=False)
        k.output("q", self.readings(qs), self.q_doc)
        return k

    def jinv_analytic(self) -> Kernel:
        xs = symbols_of("x")
        k = Kernel("jinv_analytic", "Analytic inverse Jacobian J_A^-1 = dq/dx", "6", [Arg("x", xs, X_DOC)])
        _, rw = self.legs(k, self.from_x(k, xs))
        k.output("JAinv", [rw(e) for e in self.model.jinv_analytic], "J_A^-1, row-major (rows: legs)", (3, 3))
        return k

    def ta(self) -> Kernel:
        ps = symbols_of("p")
        k = Kernel("ta", "Transformation T_A = dx/dp", "9", [Arg("p", ps, P_DOC)])
        sph = self.from_p(k, ps)
        k.output("TA", [sph(e) for e in self.model.ta], "T_A, row-major (rows: r, alpha, beta)", (3, 3))
        return k

    def jinv(self) -> Kernel:
        ps = symbols_of("p")
        k = Kernel("jinv", "Geometric inverse Jacobian J^-1 = J_A^-1 T_A = dq/dp", "8", [Arg("p", ps, P_DOC)])
        sph = self.from_p(k, ps)
        m, d, _ = self.jinv_factors(k, sph, ps, self.legs(k, sph)[1])
        k.output("Jinv", [d[i] * m[i][j] for i in range(3) for j in range(3)], "J^-1, row-major (rows: legs)", (3, 3))
        return k

    def jacobian(self) -> Kernel:
        ps = symbols_of("p")
        k = Kernel("jacobian", "Geometric Jacobian J = (J^-1)^-1", "8", [Arg("p", ps, P_DOC)])
        sph = self.from_p(k, ps)
        m, _, dinv = self.jinv_factors(k, sph, ps, self.legs(k, sph)[1])
        # J = m^-1 diag(1/d); the singularity test of m is that of J^-1 (it is invariant to row scaling)
        inv = self.inverse(k, m)
        k.output("J", [inv[i][j] * dinv[j] for i in range(3) for j in range(3)], "J, row-major (rows: x, y, z)", (3, 3))
        return k

    def statics(self) -> Kernel:
        ps, taus = symbols_of("p"), symbols_of("tau")
        k = Kernel("statics", "Statics f = J^-T tau", "11", [Arg("p", ps, P_DOC), Arg("tau", taus, TAU_DOC)])
        k.require(finite(*taus), Status.INVALID_INPUT, "tau must be finite", deferrable=True)
        sph = self.from_p(k, ps)
        m, d, _ = self.jinv_factors(k, sph, ps, self.legs(k, sph)[1])
        t = [k.let(f"tq{i}", taus[i] * d[i]) for i in range(3)]
        k.output("f", [sum(m[i][j] * t[i] for i in range(3)) for j in range(3)], F_DOC)
        return k

    def cldk_step(self, law: str) -> Kernel:
        ps, qd, qdd, K = symbols_of("p"), symbols_of("qd"), symbols_of("qd_dot"), symbols_of("K", 9)
        dt = sp.Symbol("dt", real=True)
        eq = "20" if law == "inverse" else "22"
        how = "v = J (qd_dot + K e)" if law == "inverse" else "v = J^-T K e"
        k = Kernel(
            f"cldk_step_{law}",
            f"One CLDK step, {how}, then p_next = p + dt v",
            eq,
            [
                Arg("p", ps, P_DOC),
                Arg("qd", qd, "desired leg lengths q_d (mm)"),
                Arg("qd_dot", qdd, "desired leg velocities (mm/s)"),
                Arg("K", K, "gain matrix (1/s), row-major; positive definite for convergence", (3, 3)),
                Arg("dt", (dt,), "integration step (s), > 0", ()),
            ],
        )
        sph = self.from_p(k, ps)
        # after the checks of p (the same status), so that qd, K, ... are loaded where they are used;
        # off the common path, as the outputs' finiteness test finds them (derive.lowering)
        k.require(
            finite(*qd, *qdd, *K, dt), Status.INVALID_INPUT, "qd, qd_dot, K and dt must be finite", deferrable=True
        )
        k.require([Cond(dt, ">")], Status.INVALID_INPUT, "dt must be > 0")
        qs, rw = self.legs(k, sph)
        e = [k.let(f"e{i}", qd[i] - q) for i, q in enumerate(self.readings(qs))]
        Ke = [sum(K[3 * i + j] * e[j] for j in range(3)) for i in range(3)]
        m, d, dinv = self.jinv_factors(k, sph, ps, rw)
        if law == "inverse":
            # v = J w = m^-1 (w / d): structured, no reciprocal of a leg length at all
            inv = self.inverse(k, m)
            qw = [k.let(f"qw{i}", dinv[i] * (qdd[i] + Ke[i])) for i in range(3)]
            v = [sum(inv[i][j] * qw[j] for j in range(3)) for i in range(3)]
        else:
            # v = J^-T K e = m^T (d K e)
            Kes = [k.let(f"Ke{i}", Ke[i] * d[i]) for i in range(3)]
            v = [sum(m[j][i] * Kes[j] for j in range(3)) for i in range(3)]
        vs = [k.let(f"v{i}", v[i]) for i in range(3)]
        k.output("p_next", [ps[i] + dt * vs[i] for i in range(3)], "the next pose estimate (mm)")
        k.output("v", vs, "the mobile base's velocity estimate (mm/s)")
        k.output("e", e, "the tracking error q_d - q(p) (mm)")
        return k

    # -- manipulability (Section 3: eqs. (13)-(17)) -----------------------------------

    def ratios(self) -> Kernel:
        ps, us = symbols_of("p"), symbols_of("u")
        k = Kernel(
            "ratios",
            "Transformation ratios nu (velocity) and phi (force) along u",
            "16, 17",
            [
                Arg("p", ps, P_DOC),
                Arg("u", us, "direction {ux, uy, uz}; need not be unit, must be nonzero (and not subnormal)"),
            ],
        )
        # (J J^T)^-1 = J^-T J^-1, so u^T (J J^T)^-1 u = |J^-1 u|^2 and u^T J J^T u = |J^T u|^2:
        # nu = |u| / |J^-1 u| needs no inverse, phi = |u| / |J^T u| needs J.
        # nu and phi do not change with |u|: scale u to max |u_i| = 1 first, so that no square of a
        # tiny or huge u underflows or overflows (|w|^2 lies in [1, 3]).
        k.require(finite(*us), Status.INVALID_INPUT, "u must be finite")
        mags = [k.let(f"ua{i}", select(sp.Ge(c, 0), c, -c), nonnegative=True) for i, c in enumerate(us)]
        m01 = k.let("umax01", select(sp.Ge(mags[0], mags[1]), mags[0], mags[1]), nonnegative=True)
        umax = k.let("umax", select(sp.Ge(m01, mags[2]), m01, mags[2]), nonnegative=True)
        k.require([Cond(umax, ">")], Status.INVALID_INPUT, "u must be nonzero")
        # (for a subnormal umax the reciprocal overflows: the outputs' finiteness check then says
        # INVALID_INPUT)
        ws = [k.let(f"w{i}", c / umax) for i, c in enumerate(us)]
        uu = k.let("uu", sum(c**2 for c in ws), positive=True)
        sph = self.from_p(k, ps)
        m = self.jinv_matrix(k, sph, ps, self.legs(k, sph)[1])
        jac = self.inverse(k, m)
        ji_u = [k.let(f"Jiu{i}", sum(m[i][j] * ws[j] for j in range(3))) for i in range(3)]
        jt_u = [k.let(f"Jtu{j}", sum(jac[i][j] * ws[i] for i in range(3))) for j in range(3)]
        k.output(
            "nu",
            [sp.sqrt(uu / sum(c**2 for c in ji_u))],
            "velocity transformation ratio (u^T (J J^T)^-1 u / |u|^2)^-1/2, eq. (16)",
            (),
        )
        k.output(
            "phi",
            [sp.sqrt(uu / sum(c**2 for c in jt_u))],
            "force transformation ratio (u^T J J^T u / |u|^2)^-1/2, eq. (17)",
            (),
        )
        return k

    def manipulability(self) -> Kernel:
        ps = symbols_of("p")
        k = Kernel(
            "manipulability",
            "Yoshikawa index |det J| and inverse condition number 1/cond_2(J)",
            "13",
            [Arg("p", ps, P_DOC)],
        )
        sph = self.from_p(k, ps)
        m = self.jinv_matrix(k, sph, ps, self.legs(k, sph)[1])
        self.inverse(k, m)
        idet = _sym(k, "idet")
        k.output(
            "w",
            [select(sp.Ge(idet, 0), idet, -idet)],
            "Yoshikawa manipulability w = sqrt(det(J J^T)) = |det J| = 1/|det J^-1|",
            (),
        )
        # cond_2(J) = cond_2(J^-1) = sqrt(lmax / lmin), l the eigenvalues of the Gram matrix
        # J^-1 J^-T (its entries are dot products of the rows of J^-1).
        gram = [[sum(m[i][c] * m[j][c] for c in range(3)) for j in range(3)] for i in range(3)]
        lam = symmetric_eigenvalues(k, gram)
        lo = k.let("lmin01", select(sp.Le(lam[0], lam[1]), lam[0], lam[1]))
        hi = k.let("lmax01", select(sp.Ge(lam[0], lam[1]), lam[0], lam[1]))
        lmin = k.let("lmin", select(sp.Le(lo, lam[2]), lo, lam[2]))
        lmax = k.let("lmax", select(sp.Ge(hi, lam[2]), hi, lam[2]))
        k.output(
            "inv_cond",
            [sp.sqrt(lmin / lmax)],
            "inverse condition number 1/cond_2(J) = sigma_min / sigma_max, in (0, 1]",
            (),
        )
        return k


JACOBI_SWEEPS = 4


def symmetric_eigenvalues(k: Kernel, a: Any, sweeps: int = JACOBI_SWEEPS, prefix: str = "g") -> Any:
    """Eigenvalues of a symmetric 3x3 by a fixed number of cyclic Jacobi sweeps (no trig, no loop).

    Each rotation annihilates one off-diagonal entry with the small-angle choice
    t = tan(theta) = 2 a_pq / (d + sign(d) h), d = a_qq - a_pp, h = sqrt(d^2 + 4 a_pq^2), |theta| <= pi/4
    (Golub and Van Loan, Sec. 8.5), which keeps convergence quadratic.  Four sweeps (twelve
    rotations) reach the double rounding floor for any symmetric 3x3, including double and
    triple eigenvalues: measured on 10^5 random matrices of condition up to 10^4 and clusters
    down to 10^-9, three sweeps already do over the workspace.  Jacobi's eigenvalues carry an
    absolute error of a few u |A|, so 1/cond from them is accurate to a few u cond absolutely.
    """
    e = {(i, j): sp.sympify(a[i][j]) for i in range(3) for j in range(i, 3)}
    e = {key: k.let(f"{prefix}{key[0]}{key[1]}", v) for key, v in e.items()}

    def at(i: int, j: int) -> Any:
        return e[(min(i, j), max(i, j))]

    for s in range(sweeps):
        for p, q in ((0, 1), (0, 2), (1, 2)):
            r = 3 - p - q
            tag = f"{s}{p}{q}"
            app, aqq, apq, arp, arq = at(p, p), at(q, q), at(p, q), at(r, p), at(r, q)
            d = k.let(f"jd{tag}", aqq - app)
            h = k.let(f"jh{tag}", sp.sqrt(d**2 + 4 * apq**2), nonnegative=True)
            den = k.let(f"jden{tag}", d + select(sp.Ge(d, 0), h, -h))
            # den = 0 only where d = apq = 0: then t = 0 (no rotation); the guard keeps 1/den finite
            t = k.let(f"jt{tag}", 2 * apq / select(sp.Ne(den, 0), den, 1))
            c = k.let(f"jc{tag}", 1 / sp.sqrt(1 + t**2), positive=True)
            sn = k.let(f"js{tag}", t * c)
            e[(p, p)] = k.let(f"{prefix}{p}{p}_{tag}", app - t * apq)
            e[(q, q)] = k.let(f"{prefix}{q}{q}_{tag}", aqq + t * apq)
            e[(p, q)] = sp.Integer(0)
            e[(min(r, p), max(r, p))] = k.let(f"{prefix}{min(r, p)}{max(r, p)}_{tag}", c * arp - sn * arq)
            e[(min(r, q), max(r, q))] = k.let(f"{prefix}{min(r, q)}{max(r, q)}_{tag}", sn * arp + c * arq)
    return [e[(i, i)] for i in range(3)]


def total_derivative(expr: Any, wrt: Any, lets: dict[Any, Any]) -> Any:
    """d expr / d wrt, where the symbols assigned in ``lets`` (symbol -> expression) are
    functions of ``wrt`` through their expressions (the chain rule over a kernel's assignments)."""
    memo = {}

    def total(e: Any) -> Any:
        out = sp.diff(e, wrt)
        for s in sorted(e.free_symbols & lets.keys(), key=lambda x: x.name):
            if s not in memo:
                memo[s] = total(lets[s])
            if memo[s] != 0:
                out += sp.diff(e, s) * memo[s]
        return out

    return total(sp.sympify(expr))


def _f(value: float) -> Any:
    return sp.Float(value, 17)


def _sym(k: Kernel, name: str) -> sp.Symbol:
    return next(s.sym for s in k.body if isinstance(s, Let) and s.sym.name == name)


def _legs_reciprocals(k: Kernel) -> list[Any]:
    return [_sym(k, f"iq{i}") for i in range(3)]
