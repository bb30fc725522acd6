"""The intermediate representation of a generated function: a straight-line program.

A :class:`Kernel` is what every backend prints: assignments (``Let``), checks that end the call
with a status (``Require``), a workspace test that only flags the result (``Workspace``), a check
that sets a status but still writes the outputs (``Flag``: tool_ik's wrist singularity), and the
stored outputs (``Arg``).  Expressions are SymPy; statuses are :class:`derive.conventions.status.Status`.

An input ``Arg`` may be ``optional``: a pointer that may be NULL in C (None in Python).  Its
entries then read as 0, and the kernel's symbol :func:`present` (``has_<name>``) is 0, else 1;
the kernel's expressions choose with it (tool_ik without ``ref``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from ..conventions.status import Status
from ..conventions.tolerances import KERNEL as KERNEL_TOLERANCES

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
    """Where a condition fails the call ends with ``status``, the outputs untouched.

    ``deferrable`` (an INVALID_INPUT test of inputs' finiteness): the lowering may take it off the
    common path (:func:`derive.lowering.defer_finiteness`), where it proves that a non-finite value
    of each input reaches a checked output.  ``first`` (set by the lowering, never by a builder):
    conditions tested before ``status`` is given, where ``conds`` fail, giving INVALID_INPUT
    (``first_why``) instead, so that the deferred test keeps its precedence."""

    conds: tuple[Cond, ...]
    status: Status
    why: str
    deferrable: bool = False
    first: tuple[Cond, ...] = ()
    first_why: str = ""


@dataclass(frozen=True)
class Workspace:
    conds: tuple[Cond, ...]
    domain: str = ""  # "p": the box test of p (the box path's proof covers it: derive.envelope.box_proof)


@dataclass(frozen=True)
class Flag:
    """Where a condition fails the status becomes ``status`` (unless a check ends the call with
    a worse one) and the outputs are written all the same.  A kernel's flags come after its
    workspace tests, which may only raise the status to OUTSIDE_WORKSPACE."""

    conds: tuple[Cond, ...]
    status: Status
    why: str


@dataclass(frozen=True)
class Arg:
    name: str
    symbols: tuple[Any, ...]  # the scalars the kernel reads (inputs) or the output expressions
    doc: str
    shape: tuple[int, ...] = (3,)  # () scalar, (3,) vector, (3, 3) row-major matrix
    optional: bool = False  # an input that may be NULL (C) / None (Python): entries read as 0
    size_text: str = ""  # the C declaration's size when not a number: "6 * {NAME}_JOINTS"

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def c_size(self, macro: str) -> str:
        return self.size_text.replace("{NAME}", macro) if self.size_text else str(self.size)


Statement = Let | Require | Workspace | Flag


@dataclass
class Kernel:
    name: str
    summary: str
    equation: str
    inputs: list[Arg]
    outputs: list[Arg] = field(default_factory=list)
    body: list[Statement] = field(default_factory=list)
    notes: tuple[str, ...] = ()  # more lines for the C header's comment and the Python docstring

    def let(self, name: str, expr: Any, **assumptions: bool) -> sp.Symbol:
        sym = sp.Symbol(name, real=True, **assumptions)
        self.body.append(Let(sym, sp.sympify(expr)))
        return sym

    def require(self, conds: Iterable[Cond], status: Status, why: str, deferrable: bool = False) -> None:
        self.body.append(Require(tuple(conds), status, why, deferrable))

    def output(
        self, name: str, exprs: Iterable[Any], doc: str, shape: tuple[int, ...] = (3,), size_text: str = ""
    ) -> None:
        self.outputs.append(Arg(name, tuple(sp.sympify(e) for e in exprs), doc, shape, size_text=size_text))

    def flag(self, conds: Iterable[Cond], status: Status, why: str) -> None:
        self.body.append(Flag(tuple(conds), status, why))

    @property
    def written_on(self) -> tuple[Status, ...]:
        """The statuses besides OK and OUTSIDE_WORKSPACE after which the outputs are written."""
        return tuple(sorted({st.status for st in self.body if isinstance(st, Flag)}))


def printed_conditions(st: Require | Workspace | Flag) -> tuple[Cond, ...]:
    """Every condition a check prints: its own, then (a Require) those it tests first."""
    return tuple(st.conds) + (st.first if isinstance(st, Require) else ())


def symbols_of(prefix: str, n: int = 3) -> tuple[sp.Symbol, ...]:
    return tuple(sp.Symbol(f"{prefix}{i}", real=True) for i in range(n))


def finite(*syms: Any) -> list[Cond]:
    return [Cond(s, "finite") for s in syms]


def select(cond: Any, if_true: Any, if_false: Any) -> sp.Piecewise:
    """``if_true`` where ``cond`` holds, else ``if_false`` (C: a ternary; Python: np.where).
    Both branches may be evaluated: neither may trap (no division by a possible zero)."""
    return sp.Piecewise((if_true, cond), (if_false, True))


# atan2 kept unevaluated (SymPy would turn atan2(y, positive) into atan(y/x)).
ATAN2 = sp.Function("atan2", real=True)

# x rounded to the nearest integer (ties to even), kept unevaluated: C computes it without libm
# (adding and subtracting 2^52, or 2^23 in float), Python with np.rint.  Its argument is a symbol.
NEAREST = sp.Function("nearest", real=True)

# Symbols the backends print as the configurable tolerance macros (see templates).
SINGULAR_TOL2 = sp.Symbol("SINGULAR_TOL2", positive=True)
ORTHONORMAL_TOL = sp.Symbol("ORTHONORMAL_TOL", positive=True)
REACH_TOL = sp.Symbol("REACH_TOL", positive=True)

# Their values per precision, as the templates print them (derive.conventions.tolerances says what each is).
TOLERANCES = KERNEL_TOLERANCES


def float_text(value: float | sp.Expr) -> str:
    """A float as the shortest text that reads back to it, always with a point or an exponent: the
    one literal form of every printer and template."""
    text = repr(float(value))
    return text if any(c in text for c in ".enN") else text + ".0"


def present(name: str) -> sp.Symbol:
    """1 when the optional input ``name`` was given, 0 when it is NULL (C) or None (Python)."""
    return sp.Symbol(f"has_{name}", real=True)


X_DOC = "spherical coordinates {r (mm), alpha (rad), beta (rad)}"
P_DOC = "position {x, y, z} of O_3 in frame 0 (mm)"
Q_DOC = "leg lengths {q1, q2, q3} (mm)"
TAU_DOC = "leg forces {tau1, tau2, tau3} (N)"
F_DOC = "force {fx, fy, fz} on the mobile base (N)"
