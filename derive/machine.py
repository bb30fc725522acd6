"""The whole machine: the parallel structure, a spherical wrist and a tool, derived and solved.

This module is the mathematical core of the whole-machine feature; the kernel builder, the
backends and the verifier take it as their input later.  It offers, for a geometry with a
``[wrist]`` and/or a ``[tool]`` (:mod:`derive.geometry` validates both):

(i)   :class:`Machine`: the SymPy model: T_3(p) (trig-free in p, and in x), the wrist's
      exponentials, T_tool(p, theta), the closed-form inverse kinematics as straight-line steps with
      every branch explicit (:class:`InverseKinematics`), the 6 x N Jacobian (:class:`MachineJacobian`)
      and the wrist's singular set in the joints (:meth:`Machine.wrist_singularity`);

(ii)  :class:`Reference`: those expressions evaluated in mpmath at 40 digits (for the verifier);
(iii) :class:`NumpyMachine`: a plain numpy reference implementation of ``tool_pose``, ``tool_ik``,
      ``tool_jacobian`` and ``tool_fk`` with the semantics of the C API to come.

Conventions (as in :mod:`derive.model`): mm and rad; R = R_y(alpha) R_x(-beta); p = r R e_z, so
R e_z = p / |p|; trig-free in p with rho = sqrt(x^2 + z^2), r = |p|, sin(alpha) = x/rho,
cos(alpha) = z/rho, sin(beta) = y/r, cos(beta) = rho/r.  A pose T[12] is the position (mm, frame 0)
then the rotation matrix, row-major.  Joints are {q1, q2, q3, theta_1 .. theta_n}, N = 3 + n.

The forward map
---------------
Product of exponentials, with E_j(theta) = [Rot(w_j, theta), (I - Rot(w_j, theta)) c_j], the
rotation by theta about the line through c_j along the unit w_j (both in frame 3 at zero angles;
Rot by Rodrigues: I + sin(theta) [w]x + (1 - cos(theta)) [w]x^2) and T_tool0 = [R0, t0]:

    T_tool(p, theta) = T_3(p) E_1(theta_1) ... E_n(theta_n) T_tool0,   T_3(p) = [R(p), p].

E_j depends on the line only, not on the point chosen on it.  The geometry guarantees a
spherical wrist: every axis passes through c = (0, 0, h) on the platform's z axis.  Then
E_1 ... E_n = [Q, (I - Q) c] with Q = Rot_1 ... Rot_n, and

    P  = p + R(p) (c + Q (t0 - c)),      R_tool = R(p) Q R0.

Inverse kinematics (closed form, every branch)
----------------------------------------------
1. The wrist centre, W = p + R(p) c, from the target (P, R_t) alone:
   n = 3:  W = P - R_t R0^-1 (t0 - c);
   n = 2:  W = P - l z_t, z_t = R_t e_z the target tool axis and l = (t0 - c) . u the signed
           distance of the tool point from c along the tool axis u = R0 e_z at zero angles
           (the geometry checks that t0 lies on that line; only P and z_t are matched).
2. p from W.  R e_z = p / r gives W = p (1 + h/r): W is parallel to p with |W| = r + h, since the
   geometry has h > -r_min (so r + h > 0 over the workspace).  Hence r = |W| - h,
   p = W (|W| - h) / |W|, and R(p) = R(W) (R depends on the direction only).  The other root,
   r = -(|W| + h) with p opposite to W, needs r < -h < r_min: never in the workspace, dropped.
   No solution when |W| <= max(h, 0) (r <= 0, or W = 0); alpha is undefined when W is on the y
   axis (W_x = W_z = 0).  Both are INVALID_INPUT.
3. The legs q_i = |p + R b_i - a_i| (the model's Q_i, with sines and cosines of W).
4. The wrist: Rot_1(theta_1) Rot_2(theta_2) u = v, with
   n = 3:  u = w_3, v = Q_d w_3, Q_d = R(W)^T R_t R0^-1 (Rot_3 fixes w_3);
   n = 2:  u = R0 e_z, v = R(W)^T z_t.
   Paden-Kahan subproblem 2 (axes through one point, w_1 x w_2 != 0): z = Rot_2 u = Rot_1^-1 v
   has w_2 . z = w_2 . u, w_1 . z = w_1 . v and |z| = |u|, so z = a w_1 + b w_2 + g (w_1 x w_2) with
       a = (w_1.v - c12 w_2.u) / (1 - c12^2),   b = (w_2.u - c12 w_1.v) / (1 - c12^2),
       g = +-sqrt(N / (1 - c12^2)),   c12 = w_1 . w_2,
       N = |u|^2 - a^2 - b^2 - 2 a b c12 = |w_1 x v|^2 - (w_2.u - c12 w_1.v)^2 / (1 - c12^2)
   (N is the squared part of z out of the plane of w_1, w_2; the second form, used, does not
   cancel near the singularity, where the first loses all digits of g: measured 5e-11 mm instead of
   5e-13 mm on the A/C head's round trip).  Two branches (sign of g); N < 0: the orientation is
   out of the wrist's reach (possible only when w_2 is not orthogonal to w_1 and to u: then w_1 . z
   sweeps less than [-1, 1]).  Then subproblem 1 twice: theta_2 turns u into z about w_2, theta_1
   turns z into v about w_1,
       theta = atan2(w . (a' x b'), a' . b'),   a' = a - (w.a) w,  b' = b - (w.b) w   (a into b about w)
   (the projections keep a' . b' accurate when a and b are nearly along w).

   n = 3: theta_3 from M_3 = Rot_2^T Rot_1^T Q_d, a rotation about w_3: with e a unit vector
   orthogonal to w_3 and f = w_3 x e, theta_3 = atan2(f . M_3 e, e . M_3 e).  Rot_1 and Rot_2 are
   built from the cosines and sines normalised from the atan2 arguments (no trig call), and
   because theta_3 is computed from the theta_1 actually obtained it compensates theta_1's error
   near a singularity, so T is reproduced to rounding however close one is.
   For the orthogonal wrists shipped (z-y-z; C then A) N = 1 - (w_1.v)^2 >= 0 and the branches
   are (theta_1, theta_2, theta_3) and (theta_1 + pi, -theta_2, theta_3 + pi) (n = 2: without theta_3).
5. Singularity.  v parallel to w_1 (n = 3: the first and the last axis aligned, Rot_1 Rot_2 w_3 = +-w_1;
   n = 2: the tool axis along the first axis): then Rot_1 fixes v, z = v is forced (one theta_2),
   and only theta_1 + theta_3 (n = 3) or nothing (n = 2) depends on theta_1: theta_1 is the
   undetermined angle.  The measure is scale-free: s = |w_1 x v| / |v|, the sine of the angle
   between the first axis and the current last axis (or tool axis); for an orthogonal wrist it is
   |sin theta_2| (n = 3) and equals |det| of the wrist's 3 x 3 angular Jacobian.  SINGULAR when
   s <= SINGULAR_TOL (1e-10, the value of the parallel kernels' TRICEPT_SINGULAR_TOL in double).
   There theta_1 is kept (ref's value, 0 without ref), theta_2 = subproblem 1 of u into
   Rot_1^T v about w_2, theta_3 from M_3 as above; T is then reproduced to O(s) <= 1e-10 in
   orientation.  (A non-orthogonal wrist also folds where g = 0 with v not along w_1: there the
   two branches meet, the Jacobian loses rank, but the solution is unique: not flagged.)
6. A tool rigidly on the platform ([tool] without [wrist]): P = p + R t0 = R (t_x, t_y, r + t_z)
   because p = r R e_z.  Hence (r + t_z)^2 = |P|^2 - t_x^2 - t_y^2 =: S, s = r + t_z = eps sqrt(S);
   the y row, c_beta t_y + s_beta s = P_y, gives with L = t_y^2 + s^2 and D = P_x^2 + P_z^2 - t_x^2
       c_beta = (P_y t_y - kappa s sqrt(D)) / L,    s_beta = (P_y s + kappa t_y sqrt(D)) / L,
   and with u_3 = c_beta s - s_beta t_y the x and z rows give
       c_alpha = (P_x t_x + P_z u_3) / (P_x^2 + P_z^2),   s_alpha = (P_x u_3 - P_z t_x) / (P_x^2 + P_z^2).
   Four branches (eps, kappa = +-1); physical: r > 0, |alpha|, |beta| < 90 deg (c_alpha, c_beta > 0).
   (eps, kappa) = (+1, -1) is the continuation of the tool-less solution (t = 0 gives
   c_beta = rho/r); kappa = +1 is physical only where the elevation of P plus the angle
   atan(t_y / s) exceeds 90 deg, and eps = -1 needs t_z < -sqrt(S).  Rule: among the physical
   branches, one inside the workspace box, then (+1, -1) first.  S < 0, D < 0, P on the y axis or
   no physical branch: INVALID_INPUT.  Only the tool point is matched; the orientation is the
   platform's.

The Jacobian (6 x N, rows: linear velocity of the tool point (mm/s), angular velocity (rad/s),
both in frame 0)
---------------------------------------------------------------------------------------------
The platform turns with p: Rdot R^T = [omega_3]x, omega_3 = alpha_dot e_y + beta_dot (-c_alpha, 0, s_alpha),
so omega_3 = Omega(p) p_dot with alpha_dot, beta_dot the rows of T_A = dx/dp (trig-free).  Per unit
p_dot the tool twist is G(p, theta) = [I - [P - p]x Omega; Omega] (6 x 3), and the leg columns are
G J, J = (J^-1)^-1 = dp/dq of the parallel structure (J^-1 = dq/dp, :mod:`derive.model`).  Wrist
column j: omega_j = R(p) Rot_1 ... Rot_(j-1) w_j, v_j = omega_j x (P - c_j) with c_j the axis'
point in frame 0 (the wrist centre W for every j).  The wrist's singularity leaves this matrix
well defined (rank 5); J^-1 singular makes it SINGULAR.

Conventions of the numpy reference (and of the C API to come)
-------------------------------------------------------------
* Statuses (the C codes): OK 0, OUTSIDE_WORKSPACE 1, SINGULAR 2, INVALID_INPUT 3, NOT_CONVERGED 4.
  Precedence INVALID_INPUT > SINGULAR > OUTSIDE_WORKSPACE > OK.  INVALID_INPUT leaves the
  outputs untouched (NaN in Python).  ``tool_ik`` is the one function that writes its outputs on
  SINGULAR; ``tool_jacobian`` (J^-1 singular) and ``tool_fk`` (from dk_newton) do not.
* tool_ik INVALID_INPUT: a NaN or inf in T or ref; T's rotation not orthonormal
  (max |R_t^T R_t - I| > ORTHONORMAL_TOL = 1e-6, or det <= 0; the rigid-tool form ignores the
  rotation but it must be finite); |W| <= max(h, 0); W on the y axis; the orientation out of the
  wrist's reach (N < -REACH_TOL = 1e-12); rigid tool: no physical branch.
* OUTSIDE_WORKSPACE (outputs written): p outside the (r, alpha, beta) box, or a wrist angle
  outside its limits on the branch returned (no branch fits them).  tool_pose, tool_jacobian and
  tool_fk test the angles as given (no multiple of 2 pi is taken off).
* tool_jacobian: INVALID_INPUT for NaN/inf or p on the y axis; SINGULAR when J^-1 is, by the
  kernels' test |det J^-1| <= JINV_SINGULAR_TOL (1e-10) times the product of its row norms.
* Angles.  Branch angles come from atan2 in (-pi, pi].  Relative to ref, an angle is reported as
  ref + wrap(theta - ref) (wrap to [-pi, pi)), the representative nearest ref; without ref as the
  principal value.  If that lies outside the joint's limits and a shift by a multiple of 2 pi
  (the smallest that works) brings it inside, it is shifted.
* Branch choice.  The distance of a branch from ref is sum_j wrap(theta_j - ref_j)^2 over the
  wrist angles (modulo 2 pi; the legs are the same on every branch).  Branches whose angles all
  fit their limits are preferred; among the candidates the nearest ref (ties: the larger
  principal theta_2), or without ref the one with the larger principal theta_2, i.e. theta_2 >= 0
  for the orthogonal wrists where the branches have opposite theta_2.
* At a singularity the one solution is returned with theta_1 = ref's theta_1 exactly (0 without
  ref), the other angles represented as above, status SINGULAR (before OUTSIDE_WORKSPACE).
* ref holds N entries; the legs' entries are not used but must be finite.

For the kernel builder
----------------------
:attr:`Machine.inverse_kinematics` is a straight-line program: ``steps`` (shared), ``checks`` (each
placed after the steps it reads), per branch its own ``steps`` and ``joints``.  The regular wrist
branches use sqrt and exactly one atan2 per wrist angle, and one two-way select (the guard of a
normaliser that vanishes only where the singular branch is taken); the singular branch takes
theta_1 as an input (``THETA_FREE``) and calls sin and cos of it.  tool_pose and the Jacobian
(:attr:`Machine.jacobian`) need sin and cos of each wrist angle, nothing else beyond sqrt.  The
branch choice, the representation relative to ref and the limits are selects on the branches'
values (see :class:`NumpyMachine`, which is the executable specification).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import tempfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import mpmath
import numpy as np
import sympy as sp

from . import model as M
from .geometry import Geometry, Tool, wrist_centre
from .status import Status

OK, OUTSIDE_WORKSPACE, SINGULAR, INVALID_INPUT, NOT_CONVERGED = tuple(Status)

ORTHONORMAL_TOL = 1e-6     # tool_ik: max |R_t^T R_t - I| accepted in the target's rotation
SINGULAR_TOL = 1e-10       # wrist: SINGULAR when |w_1 x v| / |v| <= this (sine of an angle)
REACH_TOL = 1e-12          # wrist: N >= -REACH_TOL counts as reachable (N is O(1), rounding ~1e-15)
JINV_SINGULAR_TOL = 1e-10  # J^-1: |det| <= this times the product of its row norms (as the kernels)
DIGITS = 40

THETA = sp.symbols("theta_1:4", real=True)
T_IN = sp.symbols("T0:12", real=True)
THETA_FREE = sp.Symbol("theta_free", real=True)
TWO_PI = 2.0 * math.pi


# --- symbolic helpers -----------------------------------------------------------------------------

def skew(w) -> sp.Matrix:
    return sp.Matrix([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def rodrigues(w, c, s) -> sp.Matrix:
    """Rot(w, theta) for a unit w, from c = cos(theta), s = sin(theta)."""
    K = skew(w)
    return sp.eye(3) + s * K + (1 - c) * K * K


def subproblem1(w, a, b):
    """(Y, X) with theta = atan2(Y, X) the rotation about the unit w that turns a into b, from the
    projections orthogonal to w (when a and b are nearly along w, X = a.b - (w.a)(w.b) would
    cancel to an absolute error u on a value of size |a_perp|^2; the projections keep it relative)."""
    ap, bp = a - w.dot(a) * w, b - w.dot(b) * w
    return w.dot(ap.cross(bp)), ap.dot(bp)


def _rotation(sa, ca, sb, cb) -> sp.Matrix:
    """R = R_y(alpha) R_x(-beta) from the sines and cosines (eq. (3) with entry (1,3) corrected)."""
    return sp.Matrix([[ca, -sa * sb, sa * cb], [0, cb, sb], [-sa, -ca * sb, ca * cb]])


def to_p(expr):
    """An expression of x = (r, alpha, beta) (with sin/cos) rewritten trig-free in p."""
    rho = sp.sqrt(M.px**2 + M.pz**2)
    r = sp.sqrt(M.px**2 + M.py**2 + M.pz**2)
    subs = {M.r: r, M.sa: M.px / rho, M.ca: M.pz / rho, M.sb: M.py / r, M.cb: rho / r}
    return sp.sympify(expr).xreplace(M.TRIG).xreplace(subs)


def _exact_vector(values) -> sp.Matrix:
    return sp.Matrix([M.exact(c) for c in values])


def _exact_centre(axes) -> sp.Rational:
    """h of the wrist centre, exactly from the file's numbers (the axis geometry.wrist_centre picks)."""
    _, k = wrist_centre(axes)
    q, d = _exact_vector(axes[k].point), _exact_vector(axes[k].direction)
    t = (d[2] * q[2] - d.dot(q)) / (d.dot(d) - d[2] ** 2)
    return q[2] + t * d[2]


# --- the symbolic structure handed to a kernel builder ---------------------------------------------

@dataclass(frozen=True)
class Step:
    """One assignment ``sym = expr`` of a straight-line program (a kernel ``Let``)."""

    sym: sp.Symbol
    expr: sp.Expr
    doc: str = ""


@dataclass(frozen=True)
class Check:
    """The call goes on only while ``expr op bound`` holds (op: '>', '>=', 'abs<=', 'finite');
    otherwise it ends with ``status``, except SINGULAR, which selects the singular branch (outputs
    written).  ``expr`` reads inputs and step symbols: a kernel places the check after the last
    step it reads, as kernels.Require."""

    name: str
    expr: sp.Expr
    op: str
    bound: object
    status: int
    why: str


@dataclass(frozen=True)
class Branch:
    """One solution branch: its own steps after the shared ones, and the N joints (the wrist
    angles as principal values of atan2).  ``free`` is the input angle a singular branch keeps;
    ``admissible`` lists the conditions (Checks that must hold) of a physical rigid-tool branch."""

    name: str
    steps: tuple
    joints: tuple
    free: sp.Symbol | None = None
    admissible: tuple = ()
    p: tuple | None = None       # rigid tool: the platform position of this branch
    spherical: tuple | None = None   # rigid tool: (r, s_alpha, c_alpha, s_beta, c_beta) of this branch


@dataclass(frozen=True)
class InverseKinematics:
    """tool_ik as straight-line steps: inputs T0..T11, the shared steps, the checks in order, the
    platform position p, the workspace box as conditions on the steps' symbols, the regular
    branches and (wrist) the singular one."""

    inputs: tuple
    steps: tuple
    checks: tuple
    p: tuple
    workspace: tuple
    branches: tuple
    singular: Branch | None
    n: int

    def program(self, branch: Branch) -> list[Step]:
        return list(self.steps) + list(branch.steps)

    def expanded(self, expr, branch: Branch | None = None):
        """``expr`` with every step substituted: an expression of the inputs (and ``free``)."""
        steps = self.program(branch) if branch is not None else list(self.steps)
        e = sp.sympify(expr)
        for st in reversed(steps):
            e = e.xreplace({st.sym: st.expr})
        return e

    def evaluator(self, outputs, branch: Branch | None = None, modules="mpmath"):
        """A function of the inputs (then ``branch.free``) computing ``outputs`` by the steps."""
        steps = self.program(branch) if branch is not None else list(self.steps)
        args = list(self.inputs) + ([branch.free] if branch is not None and branch.free is not None else [])
        pairs = [(st.sym, st.expr) for st in steps]
        return sp.lambdify(args, list(outputs), modules=modules, cse=lambda exprs: (pairs, exprs))


@dataclass(frozen=True)
class MachineJacobian:
    """The 6 x N Jacobian's parts, as expressions of p (M.px, M.py, M.pz) and theta:
    full = [platform * jinv^-1 | wrist]; ``omega`` is the platform's angular velocity per p_dot."""

    platform: sp.Matrix     # 6 x 3, per unit p_dot
    wrist: sp.Matrix        # 6 x n
    omega: sp.Matrix        # 3 x 3
    model: M.Model

    @cached_property
    def jinv(self) -> sp.Matrix:
        """J^-1 = J_A^-1 T_A = dq/dp of the parallel structure (derive.model), trig-free in p."""
        return self.model.jinv.applyfunc(to_p)


class Machine:
    """The SymPy model of the whole machine for one geometry (with a [wrist] and/or a [tool])."""

    def __init__(self, geo: Geometry):
        if geo.wrist is None and geo.tool is None:
            raise ValueError(f"{geo.name}: the geometry has neither [wrist] nor [tool]")
        self.geo = geo
        self.n = 0 if geo.wrist is None else len(geo.wrist)
        self.model = _parallel_model(geo)
        self.theta = THETA[: self.n]
        axes = geo.wrist or ()
        self.w = [_unit(_exact_vector(a.direction)) for a in axes]
        self.points = [_exact_vector(a.point) for a in axes]
        self.h = _exact_centre(axes) if axes else None
        self.c = sp.Matrix([0, 0, self.h]) if axes else None
        tool = geo.tool or Tool((0.0, 0.0, 0.0))
        self.t0 = _exact_vector(tool.position)
        self.R0 = sp.Matrix([[M.exact(c) for c in row] for row in tool.rotation])
        self.R0inv = self.R0.inv()

    @property
    def joints(self) -> int:
        return 3 + self.n

    # -- the forward map ------------------------------------------------------------------------

    def platform_x(self):
        """(R, p) of frame 3 as functions of x = (r, alpha, beta): eqs. (2), (3)."""
        return self.model.R, self.model.p

    def platform_p(self):
        """(R, p) of frame 3 as functions of p, trig-free."""
        return self.model.R.applyfunc(to_p), sp.Matrix(M.P)

    def exponential(self, j: int, c=None, s=None) -> sp.Matrix:
        """E_j as a 4 x 4 matrix, by default in cos/sin of theta_(j+1) (j counts from 0)."""
        c = sp.cos(self.theta[j]) if c is None else c
        s = sp.sin(self.theta[j]) if s is None else s
        rot = rodrigues(self.w[j], c, s)
        return _homogeneous(rot, (sp.eye(3) - rot) * self.points[j])

    def pose_matrix(self, form: str = "p") -> sp.Matrix:
        """T_tool(p, theta) (form 'p', trig-free in p) or T_tool(x, theta) (form 'x'), 4 x 4."""
        R, p = self.platform_p() if form == "p" else self.platform_x()
        T = _homogeneous(R, p)
        for j in range(self.n):
            T = T * self.exponential(j)
        return T * _homogeneous(self.R0, self.t0)

    def tool_pose(self, form: str = "p") -> sp.Matrix:
        """T[12] = (P, R_tool row-major) as a 12 x 1 matrix in (p or x) and theta."""
        T = self.pose_matrix(form)
        return sp.Matrix([T[i, 3] for i in range(3)] + [T[i, j] for i in range(3) for j in range(3)])

    # -- the inverse kinematics -------------------------------------------------------------------

    @cached_property
    def inverse_kinematics(self) -> InverseKinematics:
        return self._rigid_ik() if self.n == 0 else self._wrist_ik()

    def _wrist_ik(self) -> InverseKinematics:
        n, w, h, c = self.n, self.w, self.h, self.c
        steps: list[Step] = []

        def let(name, expr, doc=""):
            sym = sp.Symbol(name, real=True)
            steps.append(Step(sym, sp.sympify(expr), doc))
            return sym

        T = T_IN
        P = sp.Matrix(T[0:3])
        Rt = sp.Matrix(3, 3, T[3:12])
        checks = [Check("finite", sp.Matrix(T), "finite", None, INVALID_INPUT, "T must be finite")]
        gram = Rt.T * Rt - sp.eye(3)
        for i in range(3):
            for j in range(i, 3):
                checks.append(Check(f"orthonormal{i}{j}", gram[i, j], "abs<=", ORTHONORMAL_TOL, INVALID_INPUT,
                                    "the rotation of T is not orthonormal"))
        checks.append(Check("det", Rt.det(), ">", 0, INVALID_INPUT, "the rotation of T is a reflection"))
        if n == 3:
            u = w[2]
            d = self.R0inv * (self.t0 - c)
            Wv = P - Rt * d
        else:
            u = self.R0[:, 2]
            ell = (self.t0 - c).dot(u) / u.dot(u)
            Wv = P - ell * Rt[:, 2]
        W = [let(f"W{i}", Wv[i], "wrist centre W (mm, frame 0)") for i in range(3)]
        rho2 = let("Wrho2", W[0] ** 2 + W[2] ** 2)
        n2 = let("Wn2", rho2 + W[1] ** 2)
        checks.append(Check("axis", rho2, ">", 0, INVALID_INPUT, "W on the y axis (alpha undefined)"))
        if h > 0:
            checks.append(Check("centre", n2, ">", h**2, INVALID_INPUT, "|W| <= h: no r > 0"))
        rho = let("Wrho", sp.sqrt(rho2))
        nW = let("Wn", sp.sqrt(n2))
        sa, ca = let("sa", W[0] / rho), let("ca", W[2] / rho)
        sb, cb = let("sb", W[1] / nW), let("cb", rho / nW)
        r = let("r", nW - h, "radial length |p| = |W| - h")
        p = (r * sa * cb, r * sb, r * ca * cb)
        R = _rotation(sa, ca, sb, cb)
        Rs = sp.Matrix(3, 3, [let(f"R{i}{j}", R[i, j]) for i in range(3) for j in range(3)])
        legs = [self.model.Q[i].xreplace(M.TRIG).xreplace({M.r: r, M.sa: sa, M.ca: ca, M.sb: sb, M.cb: cb})
                for i in range(3)]
        qs = [let(f"q{i}", sp.sqrt(Q), "leg length (mm)") for i, Q in enumerate(legs)]
        if n == 3:
            Qd_expr = Rs.T * Rt * self.R0inv
            Qd = sp.Matrix(3, 3, [let(f"Qd{i}{j}", Qd_expr[i, j]) for i in range(3) for j in range(3)])
            vv = Qd * w[2]
        else:
            Qd = None
            vv = Rs.T * Rt[:, 2]
        v = sp.Matrix([let(f"v{i}", vv[i], "the last axis (n = 3) or tool axis (n = 2) wanted in frame 3") for i in range(3)])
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
        checks.append(Check("singular", s2, ">", SINGULAR_TOL**2, SINGULAR,
                            "the first axis and the last (tool) axis are aligned: theta_1 undetermined"))
        g = let("g", sp.sqrt(N / den))
        w12 = w[0].cross(w[1])
        base = steps.copy()
        if n == 3:
            e = _unit(w[1] - w[1].dot(w[2]) * w[2])
            f = w[2].cross(e)
        branches = []
        for sign, name in ((1, "+"), (-1, "-")):
            steps.clear()
            tag = "p" if sign > 0 else "m"
            zv = a * w[0] + b * w[1] + sign * g * w12
            z = sp.Matrix([let(f"z{i}_{tag}", zv[i]) for i in range(3)])
            Y2, X2 = subproblem1(w[1], u, z)
            Y2, X2 = let(f"Y2_{tag}", Y2), let(f"X2_{tag}", X2)
            Y1, X1 = subproblem1(w[0], z, v)
            Y1, X1 = let(f"Y1_{tag}", Y1), let(f"X1_{tag}", X1)
            angles = [sp.atan2(Y1, X1), sp.atan2(Y2, X2)]
            if n == 3:
                # n1 = |z'| |v'| vanishes at the singularity, where this branch is not selected: the
                # guard keeps the division finite when both branches are computed and one selected
                n1 = let(f"n1_{tag}", sp.Piecewise((sp.sqrt(X1**2 + Y1**2), X1**2 + Y1**2 > 0), (1, True)))
                n2_ = let(f"n2_{tag}", sp.sqrt(X2**2 + Y2**2))
                rot1 = rodrigues(w[0], X1 / n1, Y1 / n1)
                rot2 = rodrigues(w[1], X2 / n2_, Y2 / n2_)
                angles.append(self._theta3(let, tag, rot1, rot2, Qd, e, f))
            branches.append(Branch(name, tuple(steps), tuple(qs) + tuple(angles)))
        # the singular branch: theta_1 given (ref's), theta_2 by subproblem 1, theta_3 from M_3
        steps.clear()
        c1, s1 = let("c1_s", sp.cos(THETA_FREE)), let("s1_s", sp.sin(THETA_FREE))
        rot1 = rodrigues(w[0], c1, s1)
        v1e = rot1.T * v
        v1 = sp.Matrix([let(f"v1{i}_s", v1e[i]) for i in range(3)])
        Y2, X2 = subproblem1(w[1], u, v1)
        Y2, X2 = let("Y2_s", Y2), let("X2_s", X2)
        angles = [THETA_FREE, sp.atan2(Y2, X2)]
        if n == 3:
            n2_ = let("n2_s", sp.sqrt(X2**2 + Y2**2))
            rot2 = rodrigues(w[1], X2 / n2_, Y2 / n2_)
            angles.append(self._theta3(let, "s", rot1, rot2, Qd, e, f))
        singular = Branch("singular", tuple(steps), tuple(qs) + tuple(angles), THETA_FREE)
        ws = self._workspace(W, rho, r)
        return InverseKinematics(T_IN, tuple(base), tuple(checks), p, ws, tuple(branches), singular, n)

    @staticmethod
    def _theta3(let, tag, rot1, rot2, Qd, e, f):
        m3e = rot2.T * (rot1.T * (Qd * e))
        m = sp.Matrix([let(f"m3{i}_{tag}", m3e[i]) for i in range(3)])
        return sp.atan2(f.dot(m), e.dot(m))

    def _workspace(self, direction, rho, r):
        """The (r, alpha, beta) box as conditions on r and on a vector along p."""
        g = self.geo
        X, Y, Z = direction
        tan = lambda v: sp.Float(math.tan(v), 17)  # noqa: E731
        return (sp.Ge(r, sp.Float(g.r_range[0], 17)), sp.Le(r, sp.Float(g.r_range[1], 17)), sp.Gt(Z, 0),
                sp.Ge(X, tan(g.alpha_range[0]) * Z), sp.Le(X, tan(g.alpha_range[1]) * Z),
                sp.Ge(Y, tan(g.beta_range[0]) * rho), sp.Le(Y, tan(g.beta_range[1]) * rho))

    def _rigid_ik(self) -> InverseKinematics:
        steps: list[Step] = []

        def let(name, expr, doc=""):
            sym = sp.Symbol(name, real=True)
            steps.append(Step(sym, sp.sympify(expr), doc))
            return sym

        tx, ty, tz = self.t0
        Px, Py, Pz = T_IN[0:3]
        checks = [Check("finite", sp.Matrix(T_IN), "finite", None, INVALID_INPUT, "T must be finite")]
        S = let("S", Px**2 + Py**2 + Pz**2 - tx**2 - ty**2, "(r + t_z)^2")
        D = let("D", Px**2 + Pz**2 - tx**2)
        rhoP2 = let("rhoP2", Px**2 + Pz**2)
        checks += [Check("reach_r", S, ">=", 0, INVALID_INPUT, "|P|^2 < t_x^2 + t_y^2: out of reach"),
                   Check("reach_beta", D, ">=", 0, INVALID_INPUT, "P_x^2 + P_z^2 < t_x^2: out of reach"),
                   Check("axis", rhoP2, ">", 0, INVALID_INPUT, "P on the y axis")]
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
                legs = [self.model.Q[i].xreplace(M.TRIG).xreplace({M.r: r, M.sa: sa, M.ca: ca, M.sb: sb, M.cb: cb})
                        for i in range(3)]
                qs = [let(f"q{i}_{tag}", sp.sqrt(Q)) for i, Q in enumerate(legs)]
                adm = (Check("r", r, ">", 0, INVALID_INPUT, "r > 0"), Check("cb", cb, ">", 0, INVALID_INPUT, "|beta| < 90 deg"),
                       Check("ca", ca, ">", 0, INVALID_INPUT, "|alpha| < 90 deg"))
                p = (r * sa * cb, r * sb, r * ca * cb)
                branches.append(Branch(f"eps={eps:+d},kappa={kap:+d}", tuple(steps), tuple(qs), None, adm, p,
                                       (r, sa, ca, sb, cb)))
        return InverseKinematics(T_IN, tuple(base), tuple(checks), None, (), tuple(branches), None, 0)

    def wrist_singularity(self) -> sp.Expr:
        """s^2 as a function of the joints: sin^2 of the angle between the first axis and the last
        axis (n = 3) or the tool axis (n = 2), |w_1 x Rot_2(theta_2) u|^2 / |u|^2 (Rot_1 turns both
        alike and Rot_3 fixes w_3, so only theta_2 enters).  The wrist is singular where it is 0:
        there theta_1 (n = 3: only theta_1 + theta_3 matters) is undetermined."""
        if self.n == 0:
            raise ValueError("a rigid tool has no wrist")
        u = self.w[2] if self.n == 3 else self.R0[:, 2]
        rot2 = rodrigues(self.w[1], sp.cos(self.theta[1]), sp.sin(self.theta[1]))
        x = self.w[0].cross(rot2 * u)
        return x.dot(x) / u.dot(u)

    # -- the Jacobian -------------------------------------------------------------------------


    @cached_property
    def jacobian(self) -> MachineJacobian:
        R, p = self.platform_p()
        Rc, tc = R, p
        omegas, centres = [], []
        for j in range(self.n):
            centres.append(tc + Rc * self.points[j])
            omegas.append(Rc * self.w[j])
            rot = rodrigues(self.w[j], sp.cos(self.theta[j]), sp.sin(self.theta[j]))
            tc = tc + Rc * (sp.eye(3) - rot) * self.points[j]
            Rc = Rc * rot
        P = tc + Rc * self.t0
        Om = self.omega()
        top = sp.eye(3) - skew(P - p) * Om
        platform = sp.Matrix.vstack(top, Om)
        cols = [sp.Matrix.vstack(om.cross(P - cj), om) for om, cj in zip(omegas, centres)]
        wrist = sp.Matrix.hstack(*cols) if cols else sp.zeros(6, 0)
        return MachineJacobian(platform, wrist, Om, self.model)


    @staticmethod
    def omega() -> sp.Matrix:
        """Omega(p): omega_3 = Omega p_dot (trig-free), from alpha_dot e_y + beta_dot (-c_a, 0, s_a)."""
        x, y, z = M.px, M.py, M.pz
        rho2 = x**2 + z**2
        rho, r2 = sp.sqrt(rho2), x**2 + y**2 + z**2
        da = sp.Matrix([[z / rho2, 0, -x / rho2]])
        db = sp.Matrix([[-x * y / (r2 * rho), rho2 / (r2 * rho), -y * z / (r2 * rho)]])
        return sp.Matrix([0, 1, 0]) * da + sp.Matrix([-z / rho, 0, x / rho]) * db

    def omega_from_rotation(self) -> sp.Matrix:
        """Omega as vee(dR/dp_k R^T), column k: the definition, to check :meth:`omega` against."""
        R, _ = self.platform_p()
        cols = []
        for pk in M.P:
            S = R.diff(pk) * R.T
            cols.append(sp.Matrix([S[2, 1], S[0, 2], S[1, 0]]))
        return sp.Matrix.hstack(*cols)


_MODELS: dict = {}


def _parallel_model(geo: Geometry) -> M.Model:
    """The numeric model of geo's parallel structure, shared by geometries that have the same one."""
    key = parallel_geometry(geo).sha256
    if key not in _MODELS:
        _MODELS[key] = M.derive(parallel_geometry(geo)).numeric
    return _MODELS[key]


def _unit(v: sp.Matrix) -> sp.Matrix:
    return v / sp.sqrt(v.dot(v))


def _homogeneous(R, t) -> sp.Matrix:
    T = sp.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


# --- (ii) the reference in mpmath ------------------------------------------------------------------

class Reference:
    """The machine's SymPy expressions evaluated with mpmath at DIGITS significant digits, at the
    very (float) inputs given: tool_pose, every tool_ik branch, tool_jacobian."""

    def __init__(self, machine: Machine):
        self.machine = m = machine
        args = list(M.P) + list(m.theta)
        self._pose = sp.lambdify(args, list(m.tool_pose("p")), modules="mpmath", cse=True)
        ik = m.inverse_kinematics
        self.ik = ik
        # one program for the checks, p and every regular branch (the shared steps printed once)
        self._check_names = [c for c in ik.checks if c.op != "finite"]
        outs = [c.expr for c in self._check_names]
        self._layout = [len(outs)]
        if m.n:
            outs += list(ik.p)
            self._layout.append(len(outs))
            for b in ik.branches:
                outs += list(b.joints)
                self._layout.append(len(outs))
            self._singular = ik.evaluator(list(ik.singular.joints), ik.singular)
        else:
            for b in ik.branches:
                r, sa, ca, sb, cb = b.spherical
                tool_point = _rotation(sa, ca, sb, cb) * (m.t0 + sp.Matrix([0, 0, r]))
                outs += list(b.joints) + [c.expr for c in b.admissible] + list(b.p) + list(tool_point)
                self._layout.append(len(outs))
        pairs = [(st.sym, st.expr) for st in ik.steps] + [(st.sym, st.expr) for b in ik.branches for st in b.steps]
        self._ik = sp.lambdify(list(T_IN), outs, modules="mpmath", cse=lambda e: (pairs, e))
        jac = m.jacobian
        self._G = sp.lambdify(args, jac.platform, modules="mpmath", cse=True)
        self._Wc = sp.lambdify(args, jac.wrist, modules="mpmath", cse=True) if m.n else None
        self._JA = sp.lambdify(M.X, m.model.jinv_analytic, modules="mpmath", cse=True)
        self._TA = sp.lambdify(M.P, m.model.ta_p, modules="mpmath", cse=True)

    @staticmethod
    def _mp(values):
        """Inputs as mpf: floats exactly, mpf values as they are."""
        flat = values if isinstance(values, (list, tuple)) else list(np.ravel(values))
        return [v if isinstance(v, mpmath.mpf) else mpmath.mpf(float(v)) for v in flat]

    def tool_pose(self, p, theta=()):
        with mpmath.workdps(DIGITS):
            return list(self._pose(*self._mp(p), *self._mp(theta)))

    def _ik_parts(self, T):
        with mpmath.workdps(DIGITS):
            vals = list(self._ik(*self._mp(T)))
        cuts = [0] + self._layout
        return [vals[a:b] for a, b in zip(cuts, cuts[1:])]

    def checks(self, T) -> dict:
        """The values of tool_ik's checks (name -> mpf) at T (the branches are evaluated too, and
        may be NaN or complex where a check fails)."""
        return {c.name: v for c, v in zip(self._check_names, self._ik_parts(T)[0])}

    def tool_ik_branches(self, T) -> list:
        """Every regular branch's joints (principal angles).  For a rigid tool a dict per branch
        (all four): 'joints', 'physical' (r > 0, c_alpha > 0, c_beta > 0), 'p', and 'P' = R (t0 + r e_z)
        with R from the branch's own sines and cosines (equal to T's position on every branch)."""
        parts = self._ik_parts(T)
        if self.machine.n:
            return parts[2:]
        return [{"joints": v[:3], "physical": all(c > 0 for c in v[3:6]), "p": v[6:9], "P": v[9:12]}
                for v in parts[1:]]

    def tool_ik_singular(self, T, free):
        with mpmath.workdps(DIGITS):
            return list(self._singular(*self._mp(T), *self._mp([free])))

    def platform_position(self, T):
        return self._ik_parts(T)[1]


    def jinv(self, p):
        """J^-1 = J_A^-1(x(p)) T_A(p), in mpmath."""
        with mpmath.workdps(DIGITS):
            X, Y, Z = self._mp(p)
            x = [mpmath.sqrt(X * X + Y * Y + Z * Z), mpmath.atan2(X, Z), mpmath.atan2(Y, mpmath.sqrt(X * X + Z * Z))]
            return self._JA(*x) * self._TA(X, Y, Z)

    def tool_jacobian(self, p, theta=()):
        """(the 6 x N Jacobian, kappa = cond_inf(J^-1)) in mpmath."""
        with mpmath.workdps(DIGITS):
            args = self._mp(p) + self._mp(theta)
            Ji = self.jinv(p)
            J = Ji**-1
            legs = self._G(*args) * J
            full = mpmath.matrix(6, self.machine.joints)
            for i in range(6):
                for j in range(3):
                    full[i, j] = legs[i, j]
            if self._Wc is not None:
                wc = self._Wc(*args)
                for i in range(6):
                    for j in range(self.machine.n):
                        full[i, 3 + j] = wc[i, j]
            kappa = mpmath.mnorm(Ji, "inf") * mpmath.mnorm(J, "inf")
            return full, kappa


# --- (iii) the numpy reference implementation ---------------------------------------------------

def wrap(angle):
    """angle - 2 pi k in [-pi, pi)."""
    return np.remainder(np.asarray(angle) + math.pi, TWO_PI) - math.pi


def represent(theta, ref, limits):
    """The reported value of each angle (see the module's conventions) and whether it fits its
    limits.  theta: principal values (..., n); ref: (..., n) or None; limits: (n, 2) rad."""
    rep = np.array(theta, dtype=float) if ref is None else ref + wrap(theta - ref)
    lo, hi = limits[:, 0], limits[:, 1]
    # the smallest |k| with lo <= rep + 2 pi k <= hi, when there is one
    up = np.ceil((lo - rep) / TWO_PI)          # > 0 where rep < lo
    down = np.floor((hi - rep) / TWO_PI)       # < 0 where rep > hi
    k = np.where(rep < lo, up, np.where(rep > hi, down, 0.0))
    shifted = rep + TWO_PI * k
    fits = (shifted >= lo) & (shifted <= hi)
    return np.where(fits, shifted, rep), np.all(fits, axis=-1)


def _vec(value, size, name):
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got {arr.shape}")
    return arr


def _rot_of(v):
    """R(v) for directions v (..., 3), trig-free; rho = 0 gives NaN."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    rho = np.hypot(x, z)
    n = np.hypot(rho, y)
    with np.errstate(all="ignore"):
        sa, ca, sb, cb = x / rho, z / rho, y / n, rho / n
    zero = np.zeros_like(x)
    return np.stack([np.stack([ca, -sa * sb, sa * cb], -1), np.stack([zero, cb, sb], -1),
                     np.stack([-sa, -ca * sb, ca * cb], -1)], -2)


def _skew(w):
    w = np.asarray(w, dtype=float)
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1), np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def _rodrigues(w, c, s):
    """Rot(w, theta) for a constant unit w (3,) and arrays c, s (...)."""
    K = _skew(w)
    return np.eye(3) + s[..., None, None] * K + (1.0 - c)[..., None, None] * (K @ K)


def _sp1(w, a, b):
    """(Y, X): atan2(Y, X) turns a into b about w (arrays (..., 3), w constant), from the
    projections orthogonal to w (see subproblem1)."""
    ap = a - (a @ w)[..., None] * w
    bp = b - (b @ w)[..., None] * w
    return np.cross(ap, bp) @ w, np.sum(ap * bp, -1)


def _unit_cs(Y, X):
    n = np.hypot(X, Y)
    with np.errstate(all="ignore"):
        return np.where(n > 0, X / n, 1.0), np.where(n > 0, Y / n, 0.0)


def _mv(A, v):
    return np.einsum("...ij,...j->...i", A, v)


class NumpyMachine:
    """tool_pose, tool_ik, tool_jacobian, tool_fk in numpy, vectorised over leading dimensions,
    with the statuses and branch rules of the module's conventions.  ``parallel`` is the
    generated Python module of the parallel structure (for tool_fk's dk_newton); by default the
    committed generated module when it was made for this geometry's parallel part, else one
    rendered in memory."""

    def __init__(self, geo: Geometry, parallel=None):
        if geo.wrist is None and geo.tool is None:
            raise ValueError(f"{geo.name}: the geometry has neither [wrist] nor [tool]")
        self.geo = geo
        axes = geo.wrist or ()
        self.n = len(axes)
        self.N = 3 + self.n
        self.w = np.array([a.unit for a in axes], dtype=float).reshape(-1, 3)
        self.points = np.array([a.point for a in axes], dtype=float).reshape(-1, 3)
        self.limits = np.array([a.limits for a in axes], dtype=float).reshape(-1, 2)
        self.h = wrist_centre(axes)[0] if axes else None
        tool = geo.tool or Tool((0.0, 0.0, 0.0))
        self.t0 = np.array(tool.position, dtype=float)
        self.R0 = np.array(tool.rotation, dtype=float)
        self.a = np.array(geo.base_points, dtype=float)
        self.b = np.array(geo.platform_points, dtype=float)
        self._parallel = parallel
        if self.n:
            c = np.array([0.0, 0.0, self.h])
            self.c = c
            if self.n == 3:
                self.d = self.R0.T @ (self.t0 - c)
                self.u = self.w[2]
                e = self.w[1] - (self.w[1] @ self.w[2]) * self.w[2]
                self.e = e / np.linalg.norm(e)
                self.f = np.cross(self.w[2], self.e)
            else:
                self.u = self.R0[:, 2]
                self.ell = (self.t0 - c) @ self.u / (self.u @ self.u)

    # -- the parallel structure, independently of the generated code --------------------------

    def in_box(self, p):
        g = self.geo
        r = np.linalg.norm(p, axis=-1)
        al = np.arctan2(p[..., 0], p[..., 2])
        be = np.arctan2(p[..., 1], np.hypot(p[..., 0], p[..., 2]))
        return ((r >= g.r_range[0]) & (r <= g.r_range[1]) & (al >= g.alpha_range[0]) & (al <= g.alpha_range[1])
                & (be >= g.beta_range[0]) & (be <= g.beta_range[1]))

    def legs(self, p):
        R = _rot_of(p)
        d = p[..., None, :] + np.einsum("...ij,kj->...ki", R, self.b) - self.a
        return np.linalg.norm(d, axis=-1)

    def omega(self, p):
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        rho2 = x * x + z * z
        rho, r2 = np.sqrt(rho2), rho2 + y * y
        zero = np.zeros_like(x)
        da = np.stack([z / rho2, zero, -x / rho2], -1)
        db = np.stack([-x * y / (r2 * rho), rho2 / (r2 * rho), -y * z / (r2 * rho)], -1)
        ey = np.array([0.0, 1.0, 0.0])
        col = np.stack([-z / rho, zero, x / rho], -1)
        return ey[:, None] * da[..., None, :] + col[..., :, None] * db[..., None, :]

    def jinv(self, p):
        """J^-1 = dq/dp: row i is d_i^T (I - [R b_i]x Omega) / q_i."""
        R = _rot_of(p)
        Om = self.omega(p)
        Rb = np.einsum("...ij,kj->...ki", R, self.b)
        d = p[..., None, :] + Rb - self.a
        q = np.linalg.norm(d, axis=-1)
        dRb = -_skew(Rb) @ Om[..., None, :, :]                  # d(R b_i)/dp, (..., 3, 3, 3)
        return np.einsum("...ki,...kij->...kj", d, np.eye(3) + dRb) / q[..., None]

    def jacobian_parallel(self, p):
        """(J = dp/dq, singular mask) with the kernels' scale-free test on J^-1."""
        Ji = self.jinv(p)
        det = np.linalg.det(Ji)
        rows = np.prod(np.linalg.norm(Ji, axis=-1), axis=-1)
        singular = ~(np.abs(det) > JINV_SINGULAR_TOL * rows)
        with np.errstate(all="ignore"):
            J = np.linalg.inv(np.where(singular[..., None, None], np.eye(3), Ji))
        return J, singular

    # -- tool_pose -------------------------------------------------------------------------------

    def _chain(self, p, theta):
        """Frames along the chain: (P, R_tool, axis directions in frame 0, axis points in frame 0)."""
        Rc = _rot_of(p)
        tc = np.array(p, dtype=float)
        omegas, centres = [], []
        for j in range(self.n):
            centres.append(tc + _mv(Rc, self.points[j]))
            omegas.append(_mv(Rc, self.w[j]))
            rot = _rodrigues(self.w[j], np.cos(theta[..., j]), np.sin(theta[..., j]))
            tc = tc + _mv(Rc, self.points[j] - _mv(rot, self.points[j]))
            Rc = Rc @ rot
        return tc + _mv(Rc, self.t0), Rc @ self.R0, omegas, centres

    def _pose_args(self, p, theta):
        p = _vec(p, 3, "p")
        if self.n:
            if theta is None:
                raise ValueError(f"theta must have shape (..., {self.n})")
            theta = _vec(theta, self.n, "theta")
        else:
            theta = np.zeros(p.shape[:-1] + (0,))
        shape = np.broadcast_shapes(p.shape[:-1], theta.shape[:-1])
        p = np.broadcast_to(p, shape + (3,))
        theta = np.broadcast_to(theta, shape + (self.n,))
        with np.errstate(all="ignore"):
            invalid = ~(np.all(np.isfinite(p), -1) & np.all(np.isfinite(theta), -1)) | (np.hypot(p[..., 0], p[..., 2]) == 0)
        p = np.where(invalid[..., None], [0.0, 0.0, 1.0], p)
        theta = np.where(invalid[..., None], 0.0, theta)
        outside = ~self.in_box(p)
        if self.n:
            outside |= ~np.all((theta >= self.limits[:, 0]) & (theta <= self.limits[:, 1]), -1)
        status = np.where(invalid, INVALID_INPUT, np.where(outside, OUTSIDE_WORKSPACE, OK)).astype(np.int8)
        return p, theta, invalid, status

    def tool_pose(self, p, theta=None, return_status=False):
        """T (..., 12) = (P, R_tool row-major) of the tool for platform position p (..., 3) and wrist
        angles theta (..., n) (no theta for a rigid tool)."""
        p, theta, invalid, status = self._pose_args(p, theta)
        P, Rt, _, _ = self._chain(p, theta)
        T = np.concatenate([P, Rt.reshape(Rt.shape[:-2] + (9,))], -1)
        T[invalid] = np.nan
        return (T, status) if return_status else T

    # -- tool_jacobian -------------------------------------------------------------------------

    def tool_jacobian(self, p, theta=None, return_status=False):
        """The 6 x N Jacobian (..., 6, N): rows v (mm/s) then omega (rad/s) of the tool frame in
        frame 0, columns per unit joint rate (legs mm/s, wrist rad/s)."""
        p, theta, invalid, status = self._pose_args(p, theta)
        P, _, omegas, centres = self._chain(p, theta)
        Om = self.omega(p)
        G = np.concatenate([np.eye(3) - _skew(P - p) @ Om, Om], -2)
        J, singular = self.jacobian_parallel(p)
        cols = [G @ J] + [np.concatenate([np.cross(om, P - cj), om], -1)[..., None] for om, cj in zip(omegas, centres)]
        full = np.concatenate(cols, -1)
        status = np.where(~invalid & singular, SINGULAR, status).astype(np.int8)
        full[invalid | singular] = np.nan
        return (full, status) if return_status else full

    # -- tool_ik ---------------------------------------------------------------------------------

    def _ik_args(self, T, ref):
        T = _vec(T, 12, "T")
        shape = T.shape[:-1]
        if ref is not None:
            ref = _vec(ref, self.N, "ref")
            shape = np.broadcast_shapes(shape, ref.shape[:-1])
            ref = np.broadcast_to(ref, shape + (self.N,)).reshape(-1, self.N)
        T = np.broadcast_to(T, shape + (12,)).reshape(-1, 12)
        return T, ref, shape

    def tool_ik_branches(self, T):
        """Every regular branch, flat over T (m, 12): a dict with the platform position 'p' (m, 3),
        the legs 'q' (m, 3), 'theta' (m, 2, n) principal angles of branches + and -, the
        singularity measure 's' (m,), 'invalid' (m,) and the pieces the singular branch needs."""
        with np.errstate(all="ignore"):
            P, Rt = T[:, 0:3], T[:, 3:12].reshape(-1, 3, 3)
            invalid = ~np.all(np.isfinite(T), -1)
            Rt = np.where(invalid[:, None, None], np.eye(3), Rt)
            P = np.where(invalid[:, None], 1.0, P)
            gram = np.swapaxes(Rt, -1, -2) @ Rt - np.eye(3)
            invalid |= ~(np.max(np.abs(gram), axis=(-1, -2)) <= ORTHONORMAL_TOL) | ~(np.linalg.det(Rt) > 0)
            W = P - (_mv(Rt, self.d) if self.n == 3 else self.ell * Rt[:, :, 2])
            rho, nW = np.hypot(W[:, 0], W[:, 2]), np.linalg.norm(W, axis=-1)
            invalid |= ~(rho > 0) | ~(nW > max(self.h, 0.0))
            W = np.where(invalid[:, None], [0.0, 0.0, abs(self.h) + 1.0], W)
            nW = np.linalg.norm(W, axis=-1)
            p = W * ((nW - self.h) / nW)[:, None]
            R = _rot_of(W)
            w1, w2 = self.w[0], self.w[1]
            if self.n == 3:
                Qd = np.swapaxes(R, -1, -2) @ Rt @ self.R0.T
                v = _mv(Qd, self.w[2])
            else:
                Qd = None
                v = _mv(np.swapaxes(R, -1, -2), Rt[:, :, 2])
            u = self.u
            c12 = w1 @ w2
            den = 1.0 - c12 * c12
            av, bu = v @ w1, u @ w2
            a = (av - c12 * bu) / den
            b = (bu - c12 * av) / den
            x = np.linalg.norm(np.cross(w1, v), axis=-1)
            N = x * x - (bu - c12 * av) ** 2 / den          # see Machine._wrist_ik
            invalid |= ~(N >= -REACH_TOL)
            g = np.sqrt(np.maximum(N, 0.0) / den)
            s = x / np.linalg.norm(v, axis=-1)
            thetas = []
            for sign in (1.0, -1.0):
                z = a[:, None] * w1 + b[:, None] * w2 + (sign * g)[:, None] * np.cross(w1, w2)
                Y2, X2 = _sp1(w2, np.broadcast_to(u, z.shape), z)
                Y1, X1 = _sp1(w1, z, v)
                th = [np.arctan2(Y1, X1), np.arctan2(Y2, X2)]
                if self.n == 3:
                    th.append(self._theta3(_unit_cs(Y1, X1), _unit_cs(Y2, X2), Qd))
                thetas.append(np.stack(th, -1))
        return {"p": p, "q": self.legs(p), "theta": np.stack(thetas, 1), "s": s, "invalid": invalid,
                "v": v, "Qd": Qd}

    def _theta3(self, cs1, cs2, Qd):
        rot1 = _rodrigues(self.w[0], *cs1)
        rot2 = _rodrigues(self.w[1], *cs2)
        m = _mv(np.swapaxes(rot2, -1, -2), _mv(np.swapaxes(rot1, -1, -2), _mv(Qd, self.e)))
        return np.arctan2(m @ self.f, m @ self.e)

    def tool_ik_singular(self, sol, free):
        """The singular branch's principal angles (m, n), theta_1 = free (m,) kept as given."""
        rot1 = _rodrigues(self.w[0], np.cos(free), np.sin(free))
        v1 = _mv(np.swapaxes(rot1, -1, -2), sol["v"])
        Y2, X2 = _sp1(self.w[1], np.broadcast_to(self.u, v1.shape), v1)
        th = [free, np.arctan2(Y2, X2)]
        if self.n == 3:
            th.append(self._theta3((np.cos(free), np.sin(free)), _unit_cs(Y2, X2), sol["Qd"]))
        return np.stack(th, -1)

    def tool_ik(self, T, ref=None, return_status=False):
        """Joints (..., N) = {q1, q2, q3, theta_1 .. theta_n} for the tool pose T (..., 12), the
        branch nearest ref (..., N) or, without ref, the one with theta_2 >= 0 (the larger principal
        theta_2); see the module's conventions.  Rigid tool: joints (..., 3), ref not taken."""
        if self.n == 0:
            if ref is not None:
                raise ValueError("a rigid tool's tool_ik takes no ref (the legs are unique)")
            return self._rigid_ik(T, return_status)
        T, ref, shape = self._ik_args(T, ref)
        sol = self.tool_ik_branches(T)
        invalid = sol["invalid"]
        if ref is not None:
            invalid = invalid | ~np.all(np.isfinite(ref), -1)
            rw = np.where(np.isfinite(ref[:, 3:]), ref[:, 3:], 0.0)
        th = sol["theta"]                                       # (m, 2, n)
        reps, fits = [], []
        for k in range(2):
            rep, fit = represent(th[:, k], None if ref is None else rw, self.limits)
            reps.append(rep)
            fits.append(fit)
        if ref is None:
            key = [-th[:, k, 1] for k in range(2)]              # smaller is better: the larger theta_2
        else:
            key = [np.sum(wrap(th[:, k] - rw) ** 2, -1) for k in range(2)]
        # prefer a branch that fits the limits; then the key; ties: the larger principal theta_2
        take_minus = np.where(fits[0] != fits[1], fits[1],
                              (key[1] < key[0]) | ((key[1] == key[0]) & (th[:, 1, 1] > th[:, 0, 1])))
        theta = np.where(take_minus[:, None], reps[1], reps[0])
        fit = np.where(take_minus, fits[1], fits[0])
        # the singular branch: theta_1 kept from ref (0 without ref)
        singular = ~invalid & ~(sol["s"] > SINGULAR_TOL)
        if np.any(singular):
            free = np.zeros(len(T)) if ref is None else rw[:, 0]
            ths = self.tool_ik_singular(sol, free)
            rep, fit_s = represent(ths[:, 1:], None if ref is None else rw[:, 1:], self.limits[1:])
            rep = np.concatenate([free[:, None], rep], -1)       # theta_1 kept exactly, never shifted
            fit_s &= (free >= self.limits[0, 0]) & (free <= self.limits[0, 1])
            theta = np.where(singular[:, None], rep, theta)
            fit = np.where(singular, fit_s, fit)
        outside = ~self.in_box(sol["p"]) | ~fit
        status = np.where(invalid, INVALID_INPUT, np.where(singular, SINGULAR, np.where(outside, OUTSIDE_WORKSPACE, OK)))
        joints = np.concatenate([sol["q"], theta], -1)
        joints[invalid] = np.nan
        joints = joints.reshape(shape + (self.N,))
        status = status.astype(np.int8).reshape(shape)
        return (joints, status) if return_status else joints

    def _rigid_ik(self, T, return_status):
        T = _vec(T, 12, "T")
        shape = T.shape[:-1]
        T = T.reshape(-1, 12)
        tx, ty, tz = self.t0
        with np.errstate(all="ignore"):
            invalid = ~np.all(np.isfinite(T), -1)
            P = np.where(invalid[:, None], [0.0, 0.0, 1000.0], T[:, 0:3])
            Px, Py, Pz = P[:, 0], P[:, 1], P[:, 2]
            S = Px * Px + Py * Py + Pz * Pz - tx * tx - ty * ty
            D = Px * Px + Pz * Pz - tx * tx
            rhoP2 = Px * Px + Pz * Pz
            invalid |= ~(S >= 0) | ~(D >= 0) | ~(rhoP2 > 0)
            rS, rD = np.sqrt(np.maximum(S, 0)), np.sqrt(np.maximum(D, 0))
            L = ty * ty + S
            cands = []
            for eps in (1.0, -1.0):
                for kap in (-1.0, 1.0):
                    s = eps * rS
                    r = s - tz
                    cb = (Py * ty - kap * s * rD) / L
                    sb = (Py * s + kap * ty * rD) / L
                    u3 = cb * s - sb * ty
                    ca = (Px * tx + Pz * u3) / rhoP2
                    sa = (Px * u3 - Pz * tx) / rhoP2
                    p = np.stack([r * sa * cb, r * sb, r * ca * cb], -1)
                    phys = (r > 0) & (cb > 0) & (ca > 0)
                    cands.append((p, phys, phys & self.in_box(p)))
        # the first physical branch inside the box, else the first physical one (order: (+1, -1) first)
        p = np.full((len(T), 3), np.nan)
        chosen = np.zeros(len(T), dtype=bool)
        inside = np.zeros(len(T), dtype=bool)
        for want_box in (True, False):
            for cp, phys, box in cands:
                take = ~chosen & (box if want_box else phys)
                p = np.where(take[:, None], cp, p)
                inside |= take & box
                chosen |= take
        invalid |= ~chosen
        q = self.legs(np.where(invalid[:, None], [0.0, 0.0, 1000.0], p))
        status = np.where(invalid, INVALID_INPUT, np.where(inside, OK, OUTSIDE_WORKSPACE)).astype(np.int8)
        q[invalid] = np.nan
        q, status = q.reshape(shape + (3,)), status.reshape(shape)
        return (q, status) if return_status else q

    # -- tool_fk ---------------------------------------------------------------------------------

    @property
    def parallel(self):
        if self._parallel is None:
            self._parallel = parallel_module(self.geo)
        return self._parallel

    def tool_fk(self, joints, p_seed=None, max_iter=None, tol=None, return_status=False):
        """dk_newton (the generated Python twin) on the legs, then tool_pose: returns T (..., 12) and
        the Newton iterations, with return_status=True also the status (dk_newton's when it did not
        give a pose, INVALID_INPUT for a bad wrist angle, else the worse of the two)."""
        joints = _vec(joints, self.N, "joints")
        par = self.parallel
        kw = {}
        if max_iter is not None:
            kw["max_iter"] = max_iter
        if tol is not None:
            kw["tol"] = tol
        p, iterations, st = par.dk_newton(joints[..., :3], p_seed, return_status=True, **kw)
        T, st_pose = self.tool_pose(p, joints[..., 3:] if self.n else None, return_status=True)
        posed = (st == OK) | (st == OUTSIDE_WORKSPACE)
        status = np.where(posed, np.maximum(st, st_pose), st).astype(np.int8)
        T = np.where(posed[..., None], T, np.nan)
        return (T, iterations, status) if return_status else (T, iterations)


# --- the generated parallel-structure module, for tool_fk ------------------------------------------

def parallel_geometry(geo: Geometry) -> Geometry:
    """The geometry without its [wrist] and [tool]: the parallel structure alone."""
    return dataclasses.replace(geo, wrist=None, tool=None)


def parallel_module(geo: Geometry):
    """The generated Python kernels of geo's parallel structure: the committed generated/ module when
    its GEOMETRY is that structure, else rendered in memory (about 2 s) and imported."""
    from . import kernels, runtime
    from .backends import RenderContext, python
    from .lowering import lower

    par = parallel_geometry(geo)
    committed = Path(__file__).resolve().parent.parent / "generated" / "python" / f"{geo.name}.py"
    if committed.exists():
        mod = runtime.import_python(committed)
        if getattr(mod, "GEOMETRY", None) == par.canonical():
            return mod
    deriv = M.derive(par)
    lowered = [lower(k) for k in kernels.build(deriv)]
    text = python.render(RenderContext(par, lowered, deriv))[f"python/{geo.name}.py"]
    folder = Path(tempfile.mkdtemp(prefix="derive-machine-"))
    path = folder / f"{geo.name}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(f"_machine_parallel_{geo.name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
