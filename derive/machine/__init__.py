"""The whole machine: the parallel structure, a spherical wrist and a tool, derived and solved.

This package is the mathematical core of the whole-machine feature; the kernel builder
(:mod:`derive.kernels.tool`), the backends and the verifier take it as their input.  It offers,
for a geometry with a ``[wrist]`` and/or a ``[tool]`` (:mod:`derive.geometry` validates both):

(i)   :class:`Machine` (:mod:`.model`): the SymPy model: T_3(p) (trig-free in p, and in x), the
      wrist's exponentials, T_tool(p, theta), the closed-form inverse kinematics as straight-line
      steps with every branch explicit (:mod:`.ik`, as the data of :mod:`.program`), the 6 x N
      Jacobian (:class:`MachineJacobian`) and the wrist's singular set in the joints
      (:meth:`Machine.wrist_singularity`); the tolerances and small helpers are in :mod:`.common`;
(ii)  :class:`MachineReference` (:mod:`.reference`): those expressions evaluated in mpmath at 40 digits
      (for the verifier);
(iii) :class:`NumpyMachine` (:mod:`.numpy_reference`): a plain numpy reference implementation of
      ``tool_pose``, ``tool_ik``, ``tool_jacobian`` and ``tool_fk`` with the semantics of the C API.

Conventions (as in :mod:`derive.model.parallel`): mm and rad; R = R_y(alpha) R_x(-beta); p = r R e_z, so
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
G J, J = (J^-1)^-1 = dp/dq of the parallel structure (J^-1 = dq/dp, :mod:`derive.model.parallel`).  Wrist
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

from .common import (
    DIGITS,
    INVALID_INPUT,
    JINV_SINGULAR_TOL,
    NOT_CONVERGED,
    OK,
    ORTHONORMAL_TOL,
    OUTSIDE_WORKSPACE,
    REACH_TOL,
    SINGULAR,
    SINGULAR_TOL,
    T_IN,
    THETA,
    THETA_FREE,
    TWO_PI,
)
from .model import Machine, parallel_geometry
from .numpy_reference import NumpyMachine, represent
from .program import Branch, Check, InverseKinematics, MachineJacobian, Step
from .reference import MachineReference

__all__ = [
    "DIGITS",
    "INVALID_INPUT",
    "JINV_SINGULAR_TOL",
    "NOT_CONVERGED",
    "OK",
    "ORTHONORMAL_TOL",
    "OUTSIDE_WORKSPACE",
    "REACH_TOL",
    "SINGULAR",
    "SINGULAR_TOL",
    "THETA",
    "THETA_FREE",
    "TWO_PI",
    "T_IN",
    "Branch",
    "Check",
    "InverseKinematics",
    "Machine",
    "MachineJacobian",
    "MachineReference",
    "NumpyMachine",
    "Step",
    "parallel_geometry",
    "represent",
]
