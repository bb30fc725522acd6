"""A second, independent formulation of the dynamics, for the verification: d'Alembert's principle
(Newton-Euler by virtual work) on the bodies' positions alone, differentiated numerically in mpmath.

Where the kernels propagate velocities and accelerations body by body with the formulas of
:mod:`derive.dynamics.model`, this module writes only each body's position and orientation as a
function of s = (p, theta) (R(p) and the leg vectors of :mod:`derive.model`, the product of
exponentials T_3(p) E_1 .. E_j for the wrist bodies, exact SymPy evaluated by mpmath at DIGITS
digits) and takes every derivative by central differences of step H along the trajectory
s(t) = s + s_dot t + s_ddot t^2 / 2 and along each coordinate (truncation H^2 ~ 1e-36, rounding
10^-DIGITS / H^2 ~ 1e-24: far below a double's 1e-16):

    v, a = dc/dt, d^2c/dt^2;  w = vee(R_dot R^T), alpha = vee(skew(R_ddot R^T));  legs: w = u x u_dot,
    alpha = u x u_ddot, inertia I_t (1 - u u^T) (the spin about the axis carries no energy);
    J_v = dc/ds, J_w = vee(dR/ds R^T) (legs: u x du/ds);
    Q = sum_b J_v^T m (a - g) + J_w^T (I alpha + w x I w),   M = sum_b m J_v^T J_v + J_w^T I J_w;
    T = sum_b m |v|^2 / 2 + w^T I w / 2,  V = - sum_b m g . c;
    f = J^T Q_p, J^-1 = dq/dp (the leg lengths differentiated the same way).

SI inside (p in m); the methods take and give the kernels' units (mm, rad; N, N m).
"""

from __future__ import annotations

import mpmath
import sympy as sp

from ..conventions.tolerances import DYNAMICS_REFERENCE_DIGITS
from ..geometry import Geometry
from ..machine.common import THETA, rodrigues
from ..model import parallel as M
from .model import MM, Bodies

DIGITS = DYNAMICS_REFERENCE_DIGITS
H = mpmath.mpf("1e-18")
P_SI = sp.symbols("px_m py_m pz_m", real=True)


def _vee(A):
    return mpmath.matrix([(A[2, 1] - A[1, 2]) / 2, (A[0, 2] - A[2, 0]) / 2, (A[1, 0] - A[0, 1]) / 2])


def _cross(a, b):
    return mpmath.matrix([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _dot(a, b):
    return sum(a[i] * b[i] for i in range(len(a)))


def _mp(e):
    return mpmath.mpf(sp.Rational(e).p) / sp.Rational(e).q


_EVALUATED = 4096  # positions kept per reference (a state and its 2 (3 + n) + 2 neighbours, many states)


class DynamicsReference:
    """The machine's dynamics in mpmath, from the bodies' positions alone."""

    def __init__(self, geo: Geometry):
        self.geo = geo
        self.n = len(geo.wrist or ())
        self.bodies = Bodies.of(geo)
        self.s = list(P_SI) + list(THETA[: self.n])
        self._layout, flat = self._positions()
        self._f = sp.lambdify(self.s, flat, modules="mpmath", cse=True)
        # the positions at a state, by (working precision, state): the central differences of the
        # Jacobians at s are the same for every kernel called at s, whatever its velocities
        self._evaluated: dict = {}
        bo = self.bodies
        with mpmath.workdps(DIGITS):
            self.g = mpmath.matrix([_mp(c) for c in bo.gravity])
            self.viscous = [_mp(v) for v in bo.viscous]
            self.coulomb = [_mp(v) for v in bo.coulomb]

    def _positions(self):
        """The flat list of every body's centre of mass, orientation (or leg direction) and the
        leg lengths, and how to read it: (kind, mass, inertia) per body."""
        bo = self.bodies
        X, Y, Z = P_SI
        rho, r = sp.sqrt(X**2 + Z**2), sp.sqrt(X**2 + Y**2 + Z**2)
        model = M.derive(self.geo).numeric
        R = model.R.xreplace(M.TRIG).xreplace({M.sa: X / rho, M.ca: Z / rho, M.sb: Y / r, M.cb: rho / r})
        p = sp.Matrix(P_SI)
        layout, flat, lengths = [], [], []

        def rigid(mass, c, rot, inertia):
            layout.append(("rigid", mass, inertia))
            flat.extend(list(c) + list(rot))

        rigid(bo.moving.mass, p + R * bo.moving.com, R, bo.moving.inertia)
        rigid(bo.tube.mass, R * bo.tube.com, R, bo.tube.inertia)
        for a, b in zip(model.base, model.platform):
            B = p + R * b * MM
            d = B - a * MM
            L = sp.sqrt(d.dot(d))
            u = d / L
            lengths.append(L)
            for body, c in ((bo.cylinder, a * MM + bo.cylinder.com * u), (bo.piston, B - bo.piston.com * u)):
                layout.append(("leg", body.mass, body.inertia))
                flat.extend(list(c) + list(u))
        T = sp.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        for j, body in enumerate(bo.wrist):
            ax = self.geo.wrist[j]
            w = sp.Matrix([M.exact(c) for c in ax.direction])
            rot = rodrigues(w / sp.sqrt(w.dot(w)), sp.cos(THETA[j]), sp.sin(THETA[j]))
            E = sp.eye(4)
            E[:3, :3], E[:3, 3] = rot, (sp.eye(3) - rot) * sp.Matrix([M.exact(c) for c in ax.point]) * MM
            T = T * E
            rigid(body.mass, T[:3, :3] * body.com + T[:3, 3], T[:3, :3], body.inertia)
        return layout, flat + lengths

    def _kept(self, key, make):
        """The value kept under ``key`` (with the working precision), made by ``make()`` once."""
        key = (mpmath.mp.dps, *key)
        if key not in self._evaluated:
            if len(self._evaluated) >= _EVALUATED:
                self._evaluated.clear()
            self._evaluated[key] = make()
        return self._evaluated[key]

    def _eval(self, s):
        return self._kept(("positions", *s), lambda: self._positions_at(s))

    def _positions_at(self, s):
        vals = self._f(*s)
        out, at = [], 0
        for kind, _, _ in self._layout:
            c = mpmath.matrix(vals[at : at + 3])
            if kind == "rigid":
                out.append((c, mpmath.matrix([vals[at + 3 + 3 * i : at + 6 + 3 * i] for i in range(3)])))
                at += 12
            else:
                out.append((c, mpmath.matrix(vals[at + 3 : at + 6])))
                at += 6
        return out, vals[at : at + 3]

    @staticmethod
    def _si(v, n):
        def mp(c):
            return c if isinstance(c, mpmath.mpf) else mpmath.mpf(float(c))

        return [mp(c) / 1000 for c in v[:3]] + [mp(c) for c in v[3 : 3 + n]]

    def _state(self, s, s_dot, s_ddot):
        """Per body (J_v columns, J_w columns, v, w, a, alpha, mass, inertia in frame 0), the leg
        lengths' Jacobian J^-1 and q_dot (SI); kept by state, as forward_dynamics and the inertia
        matrix at one s share it."""
        s, sd, sdd = self._si(s, self.n), self._si(s_dot, self.n), self._si(s_ddot, self.n)
        return self._kept(("state", *s, *sd, *sdd), lambda: self._state_at(s, sd, sdd))

    def _state_at(self, s, sd, sdd):
        N = 3 + self.n
        at = lambda t: [s[i] + sd[i] * t + sdd[i] * t * t / 2 for i in range(N)]  # noqa: E731
        (b0, _), (bp, _), (bm, _) = self._eval(at(0)), self._eval(at(H)), self._eval(at(-H))
        cols = []
        for k in range(N):
            e = [H if i == k else 0 for i in range(N)]
            cols.append((self._eval([s[i] + e[i] for i in range(N)]), self._eval([s[i] - e[i] for i in range(N)])))
        jinv = mpmath.matrix([[(cols[k][0][1][i] - cols[k][1][1][i]) / (2 * H) for k in range(3)] for i in range(3)])
        out = []
        for idx, (kind, mass, inertia) in enumerate(self._layout):
            c, X0 = b0[idx]
            v = (bp[idx][0] - bm[idx][0]) / (2 * H)
            a = (bp[idx][0] - 2 * c + bm[idx][0]) / (H * H)
            Xd = (bp[idx][1] - bm[idx][1]) / (2 * H)
            Xdd = (bp[idx][1] - 2 * X0 + bm[idx][1]) / (H * H)
            Jv = [(cols[k][0][0][idx][0] - cols[k][1][0][idx][0]) / (2 * H) for k in range(N)]
            dX = [(cols[k][0][0][idx][1] - cols[k][1][0][idx][1]) / (2 * H) for k in range(N)]
            if kind == "rigid":
                Iw = X0 * mpmath.matrix([[_mp(e) for e in row] for row in inertia.tolist()]) * X0.T
                w, al = _vee(Xd * X0.T), _vee(Xdd * X0.T)
                Jw = [_vee(d * X0.T) for d in dX]
            else:
                u = X0
                Iw = _mp(inertia) * (mpmath.eye(3) - u * u.T)
                w, al = _cross(u, Xd), _cross(u, Xdd)
                Jw = [_cross(u, d) for d in dX]
            out.append((Jv, Jw, v, w, a, al, _mp(mass), Iw))
        qdot = list(jinv * mpmath.matrix(sd[:3])) + sd[3:]
        return out, jinv, qdot

    # -- what the kernels compute ----------------------------------------------------------------

    def generalized(self, s, s_dot, s_ddot, gravity: bool = True):
        """Q of the bodies' inertia and weight (N for p in m, N m), J^-1 and q_dot (m/s, rad/s)."""
        with mpmath.workdps(DIGITS):
            bodies, jinv, qdot = self._state(s, s_dot, s_ddot)
            g = self.g if gravity else mpmath.matrix(3, 1)
            Q = [mpmath.mpf(0)] * (3 + self.n)
            self.last_magnitude = [mpmath.mpf(0)] * (3 + self.n)  # sum of |terms|: the scale of Q
            for Jv, Jw, _v, w, a, al, mass, Iw in bodies:
                F = mass * (a - g)
                Nm = Iw * al + _cross(w, Iw * w)
                terms = [(_dot(Jv[k], F), _dot(Jw[k], Nm)) for k in range(len(Q))]
                Q = [Q[k] + t[0] + t[1] for k, t in enumerate(terms)]
                self.last_magnitude = [m + abs(t[0]) + abs(t[1]) for m, t in zip(self.last_magnitude, terms)]
            return Q, jinv, qdot

    def joint_rates(self, s, s_dot):
        """(qdot: the legs' rates J^-1 p_dot (m/s), then the wrist's (rad/s); J^-1)."""
        with mpmath.workdps(DIGITS):
            _, jinv, qdot = self._state(s, s_dot, [0.0] * (3 + self.n))
            return qdot, jinv

    def p_motion(self, p, q_dot, q_ddot):
        """The platform's velocity (mm/s) and acceleration (mm/s^2) for the legs' rates q_dot (mm/s)
        and accelerations q_ddot (mm/s^2) at p (mm): p_dot = J q_dot, p_ddot = J (q_ddot - a), a the
        legs' second difference along p + p_dot t; with J^-1 and a (m/s^2)."""
        N = 3 + self.n
        zero = [0.0] * N
        with mpmath.workdps(DIGITS):
            _, jinv, _ = self._state(list(p) + zero[3:], zero, zero)
            J = mpmath.inverse(jinv)
            pd = J * mpmath.matrix(self._si(q_dot, 0))
            s = self._si(p, 0) + [mpmath.mpf(0)] * self.n
            L = [self._eval([s[i] + (pd[i] * t if i < 3 else 0) for i in range(N)])[1] for t in (H, 0, -H)]
            a = mpmath.matrix([(L[0][i] - 2 * L[1][i] + L[2][i]) / (H * H) for i in range(3)])
            pdd = J * (mpmath.matrix(self._si(q_ddot, 0)) - a)
            return [1000 * c for c in pd], [1000 * c for c in pdd], jinv, a

    def leg_lengths(self, p) -> list:
        """The legs' lengths |B_i - a_i| (mm) at p (mm)."""
        with mpmath.workdps(DIGITS):
            return [1000 * c for c in self._eval(self._si(p, 0) + [mpmath.mpf(0)] * self.n)[1]]

    def friction(self, qdot):
        return [self.viscous[i] * v + self.coulomb[i] * mpmath.sign(v) for i, v in enumerate(qdot)]

    def inverse_dynamics(self, s, s_dot, s_ddot, friction: bool = True) -> list:
        """The efforts (N, N m)."""
        with mpmath.workdps(DIGITS):
            Q, jinv, qdot = self.generalized(s, s_dot, s_ddot)
            f = mpmath.lu_solve(jinv.T, mpmath.matrix(Q[:3]))
            tau = [f[i] for i in range(3)] + Q[3:]
            return [t + fr for t, fr in zip(tau, self.friction(qdot))] if friction else tau

    def gravity_forces(self, s) -> list:
        zero = [0.0] * (3 + self.n)
        return self.inverse_dynamics(s, zero, zero, friction=False)

    def inertia_matrix(self, s):
        """M (SI), sum_b m J_v^T J_v + J_w^T I J_w."""
        N = 3 + self.n
        zero = [0.0] * N
        with mpmath.workdps(DIGITS):
            bodies, _, _ = self._state(s, zero, zero)
            Mm, self.last_magnitude = mpmath.matrix(N, N), mpmath.matrix(N, N)
            for Jv, Jw, _, _, _, _, mass, Iw in bodies:
                for i in range(N):
                    for j in range(N):
                        lin, rot = mass * _dot(Jv[i], Jv[j]), _dot(Jw[i], Iw * Jw[j])
                        Mm[i, j] += lin + rot
                        self.last_magnitude[i, j] += abs(lin) + abs(rot)
            return Mm

    def forward_dynamics(self, s, s_dot, tau) -> list:
        """s_ddot (mm/s^2, rad/s^2)."""
        N = 3 + self.n
        with mpmath.workdps(DIGITS):
            h, jinv, qdot = self.generalized(s, s_dot, [0.0] * N)
            eff = [mpmath.mpf(float(t)) - fr for t, fr in zip(tau, self.friction(qdot))]
            Q = list(jinv.T * mpmath.matrix(eff[:3])) + eff[3:]
            x = mpmath.lu_solve(self.inertia_matrix(s), mpmath.matrix([Q[k] - h[k] for k in range(N)]))
            return [1000 * x[i] for i in range(3)] + [x[3 + j] for j in range(self.n)]

    def energy(self, s, s_dot):
        """(kinetic, potential) energy (J)."""
        N = 3 + self.n
        with mpmath.workdps(DIGITS):
            bodies, _, _ = self._state(s, s_dot, [0.0] * N)
            T = sum(mass * _dot(v, v) / 2 + _dot(w, Iw * w) / 2 for _, _, v, w, _, _, mass, Iw in bodies)
            values, _ = self._eval(self._si(s, self.n))
            V = -sum(mass * _dot(self.g, c) for (_, mass, _), (c, _) in zip(self._layout, values))
            return T, V
