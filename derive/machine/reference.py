"""The machine's SymPy expressions evaluated in mpmath at DIGITS significant digits: the reference
the generated tool kernels are held to."""

from __future__ import annotations

import mpmath
import numpy as np
import sympy as sp

from ..model import parallel as M
from .common import DIGITS, T_IN, rotation_of
from .model import Machine


class MachineReference:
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
                tool_point = rotation_of(sa, ca, sb, cb) * (m.t0 + sp.Matrix([0, 0, r]))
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
        return [{"joints": v[:3], "physical": all(c > 0 for c in v[3:6]), "p": v[6:9], "P": v[9:12]} for v in parts[1:]]

    def tool_ik_singular(self, T, free):
        with mpmath.workdps(DIGITS):
            return list(self._singular(*self._mp(T), *self._mp([free])))

    def platform_position(self, T):
        return self._ik_parts(T)[1]

    def tool_ik_parts(self, T) -> dict:
        """Everything of one evaluation at T: 'checks' (as :meth:`checks`), 'p' (wrist: the platform
        position) and 'branches' (as :meth:`tool_ik_branches`)."""
        parts = self._ik_parts(T)
        out = {"checks": {c.name: v for c, v in zip(self._check_names, parts[0])}}
        if self.machine.n:
            out["p"], out["branches"] = parts[1], parts[2:]
        else:
            out["branches"] = [
                {"joints": v[:3], "physical": all(c > 0 for c in v[3:6]), "p": v[6:9], "P": v[9:12]} for v in parts[1:]
            ]
        return out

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
