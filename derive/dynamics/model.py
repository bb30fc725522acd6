"""The rigid-body mechanics of the whole machine, as straight-line SymPy: the generalized forces of
the bodies' inertia and weight, from the kinematics that the kernels derive (derive.kernels.dynamics
gives the platform's motion, the legs' directions and the wrist's rotations as kernel symbols).

The model (docs/dynamics.md): s = (p, theta), the bodies moving, tube, cylinder i, piston i and wrist
body j, Lagrange's equations in s written by virtual power (Kane's form): with each body's velocity
v_b = J_v s_dot of its centre of mass and its angular velocity w_b = J_w s_dot,

    Q_inertia = sum_b J_v^T m_b (a_b - g) + J_w^T (I_b alpha_b + w_b x I_b w_b),

and M(s) s_ddot + h(s, s_dot) = Q_inertia, so that the actuators' generalized forces are
Q = (J^-T f, tau_wrist) = Q_inertia (+ friction, in the efforts).  Every J^T is applied as the
transposed map of velocities, never formed:

* platform points (the moving body, the legs' platform joints B_i, the wrist centre W):
  v = p_dot + w_3 x r, so J_v^T F = F + Omega^T (r x F), Omega = d w_3 / d p_dot;
* the tube turns with the platform about O_0: v = w_3 x r_t, J_v^T F = Omega^T (r_t x F);
* leg i, u = d/L the unit leg vector (d = B_i - a_i, L = |d|): the cylinder's centre of mass
  a_i + e_c u and the piston's B_i - e_p u move with u_dot = (I - u u^T) B_dot / L, both turn with
  w = u x u_dot = u x B_dot / L; the force F_B they load B_i with is
  F_p + (I - u u^T) (e_c F_c - e_p F_p) / L + (N_c + N_p) x u / L;
* wrist body j turns about W with w_j = w_3 + sum_(k <= j) z_k theta_dot_k (z_k its axes in frame
  0): its wrench goes to the platform as a load at W and to each axis k <= j as z_k . (moment
  about W).

A leg body has a transverse inertia I_t about its centre of mass and no axial one: its angular
velocity and acceleration u x u_dot, u x u_ddot are perpendicular to u, so I w = I_t w, w x I w = 0
and I alpha = I_t alpha exactly (the spin about the leg axis carries no energy).

Units: SI (kg, m, s; forces N, moments N m) for everything this module computes.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..geometry import Geometry
from ..model import exact

MM = sp.Rational(1, 1000)       # m per mm


def _vec(values, scale=1) -> sp.Matrix:
    return sp.Matrix([exact(c) * scale for c in values])


def _mat(rows) -> sp.Matrix:
    return sp.Matrix([[exact(c) for c in row] for row in rows])


@dataclass(frozen=True)
class Rigid:
    mass: sp.Expr
    com: sp.Matrix          # m
    inertia: sp.Matrix      # kg m^2, about the centre of mass


@dataclass(frozen=True)
class Leg:
    mass: sp.Expr
    com: sp.Expr            # m along the leg
    inertia: sp.Expr        # kg m^2, transverse


@dataclass(frozen=True)
class Bodies:
    """The geometry's [dynamics] as exact SI values (the file's decimals as written)."""

    gravity: sp.Matrix                  # m/s^2, frame 0
    moving: Rigid                       # com in frame 3 (m)
    tube: Rigid                         # com from O_0 in frame 3's axes (m)
    cylinder: Leg
    piston: Leg
    wrist: tuple                        # Rigid each: com in frame 3 at zero angles (m)
    viscous: tuple                      # 3 + n: N s/m, N m s/rad
    coulomb: tuple                      # 3 + n: N, N m

    @classmethod
    def of(cls, geo: Geometry) -> "Bodies":
        d = geo.dynamics
        if d is None:
            raise ValueError(f"{geo.name}: the geometry has no [dynamics]")

        def rigid(b):
            return Rigid(exact(b.mass), _vec(b.com, MM), _mat(b.inertia))

        def leg(b):
            return Leg(exact(b.mass), exact(b.com) * MM, exact(b.inertia))

        return cls(_vec(d.gravity), rigid(d.moving), rigid(d.tube), leg(d.cylinder), leg(d.piston),
                   tuple(rigid(w) for w in d.wrist), tuple(exact(v) for v in d.viscous),
                   tuple(exact(v) for v in d.coulomb))


@dataclass(frozen=True)
class Motion:
    """The state's kinematics at one call, as kernel expressions (SI).  A pass with zero rates gives
    numbers 0 here, and SymPy drops their terms."""

    R: sp.Matrix                # platform orientation R(p)
    p_dot: sp.Matrix            # m/s
    p_ddot: sp.Matrix           # m/s^2
    omega: sp.Matrix            # w_3 (rad/s)
    alpha: sp.Matrix            # w_3 dot (rad/s^2)
    rb: tuple                   # R b_i (m), the legs' platform joints from O_3
    u: tuple                    # unit leg vectors
    iL: tuple                   # 1 / leg lengths (1/m)
    rc: sp.Matrix | None        # R c (m), the wrist centre W from O_3
    axes: tuple                 # z_k = R Rot_(k-1) w_k, the wrist axes in frame 0
    rotations: tuple            # R Rot_j, the wrist bodies' orientations (j = 1 .. n)
    centre: sp.Matrix | None    # c (m, frame 3): the wrist centre
    theta_dot: tuple            # rad/s
    theta_ddot: tuple           # rad/s^2


@dataclass(frozen=True)
class Loads:
    """Q_p = force + Omega^T moment (N; Omega in 1/m), Q_theta = wrist (N m)."""

    force: sp.Matrix
    moment: sp.Matrix
    wrist: list


class Emitter:
    """Names each intermediate (a kernel ``let``); numbers stay numbers so that zero terms vanish."""

    def __init__(self, let, prefix: str):
        self._let, self.prefix = let, prefix

    def __call__(self, name: str, expr):
        expr = sp.sympify(expr)
        return expr if expr.is_number else self._let(self.prefix + name, expr)

    def vec(self, name: str, v) -> sp.Matrix:
        return sp.Matrix([self(f"{name}{i}", v[i]) for i in range(3)])


def _point_acc(mo: Motion, r):
    return mo.p_ddot + mo.alpha.cross(r) + mo.omega.cross(mo.omega.cross(r))


def _euler(em: Emitter, tag: str, Rb, inertia, omega, alpha):
    """I alpha + w x I w (N m, frame 0) for a body of orientation Rb, computed in its own axes."""
    wb = em.vec(f"{tag}wb", Rb.T * omega) if any(not e.is_zero for e in omega) else sp.zeros(3, 1)
    ab = em.vec(f"{tag}ab", Rb.T * alpha) if any(not e.is_zero for e in alpha) else sp.zeros(3, 1)
    nb = inertia * ab + wb.cross(inertia * wb)
    return em.vec(f"{tag}N", Rb * nb)


def loads(em: Emitter, mo: Motion, bodies: Bodies, gravity: bool = True) -> Loads:
    """The generalized forces of the bodies' inertia and weight: Q_inertia of the module's docstring."""
    g = bodies.gravity if gravity else sp.zeros(3, 1)
    force, moment = sp.zeros(3, 1), sp.zeros(3, 1)
    n = len(mo.axes)
    wrist = [sp.Integer(0)] * n

    # the moving body: centre of mass R c_m from O_3
    mv = bodies.moving
    if mv.mass or mv.inertia.norm():
        r = em.vec("mv_r", mo.R * mv.com)
        F = em.vec("mv_F", mv.mass * (_point_acc(mo, r) - g))
        N = _euler(em, "mv_", mo.R, mv.inertia, mo.omega, mo.alpha)
        force += F
        moment += em.vec("mv_M", r.cross(F) + N)

    # the tube: turns with the platform about O_0, its centre of mass at R c_t from O_0
    tb = bodies.tube
    if tb.mass or tb.inertia.norm():
        r = em.vec("tb_r", mo.R * tb.com)
        a = mo.alpha.cross(r) + mo.omega.cross(mo.omega.cross(r))
        F = em.vec("tb_F", tb.mass * (a - g))
        N = _euler(em, "tb_", mo.R, tb.inertia, mo.omega, mo.alpha)
        moment += em.vec("tb_M", r.cross(F) + N)

    # the legs
    cy, ps = bodies.cylinder, bodies.piston
    if cy.mass or ps.mass or cy.inertia or ps.inertia:
        for i in range(3):
            force_i, moment_i = _leg(em, f"l{i}_", mo, i, cy, ps, g)
            force += force_i
            moment += moment_i

    # the wrist bodies: they turn about W = p + R c
    if n:
        rc = mo.rc
        aW = em.vec("W_a", _point_acc(mo, rc))
        om, al = mo.omega, mo.alpha
        for j, body in enumerate(bodies.wrist):
            z = mo.axes[j]
            td, tdd = mo.theta_dot[j], mo.theta_ddot[j]
            al = em.vec(f"w{j}_al", al + z * tdd + om.cross(z * td))
            om = em.vec(f"w{j}_om", om + z * td)
            if not (body.mass or body.inertia.norm()):
                continue
            Rj = mo.rotations[j]
            r = em.vec(f"w{j}_r", Rj * (body.com - mo.centre))
            F = em.vec(f"w{j}_F", body.mass * (aW + al.cross(r) + om.cross(om.cross(r)) - g))
            N = _euler(em, f"w{j}_", Rj, body.inertia, om, al)
            MW = em.vec(f"w{j}_MW", r.cross(F) + N)
            force += F
            moment += rc.cross(F) + MW
            for k in range(j + 1):
                wrist[k] += mo.axes[k].dot(MW)
    return Loads(force, moment, wrist)


def _leg(em: Emitter, tag: str, mo: Motion, i: int, cy: Leg, ps: Leg, g):
    """Leg i's cylinder and piston: the load F_B at B_i, as (force, moment about O_3)."""
    u, iL, rb = mo.u[i], mo.iL[i], mo.rb[i]
    moving = any(not e.is_zero for e in mo.p_dot) or any(not e.is_zero for e in mo.omega)
    Bdd = em.vec(f"{tag}Bdd", _point_acc(mo, rb))
    if moving:
        Bd = em.vec(f"{tag}Bd", mo.p_dot + mo.omega.cross(rb))
        Ld = em(f"{tag}Ld", u.dot(Bd))
        ud = em.vec(f"{tag}ud", (Bd - u * Ld) * iL)
        Ldd = em(f"{tag}Ldd", ud.dot(Bd) + u.dot(Bdd))
        udd = em.vec(f"{tag}udd", (Bdd - u * Ldd - 2 * Ld * ud) * iL)
    else:       # at rest: L_dot = 0, u_dot = 0
        Ldd = em(f"{tag}Ldd", u.dot(Bdd))
        udd = em.vec(f"{tag}udd", (Bdd - u * Ldd) * iL)
    Fc = cy.mass * (cy.com * udd - g)
    Fp = em.vec(f"{tag}Fp", ps.mass * (Bdd - ps.com * udd - g))
    side = em.vec(f"{tag}S", cy.com * Fc - ps.com * Fp)
    perp = side - u * u.dot(side)
    N = (cy.inertia + ps.inertia) * u.cross(udd)
    FB = em.vec(f"{tag}FB", Fp + (perp + N.cross(u)) * iL)
    return FB, rb.cross(FB)
