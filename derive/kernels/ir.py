"""The intermediate representation of a generated function: a straight-line program.

A :class:`Kernel` is what every backend prints: assignments (``Let``), checks that end the call
with a status (``Require``), a workspace test that only flags the result (``Workspace``), and the
stored outputs (``Arg``).  Expressions are SymPy; statuses are :class:`derive.status.Status`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import sympy as sp

from ..status import Status

# --- the intermediate representation ---------------------------------------------------

@dataclass(frozen=True)
class Cond:
    """``lhs op rhs``, or ``finite(lhs)`` when op is 'finite'."""

    lhs: sp.Expr
    op: str
    rhs: sp.Expr = sp.Integer(0)


@dataclass(frozen=True)
class Let:
    sym: sp.Symbol
    expr: sp.Expr


@dataclass(frozen=True)
class Require:
    conds: tuple
    status: Status
    why: str


@dataclass(frozen=True)
class Workspace:
    conds: tuple


@dataclass(frozen=True)
class Arg:
    name: str
    symbols: tuple          # the scalars the kernel reads (inputs) or the output expressions
    doc: str
    shape: tuple = (3,)     # () scalar, (3,) vector, (3, 3) row-major matrix

    @property
    def size(self) -> int:
        return math.prod(self.shape)


@dataclass
class Kernel:
    name: str
    summary: str
    equation: str
    inputs: list
    outputs: list = field(default_factory=list)
    body: list = field(default_factory=list)

    def let(self, name: str, expr, **assumptions) -> sp.Symbol:
        sym = sp.Symbol(name, real=True, **assumptions)
        self.body.append(Let(sym, sp.sympify(expr)))
        return sym

    def require(self, conds, status: Status, why: str):
        self.body.append(Require(tuple(conds), status, why))

    def output(self, name: str, exprs, doc: str, shape=(3,)):
        self.outputs.append(Arg(name, tuple(sp.sympify(e) for e in exprs), doc, shape))


def _vec(prefix: str, n: int = 3):
    return tuple(sp.Symbol(f"{prefix}{i}", real=True) for i in range(n))


def finite(*syms):
    return [Cond(s, "finite") for s in syms]


def select(cond, if_true, if_false):
    """``if_true`` where ``cond`` holds, else ``if_false`` (C: a ternary; Python: np.where).
    Both branches may be evaluated: neither may trap (no division by a possible zero)."""
    return sp.Piecewise((if_true, cond), (if_false, True))


# atan2 kept unevaluated (SymPy would turn atan2(y, positive) into atan(y/x)).
ATAN2 = sp.Function("atan2", real=True)

# A symbol the backends print as the configurable tolerance macro (see templates).
SINGULAR_TOL2 = sp.Symbol("SINGULAR_TOL2", positive=True)

X_DOC = "spherical coordinates {r (mm), alpha (rad), beta (rad)}"
P_DOC = "position {x, y, z} of O_3 in frame 0 (mm)"
Q_DOC = "leg lengths {q1, q2, q3} (mm)"
TAU_DOC = "leg forces {tau1, tau2, tau3} (N)"
F_DOC = "force {fx, fy, fz} on the mobile base (N)"
