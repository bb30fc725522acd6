"""The SymPy model of the whole machine: the platform's frame, the wrist's exponentials, the tool
pose T_tool(p, theta), the inverse kinematics (built by :mod:`.ik`) and the 6 x N Jacobian."""

from __future__ import annotations

import dataclasses
from functools import cached_property

import sympy as sp

from ..geometry import Geometry, Tool
from ..model import parallel as M
from .common import THETA, exact_centre, exact_vector, homogeneous, rodrigues, skew, to_p, unit
from .ik import rigid_ik, wrist_ik
from .mirror import Mirror, mirrored_angles
from .program import InverseKinematics, MachineJacobian


class Machine:
    """The SymPy model of the whole machine for one geometry (with a [wrist] and/or a [tool])."""

    def __init__(self, geo: Geometry):
        if not geo.has_machine:
            raise ValueError(f"{geo.name}: the geometry has neither [wrist] nor [tool]")
        self.geo = geo
        self.n = 0 if geo.wrist is None else len(geo.wrist)
        self.model = _parallel_model(geo)
        self.theta = THETA[: self.n]
        axes = geo.wrist or ()
        self.w = [unit(exact_vector(a.direction)) for a in axes]
        self.points = [exact_vector(a.point) for a in axes]
        self.h = exact_centre(axes) if axes else None
        self.c = sp.Matrix([0, 0, self.h]) if axes else None
        tool = geo.tool or Tool((0.0, 0.0, 0.0))
        self.t0 = exact_vector(tool.position)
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
        return homogeneous(rot, (sp.eye(3) - rot) * self.points[j])

    def pose_matrix(self, form: str = "p") -> sp.Matrix:
        """T_tool(p, theta) (form 'p', trig-free in p) or T_tool(x, theta) (form 'x'), 4 x 4."""
        R, p = self.platform_p() if form == "p" else self.platform_x()
        T = homogeneous(R, p)
        for j in range(self.n):
            T = T * self.exponential(j)
        return T * homogeneous(self.R0, self.t0)

    def tool_pose(self, form: str = "p") -> sp.Matrix:
        """T[12] = (P, R_tool row-major) as a 12 x 1 matrix in (p or x) and theta."""
        T = self.pose_matrix(form)
        return sp.Matrix([T[i, 3] for i in range(3)] + [T[i, j] for i in range(3) for j in range(3)])

    # -- the inverse kinematics -------------------------------------------------------------------

    @cached_property
    def inverse_kinematics(self) -> InverseKinematics:
        return rigid_ik(self) if self.n == 0 else wrist_ik(self)

    @cached_property
    def lever_on_last_axis(self) -> sp.Expr | None:
        """L where the tool point lies on the last wrist axis, t0 - c = L w_n (exactly, from the
        file's numbers): Rot_n(theta_n) then fixes t0 - c, so the tool point does not depend on
        theta_n and P - W = L R Rot_1 .. Rot_{n-1} w_n, L times the last axis in frame 0.  None
        otherwise (or without a wrist)."""
        if not self.n:
            return None
        lever = self.t0 - self.c
        if any(sp.simplify(e) != 0 for e in lever.cross(self.w[-1])):
            return None
        return sp.nsimplify(lever.dot(self.w[-1]))

    @cached_property
    def mirrors(self) -> list[Mirror]:
        """The minus branch's wrist angles that mirror the plus branch's (:mod:`.mirror`)."""
        return mirrored_angles(self.inverse_kinematics)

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


def parallel_geometry(geo: Geometry) -> Geometry:
    """The geometry without its [wrist] and [tool]: the parallel structure alone."""
    return dataclasses.replace(geo, wrist=None, tool=None, dynamics=None)
