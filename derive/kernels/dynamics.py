"""The dynamics kernels, for a geometry with a ``[dynamics]``: ``inverse_dynamics``,
``forward_dynamics``, ``gravity_forces`` and ``inertia_matrix``, built as straight-line programs from
the platform's kinematics (:class:`derive.kernels.builder.Builder`: p validated, R(p) and T_A
trig-free, the legs, J^-1 = diag(1/q) M and its singularity test; :mod:`derive.kernels.tool`: the
wrist's rotations) and the mechanics of :mod:`derive.dynamics.model`.

* w_3 = Omega p_dot with Omega(p) from the rows alpha and beta of T_A; w_3 dot = Omega p_ddot +
  (d Omega / dt) p_dot, the derivative taken symbolically through the kernel's assignments.
* inverse: Q = Q_inertia(s, s_dot, s_ddot); f = J^T Q_p = diag(q) M^-T Q_p (M inverted by its
  adjugate, after the Hadamard test of every kernel that inverts J^-1), tau = Q_theta; plus the
  friction b qdot + c sign(qdot), qdot = (J^-1 p_dot, theta_dot) in m/s and rad/s.
* forward: the inertia matrix column by column (Q_inertia at s_ddot = e_k, zero rates, no weight),
  the bias h = Q_inertia(s, s_dot, 0), Q = (J^-T (f - friction), tau - friction), then
  M s_ddot = Q - h by LDL^T unrolled, each pivot tested against SINGULAR_TOL times its diagonal
  entry before its reciprocal is taken.
"""

from __future__ import annotations

from typing import Any

import sympy as sp

from ..conventions.status import Status
from ..dynamics.model import MM, Bodies, Emitter, Motion, loads
from ..model import parallel as M
from . import tool
from .builder import Builder, total_derivative
from .ir import P_DOC, SINGULAR_TOL2, Arg, Cond, Kernel, Let, finite, select, symbols_of

S_DOC = "state {x, y, z (mm: O_3 in frame 0), theta_1 .. theta_n (rad)}"
SD_DOC = "rates {mm/s, rad/s}"
SDD_DOC = "accelerations {mm/s^2, rad/s^2}"
TAU_DOC = "efforts {f1, f2, f3 (N, along the legs, positive extending), tau_1 .. tau_n (N m)}"
QD_DOC = "the legs' rates {q1_dot, q2_dot, q3_dot} (mm/s)"
QDD_DOC = "the legs' accelerations {q1_ddot, q2_ddot, q3_ddot} (mm/s^2)"
PD_DOC = "the platform's velocity p_dot (mm/s)"
PDD_DOC = "the platform's acceleration p_ddot (mm/s^2)"
M_DOC = "inertia matrix in s (SI: p in m, theta in rad; entries kg, kg m, kg m^2), row-major"
STATUS_NOTES = (
    "INVALID_INPUT: NaN/inf, or p on the y axis.  SINGULAR (outputs untouched): a leg of zero length,",
    "J^-1 singular{inertia}.  OUTSIDE_WORKSPACE (outputs written): p outside the box or a wrist angle",
    "outside its limits.",
)
KILO = sp.Integer(1000)


def applies(geo: Any) -> bool:
    return geo.dynamics is not None


def dof(geo: Any) -> int:
    return 3 + len(geo.wrist or ())


def _arg(name: Any, prefix: Any, doc: Any, n: Any) -> Arg:
    return Arg(name, symbols_of(prefix, n), doc, (n,), size_text="{NAME}_DOF")


class _State:
    """The position-level kinematics of one kernel's state s: R, Omega, the legs, the wrist."""

    def __init__(self, k: Kernel, b: Builder, s: Any) -> None:
        geo = b.geo
        self.k, self.b, self.n = k, b, len(geo.wrist or ())
        self.bodies = Bodies.of(geo)
        ps = s[:3]
        self.ps = ps
        sph = b.from_p(k, ps)
        if self.n:
            m = b.machine
            cs = tool.wrist_angle_lets(k, m, s[3:])
            R, partial, *_ = tool.wrist_frames(k, b, m, sph, cs)
            self.axes = tuple(tool.matrix_lets(k, f"z{j}_", R * partial[j] * m.w[j]) for j in range(self.n))
            self.rotations = tuple(tool.matrix_lets(k, f"Rb{j}_", R * partial[j + 1]) for j in range(self.n))
            self.centre = m.c * MM
            self.rc = sp.Matrix([k.let(f"rc{i}", e) for i, e in enumerate(R * self.centre)])
        else:
            R = tool.matrix_lets(k, "R", sp.Matrix(3, 3, [sph(e) for e in b.model.R]))
            self.axes, self.rotations, self.centre, self.rc = (), (), None, None
        self.R = R
        qs, rw = b.legs(k, sph)
        self.q = qs
        self.mb, self.d, _ = b.jinv_factors(k, sph, ps, rw)
        self.u = tuple(
            sp.Matrix([k.let(f"u{i}_{c}", sph(b.model.legs[i][c]) * self.d[i]) for c in range(3)]) for i in range(3)
        )
        self.iL = tuple(k.let(f"iL{i}", KILO * self.d[i]) for i in range(3))
        self.rb = tuple(
            sp.Matrix([k.let(f"rb{i}_{c}", e) for c, e in enumerate(R * b.model.platform[i] * MM)]) for i in range(3)
        )
        # Omega (1/mm): w_3 = Omega p_dot = alpha_dot e_y + beta_dot (-cos alpha, 0, sin alpha)
        ta = [[sph(b.model.ta[i, j]) for j in range(3)] for i in range(3)]
        sa, ca = sph(sp.sin(M.alpha)), sph(sp.cos(M.alpha))
        Om = sp.Matrix([0, 1, 0]) * sp.Matrix([ta[1]]) + sp.Matrix([-ca, 0, sa]) * sp.Matrix([ta[2]])
        self.Om = tool.matrix_lets(k, "Om", Om)

    def jinv_check(self) -> Any:
        """The adjugate of M (J^-1 = diag(1/q) M) after the singularity test; returns M^-1's entries."""
        return self.b.inverse(self.k, self.mb)

    def motion(self, em: Emitter, pd: Any, pdd: Any, td: Any, tdd: Any, omega_dot: bool) -> Motion:
        """The platform's motion for rates pd (mm/s) and accelerations pdd (mm/s^2)."""
        zero = all(sp.sympify(e).is_zero for e in pd)
        om = sp.zeros(3, 1) if zero else em.vec("om", self.Om * sp.Matrix(pd))
        al = self.Om * sp.Matrix(pdd)
        if omega_dot and not zero:
            lets = {st.sym: st.expr for st in self.k.body if isinstance(st, Let)}
            w = self.Om * sp.Matrix(pd)
            al += sum(
                (sp.Matrix([total_derivative(e, p, lets) for e in w]) * v for p, v in zip(self.ps, pd)), sp.zeros(3, 1)
            )
        al = em.vec("al", al)
        return Motion(
            self.R,
            sp.Matrix(pd) * MM,
            sp.Matrix(pdd) * MM,
            om,
            al,
            self.rb,
            self.u,
            self.iL,
            self.rc,
            self.axes,
            self.rotations,
            self.centre,
            tuple(td),
            tuple(tdd),
        )

    def generalized(self, em: Emitter, mo: Motion, gravity: bool) -> list[Any]:
        """Q = (Q_p (N), Q_theta (N m)) of the bodies' inertia and weight."""
        ld = loads(em, mo, self.bodies, gravity)
        Qp = ld.force + KILO * self.Om.T * ld.moment
        return [em(f"Qg{i}", Qp[i]) for i in range(3)] + [em(f"Qg{3 + j}", e) for j, e in enumerate(ld.wrist)]

    def joint_rates(self, pd: Any, td: Any) -> list[Any]:
        """qdot: the legs' rates J^-1 p_dot (m/s), then the wrist's (rad/s)."""
        return [
            self.k.let(f"qd{i}", MM * self.d[i] * sum(self.mb[i][j] * pd[j] for j in range(3))) for i in range(3)
        ] + list(td)

    def friction(self, qdot: Any) -> list[Any]:
        """b qdot + c sign(qdot) per joint (N, N m); sign(0) = 0."""
        bo = self.bodies
        out = []
        for i, v in enumerate(qdot):
            sign = select(sp.Gt(v, 0), 1, select(sp.Lt(v, 0), -1, 0))
            out.append(bo.viscous[i] * v + bo.coulomb[i] * sign)
        return out

    def mass_matrix(self) -> list[Any]:
        """M(s) (SI), symmetric by construction: column c is Q_inertia at s_ddot = e_c, no rates or weight."""
        N = 3 + self.n
        cols = []
        for c in range(N):
            em = Emitter(self.k.let, f"m{c}_")
            e = [sp.Integer(1) if i == c else sp.Integer(0) for i in range(N)]
            mo = self.motion(em, [0] * 3, [KILO * v for v in e[:3]], [0] * self.n, e[3:], omega_dot=False)
            cols.append(self.generalized(em, mo, gravity=False))
        return [[self.k.let(f"M{i}_{j}", cols[min(i, j)][max(i, j)]) for j in range(N)] for i in range(N)]


def _finite(k: Kernel, *args: Arg) -> Any:
    syms = [s for a in args for s in a.symbols]
    k.require(finite(*syms), Status.INVALID_INPUT, " and ".join(a.name for a in args) + " must be finite")


def _efforts(st: _State, inv: Any, Q: Any) -> list[Any]:
    """f = J^T Q_p = diag(q) M^-T Q_p (N), then Q_theta (N m)."""
    legs = [st.k.let(f"f{i}", st.q[i] * sum(inv[j][i] * Q[j] for j in range(3))) for i in range(3)]
    return legs + list(Q[3:])


def inverse_dynamics(b: Builder) -> Kernel:
    N = dof(b.geo)
    s, sd, sdd = _arg("s", "sv", S_DOC, N), _arg("s_dot", "sd", SD_DOC, N), _arg("s_ddot", "sdd", SDD_DOC, N)
    k = Kernel(
        "inverse_dynamics",
        "Inverse dynamics: the efforts that give s_ddot at (s, s_dot)",
        "",
        [s, sd, sdd],
        notes=(
            "tau[DOF] = J^T Q_p and Q_theta of M(s) s_ddot + h(s, s_dot), plus the friction",
            "b qdot + c sign(qdot).",
            *(line.format(inertia="") for line in STATUS_NOTES),
        ),
    )
    st = _State(k, b, s.symbols)
    _finite(k, sd, sdd)
    inv = st.jinv_check()
    em = Emitter(k.let, "")
    pd, td = sd.symbols[:3], sd.symbols[3:]
    mo = st.motion(em, pd, sdd.symbols[:3], td, sdd.symbols[3:], omega_dot=True)
    tau = _efforts(st, inv, st.generalized(em, mo, gravity=True))
    if any(st.bodies.viscous) or any(st.bodies.coulomb):
        tau = [t + fr for t, fr in zip(tau, st.friction(st.joint_rates(pd, td)))]
    k.output("tau", tau, TAU_DOC, (N,), size_text="{NAME}_DOF")
    return k


def gravity_forces(b: Builder) -> Kernel:
    N = dof(b.geo)
    s = _arg("s", "sv", S_DOC, N)
    k = Kernel(
        "gravity_forces",
        "Gravity forces: the efforts that hold the machine at rest at s",
        "",
        [s],
        notes=(
            "tau[DOF] = inverse_dynamics(s, 0, 0): f = J^T Q_p and Q_theta of the bodies' weight.",
            *(line.format(inertia="") for line in STATUS_NOTES),
        ),
    )
    st = _State(k, b, s.symbols)
    inv = st.jinv_check()
    em = Emitter(k.let, "")
    mo = st.motion(em, [0] * 3, [0] * 3, [0] * st.n, [0] * st.n, omega_dot=False)
    k.output("tau", _efforts(st, inv, st.generalized(em, mo, gravity=True)), TAU_DOC, (N,), size_text="{NAME}_DOF")
    return k


def inertia_matrix(b: Builder) -> Kernel:
    N = dof(b.geo)
    s = _arg("s", "sv", S_DOC, N)
    k = Kernel(
        "inertia_matrix",
        "Inertia matrix M(s) of the Lagrangian in s (for computed-torque control)",
        "",
        [s],
        notes=(
            "M[DOF * DOF]: the efforts are tau = diag(J^T, I) (M s_ddot_SI + h) + friction, s_ddot_SI",
            "in m/s^2 and rad/s^2.  SINGULAR (untouched): a leg of zero length.  OUTSIDE_WORKSPACE",
            "(written): p outside the box or a wrist angle outside its limits.  INVALID_INPUT: NaN/inf,",
            "p on the y axis.",
        ),
    )
    st = _State(k, b, s.symbols)
    M = st.mass_matrix()
    k.output("M", [M[i][j] for i in range(N) for j in range(N)], M_DOC, (N, N), size_text="{NAME}_DOF * {NAME}_DOF")
    return k


def forward_dynamics(b: Builder) -> Kernel:
    N = dof(b.geo)
    s, sd, tau = _arg("s", "sv", S_DOC, N), _arg("s_dot", "sd", SD_DOC, N), _arg("tau", "tau", TAU_DOC, N)
    k = Kernel(
        "forward_dynamics",
        "Forward dynamics: s_ddot from M(s) s_ddot = Q(tau) - h(s, s_dot)",
        "",
        [s, sd, tau],
        notes=(
            "s_ddot[DOF] (mm/s^2, rad/s^2); Q = (J^-T (f - friction), tau_wrist - friction), solved by LDL^T.",
            *(
                line.format(
                    inertia=", or the inertia matrix (a pivot of its LDL^T below SINGULAR_TOL times its diagonal entry)"
                )
                for line in STATUS_NOTES
            ),
        ),
    )
    st = _State(k, b, s.symbols)
    _finite(k, sd, tau)
    st.jinv_check()
    M = st.mass_matrix()
    em = Emitter(k.let, "h_")
    pd, td = sd.symbols[:3], sd.symbols[3:]
    mo = st.motion(em, pd, [0] * 3, td, [0] * st.n, omega_dot=True)
    h = st.generalized(em, mo, gravity=True)
    f = list(tau.symbols)
    if any(st.bodies.viscous) or any(st.bodies.coulomb):
        f = [t - fr for t, fr in zip(f, st.friction(st.joint_rates(pd, td)))]
    fq = [k.let(f"fq{i}", st.d[i] * f[i]) for i in range(3)]
    rhs = [k.let(f"rhs{j}", sum(st.mb[i][j] * fq[i] for i in range(3)) - h[j]) for j in range(3)]
    rhs += [k.let(f"rhs{3 + j}", f[3 + j] - h[3 + j]) for j in range(st.n)]
    x = ldlt_solve(k, M, rhs)
    k.output("s_ddot", [KILO * v for v in x[:3]] + x[3:], SDD_DOC, (N,), size_text="{NAME}_DOF")
    return k


def p_motion(b: Builder) -> Kernel:
    """p_dot = J q_dot and p_ddot = J (q_ddot - a), a = (d J^-1 / dt) p_dot the legs' accelerations at
    p_ddot = 0.  With M = diag(q) J^-1 = (1/2) dQ/dp (Q_i = q_i^2), q_i q_dot_i = M_i p_dot gives
    q_dot_i^2 + q_i q_ddot_i = M_i p_ddot + p_dot^T H_i p_dot, H_i = dM_i/dp, so that
    p_ddot = M^-1 (q o q_ddot + q_dot o q_dot - p_dot^T H p_dot) and p_dot = M^-1 (q o q_dot):
    p_dot^T H_i p_dot is the derivative of M_i v (v held) taken symbolically through the kernel's
    own assignments (the chain rule of :func:`total_derivative`), contracted with v = p_dot."""
    ps = symbols_of("p")
    qd, qdd = Arg("q_dot", symbols_of("qv"), QD_DOC), Arg("q_ddot", symbols_of("qa"), QDD_DOC)
    k = Kernel(
        "p_motion",
        "The platform's velocity and acceleration from the legs' (ik_p differentiated, inverted)",
        "",
        [Arg("p", ps, P_DOC), qd, qdd],
        notes=(
            "p_dot = J q_dot, p_ddot = J (q_ddot - (d J^-1 / dt) p_dot): a controller's commanded leg",
            "motion as the dynamics' state rates.  INVALID_INPUT: NaN/inf, or p on the y axis.  SINGULAR",
            "(outputs untouched): a leg of zero length, J^-1 singular.  OUTSIDE_WORKSPACE (outputs",
            "written): p outside the box.",
        ),
    )
    sph = b.from_p(k, ps)
    _, rewrite = b.legs(k, sph, reciprocal=False)
    m = b.half_dq_dp(k, sph, ps)
    q = [_sym_of(k, f"q{i}") for i in range(3)]
    _finite(k, qd, qdd)
    inv = b.inverse(k, m)
    lets = {st.sym: st.expr for st in k.body if isinstance(st, Let)}
    roots = {e.base: r for r, e in lets.items() if isinstance(e, sp.Pow) and e.exp == sp.Rational(1, 2)}
    v = symbols_of("v_held")
    vel = [k.let(f"qq{i}", q[i] * qd.symbols[i]) for i in range(3)]
    pd = [k.let(f"pd{i}", sum(inv[i][j] * vel[j] for j in range(3))) for i in range(3)]
    held = {v[j]: pd[j] for j in range(3)}
    rhs = []
    for i in range(3):
        rate = sum(m[i][j] * v[j] for j in range(3))  # M_i v
        curv = sum(total_derivative(rate, ps[c], lets) * v[c] for c in range(3))  # v^T H_i v
        curv = k.let(f"pHp{i}", rewrite(_named_roots(curv, roots)).xreplace(held))
        rhs.append(k.let(f"qa_net{i}", q[i] * qdd.symbols[i] + qd.symbols[i] ** 2 - curv))
    k.output("p_dot", pd, PD_DOC)
    k.output("p_ddot", [sum(inv[i][j] * rhs[j] for j in range(3)) for i in range(3)], PDD_DOC)
    return k


def _sym_of(k: Kernel, name: str) -> Any:
    return next(st.sym for st in k.body if isinstance(st, Let) and st.sym.name == name)


def _named_roots(expr: Any, roots: dict[Any, Any]) -> Any:
    """Every power radicand**(n/2) of a kernel's square root written as root**n (the derivative of
    a root brings radicand**(-1/2), which must reuse the root already computed)."""

    def match(e: Any) -> bool:
        return e.is_Pow and e.base in roots and e.exp.is_Rational and e.exp.q == 2

    return expr.replace(match, lambda e: roots[e.base] ** int(2 * e.exp))


def ldlt_solve(k: Kernel, M: Any, rhs: Any) -> list[Any]:
    """x with M x = rhs for a symmetric positive definite M, by M = L D L^T unrolled; SINGULAR where
    a pivot D_j is not above SINGULAR_TOL times M_jj (the ratio does not change when a row and
    its column are scaled, so the test does not depend on the units of s)."""
    N = len(rhs)
    L: list[list[Any]] = [[None] * N for _ in range(N)]
    D: list[Any] = [None] * N
    iD: list[Any] = [None] * N
    for j in range(N):
        E = {i: M[i][j] - sum(L[i][c] * L[j][c] * D[c] for c in range(j)) for i in range(j, N)}
        D[j] = k.let(f"D{j}", E[j])
        k.require(
            [Cond(D[j], ">"), Cond(D[j] ** 2, ">", SINGULAR_TOL2 * M[j][j] ** 2)],
            Status.SINGULAR,
            "the inertia matrix is singular here (an LDL^T pivot below the tolerance times its diagonal entry)",
        )
        iD[j] = k.let(f"iD{j}", 1 / D[j])
        for i in range(j + 1, N):
            L[i][j] = k.let(f"L{i}_{j}", E[i] * iD[j])
    y: list[Any] = []
    for i in range(N):
        y.append(k.let(f"y{i}", rhs[i] - sum(L[i][c] * y[c] for c in range(i))))
    x: list[Any] = [None] * N
    for i in reversed(range(N)):
        x[i] = k.let(f"x{i}", y[i] * iD[i] - sum(L[c][i] * x[c] for c in range(i + 1, N)))
    return x
