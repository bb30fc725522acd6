"""What every part of the machine shares: the tolerances, the symbols, and the small symbolic
helpers (skew matrices, Rodrigues' formula, Paden-Kahan subproblem 1, the platform rotation)."""

from __future__ import annotations

import math

import sympy as sp

from ..conventions.status import Status
from ..conventions.tolerances import REFERENCE_DIGITS, kernel
from ..geometry import wrist_centre
from ..model import parallel as M

OK, OUTSIDE_WORKSPACE, SINGULAR, INVALID_INPUT, NOT_CONVERGED = tuple(Status)

# The generated kernels' tolerances in double (derive.conventions.tolerances), as the references apply them:
ORTHONORMAL_TOL = kernel("ORTHONORMAL_TOL")  # tool_ik: max |R_t^T R_t - I| accepted in the target's rotation
SINGULAR_TOL = kernel("SINGULAR_TOL")  # wrist: SINGULAR when |w_1 x v| / |v| <= this (sine of an angle)
REACH_TOL = kernel("REACH_TOL")  # wrist: N >= -REACH_TOL counts as reachable
JINV_SINGULAR_TOL = kernel("SINGULAR_TOL")  # J^-1: |det| <= this times the product of its row norms
DIGITS = REFERENCE_DIGITS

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


def rotation_of(sa, ca, sb, cb) -> sp.Matrix:
    """R = R_y(alpha) R_x(-beta) from the sines and cosines (eq. (3) with entry (1,3) corrected)."""
    return sp.Matrix([[ca, -sa * sb, sa * cb], [0, cb, sb], [-sa, -ca * sb, ca * cb]])


def to_p(expr):
    """An expression of x = (r, alpha, beta) (with sin/cos) rewritten trig-free in p."""
    rho = sp.sqrt(M.px**2 + M.pz**2)
    r = sp.sqrt(M.px**2 + M.py**2 + M.pz**2)
    subs = {M.r: r, M.sa: M.px / rho, M.ca: M.pz / rho, M.sb: M.py / r, M.cb: rho / r}
    return sp.sympify(expr).xreplace(M.TRIG).xreplace(subs)


def exact_vector(values) -> sp.Matrix:
    return sp.Matrix([M.exact(c) for c in values])


def exact_centre(axes) -> sp.Rational:
    """h of the wrist centre, exactly from the file's numbers (the axis geometry.wrist_centre picks)."""
    _, k = wrist_centre(axes)
    q, d = exact_vector(axes[k].point), exact_vector(axes[k].direction)
    t = (d[2] * q[2] - d.dot(q)) / (d.dot(d) - d[2] ** 2)
    return q[2] + t * d[2]


def unit(v: sp.Matrix) -> sp.Matrix:
    return v / sp.sqrt(v.dot(v))


def homogeneous(R, t) -> sp.Matrix:
    T = sp.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T
