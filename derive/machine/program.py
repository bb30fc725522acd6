"""The closed-form inverse kinematics as data: a straight-line program of steps (each one kernel
``Let``), the checks placed after the steps they read, and the solution branches; and the parts
of the 6 x N Jacobian."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import sympy as sp

from ..model import parallel as M
from .common import to_p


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
    p: tuple | None = None  # rigid tool: the platform position of this branch
    spherical: tuple | None = None  # rigid tool: (r, s_alpha, c_alpha, s_beta, c_beta) of this branch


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

    platform: sp.Matrix  # 6 x 3, per unit p_dot
    wrist: sp.Matrix  # 6 x n
    omega: sp.Matrix  # 3 x 3
    model: M.Model

    @cached_property
    def jinv(self) -> sp.Matrix:
        """J^-1 = J_A^-1 T_A = dq/dp of the parallel structure (derive.model.parallel), trig-free in p."""
        return self.model.jinv.applyfunc(to_p)
