"""The dynamics as a CasADi user writes it: Lagrange's equations by automatic differentiation.

From the geometry and its ``[dynamics]`` data only (no part of our derivation but R(p)'s trig-free
form, :mod:`derive.bench.formulations`, which every rival of the bench shares), in SI inside
(x = (p in m, theta in rad), the kernels' units outside, as our kernels take and give them):

    bodies' positions     moving: p + R c_m; tube: R c_t; leg i (B_i = p + R b_i, u_i = (B_i - a_i) / |B_i - a_i|):
                          cylinder a_i + e_c u_i, piston B_i - e_p u_i; wrist body j: the point c_j of frame 3 at
                          zero angles moved by [R p; 0 1] E_1 .. E_j (E_k by Rodrigues from sin/cos of theta_k
                          about its axis through its point), orientation R Rot_1 .. Rot_j
    velocities            v = ``ca.jtimes(position, x, x_dot)`` (= ``ca.jacobian(position, x)`` x_dot)
    angular velocities    rigid bodies: w_b = vee(Q^T Q_dot), Q_dot = ``ca.jtimes(Q, x, x_dot)``; leg bodies
                          u x u_dot (the transverse inertia, no axial one)
    T = sum 1/2 m |v|^2 + 1/2 w_b^T I w_b,   V = -sum m g . position
    Lagrange              Q = d/dt dT/dx_dot - dT/dx + dV/dx, with d/dt dT/dx_dot =
                          ``ca.jtimes(dT/dx_dot, x, x_dot) + ca.jtimes(dT/dx_dot, x_dot, x_ddot)``
    efforts               J^-1 = ``ca.jacobian(q, p)`` (q the legs' lengths), f = J^T Q_p by
                          ``ca.solve(J^-T, Q_p)``, the wrist's Q_theta; friction b qdot + c ``ca.sign``(qdot),
                          qdot = (J^-1 p_dot, theta_dot)
    forward               M = ``ca.jacobian(dT/dx_dot, x_dot)``, h = Q at x_ddot = 0, Q(tau) =
                          (J^-T (f - friction), tau_wrist - friction), x_ddot = ``ca.solve(M, Q(tau) - h)``

Code generation: ``ca.Function`` with ``cse: True`` and CasADi's C code generator, as for every
CasADi rival (:func:`derive.bench.rivals.casadi_c`).
"""

from __future__ import annotations

import time

import casadi as ca

from . import formulations
from . import pipeline_access as pa
from .rivals import Rival

FUNCTIONS = formulations.DYNAMICS_FUNCTIONS
MM = 1e-3  # m per mm
# the variants: R(p) in each form of the trig-free model (formulations.FORMS)
VARIANTS = {"casadi_lag": "expanded", "casadi_lag_sc": "sincos"}


def _rodrigues(w, c, s):
    K = ca.SX(ca.DM([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]))
    return ca.SX.eye(3) + s * K + (1 - c) * (K @ K)


def _vee_body(Q, Qd):
    S = Q.T @ Qd
    return ca.vertcat(S[2, 1], S[0, 2], S[1, 0])


def _mat(rows):
    return ca.DM([[float(c) for c in row] for row in rows])


def _vec_m(v):
    return ca.DM([float(c) * MM for c in v])


class Lagrangian:
    """T(x, x_dot), V(x) and the legs' lengths q(x) of the geometry's bodies, in CasADi SX."""

    def __init__(self, geo, form: str, tf: formulations.TrigFree | None = None):
        tf = tf or formulations.trig_free(pa.model.derive(geo))
        dyn = geo.dynamics
        self.n = len(geo.wrist or ())
        N = 3 + self.n
        self.x, self.xd = ca.SX.sym("x", N), ca.SX.sym("xd", N)
        x, xd = self.x, self.xd
        p, theta = x[0:3], x[3:N]
        env = {s: p[i] for i, s in enumerate(tf.p)}
        R = ca.vertcat(*[ca.horzcat(*row) for row in formulations.rotation(tf, form, env, pa.to_sx)])
        g = ca.DM(list(dyn.gravity))
        T, V = 0, 0

        def rate(e):
            return ca.jtimes(e, x, xd)

        def rigid(pos, Q, body):
            nonlocal T, V
            v = rate(pos)
            Qd = ca.reshape(rate(ca.vec(Q)), 3, 3)
            w = _vee_body(Q, Qd)
            T = T + 0.5 * float(body.mass) * ca.dot(v, v) + 0.5 * ca.dot(w, _mat(body.inertia) @ w)
            V = V - float(body.mass) * ca.dot(g, pos)

        rigid(p + R @ _vec_m(dyn.moving.com), R, dyn.moving)
        rigid(R @ _vec_m(dyn.tube.com), R, dyn.tube)
        legs = []
        cy, ps = dyn.cylinder, dyn.piston
        for a, b in zip(tf.base, tf.platform):
            a = _vec_m(a)
            d = p + R @ _vec_m(b) - a
            L = ca.norm_2(d)
            legs.append(L)
            u = d / L
            ud = rate(u)
            w2 = ca.sumsqr(ca.cross(u, ud))
            for pos, body in ((a + float(cy.com) * MM * u, cy), (a + d - float(ps.com) * MM * u, ps)):
                v = rate(pos)
                T = T + 0.5 * float(body.mass) * ca.dot(v, v) + 0.5 * float(body.inertia) * w2
                V = V - float(body.mass) * ca.dot(g, pos)
        if self.n:
            wr = formulations.wrist(geo)
            Q, t = R, p
            for j, (w, c, body) in enumerate(zip(wr.axes, wr.points, dyn.wrist)):
                rot = _rodrigues(w, ca.cos(theta[j]), ca.sin(theta[j]))
                t = t + Q @ ((ca.SX.eye(3) - rot) @ _vec_m(c))
                Q = Q @ rot
                rigid(t + Q @ _vec_m(body.com), Q, body)
        self.T, self.V = T, V
        self.q = ca.vertcat(*legs)
        self.Jinv = ca.jacobian(self.q, p)
        self.viscous = ca.DM([float(v) for v in dyn.viscous])
        self.coulomb = ca.DM([float(v) for v in dyn.coulomb])
        self.friction = bool(any(dyn.viscous) or any(dyn.coulomb))

    def generalized(self, xdd):
        """Q of the bodies' inertia and weight: d/dt dT/dx_dot - dT/dx + dV/dx (N for p, N m for theta)."""
        x, xd = self.x, self.xd
        dT = ca.gradient(self.T, xd)
        return ca.jtimes(dT, x, xd) + ca.jtimes(dT, xd, xdd) - ca.gradient(self.T, x) + ca.gradient(self.V, x)

    def joint_friction(self):
        """b qdot + c sign(qdot), qdot = (J^-1 p_dot in m/s, theta_dot in rad/s)."""
        qdot = ca.vertcat(self.Jinv @ self.xd[0:3], self.xd[3:])
        return self.viscous * qdot + self.coulomb * ca.sign(qdot)


def function(geo, fn: str, form: str, name: str | None = None, tf: formulations.TrigFree | None = None) -> ca.Function:
    """``fn`` (inverse_dynamics or forward_dynamics) by Lagrange's equations in CasADi, with our kernel's
    arguments and units: s, s_dot (mm, mm/s; rad, rad/s), s_ddot (mm/s^2, rad/s^2), tau (N, N m); ``tf``:
    the geometry's trig-free model, when the caller has it."""
    lag = Lagrangian(geo, form, tf)
    N = 3 + lag.n
    scale = ca.DM([MM] * 3 + [1.0] * lag.n)
    s, sd = ca.SX.sym("s", N), ca.SX.sym("s_dot", N)
    if fn == "inverse_dynamics":
        xdd = ca.SX.sym("xdd", N)
        Q = lag.generalized(xdd)
        tau = ca.vertcat(ca.solve(lag.Jinv.T, Q[0:3]), Q[3:])
        if lag.friction:
            tau = tau + lag.joint_friction()
        other = ca.SX.sym("s_ddot", N)
        outs = ca.substitute([tau], [lag.x, lag.xd, xdd], [scale * s, scale * sd, scale * other])
        names = ["s", "s_dot", "s_ddot"], ["tau"]
    elif fn == "forward_dynamics":
        other = ca.SX.sym("tau", N)
        M = ca.jacobian(ca.gradient(lag.T, lag.xd), lag.xd)
        h = lag.generalized(ca.SX.zeros(N))
        eff = other - lag.joint_friction() if lag.friction else other
        rhs = ca.vertcat(lag.Jinv.T @ eff[0:3], eff[3:]) - h
        xdd = ca.solve(M, rhs) / scale
        outs = ca.substitute([xdd], [lag.x, lag.xd], [scale * s, scale * sd])
        names = ["s", "s_dot", "tau"], ["s_ddot"]
    else:
        raise ValueError(f"Lagrange's equations give no {fn}")
    return ca.Function(name or fn, [s, sd, other], outs, *names, {"cse": True})


def rivals(geo, k: pa.Kernel, tf: formulations.TrigFree | None = None) -> list[Rival]:
    """CasADi's generated C of Lagrange's equations for kernel ``k``'s function, each form of R(p)."""
    from .rivals import casadi_c

    if k.name not in FUNCTIONS or geo.dynamics is None:
        return []
    made = []
    for key, form in VARIANTS.items():
        t0 = time.perf_counter()
        text, sizes = casadi_c(function(geo, k.name, form, f"{key}_{k.name}", tf))
        made.append(Rival(key, k.name, text, time.perf_counter() - t0, "casadi", sizes))
    return made
