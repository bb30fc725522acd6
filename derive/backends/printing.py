"""What the expression printers of the backends share: literals, powers without pow(), and the
two-way selections the kernels build.  Each backend's printer is a SymPy printer class
(``_print_X`` methods) in the backend's own module."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import sympy as sp

from ..kernels.ir import Cond

MAX_INLINE_POWER = 8


def _check_power(expr: Any) -> None:
    exp = expr.exp
    if exp.is_Integer and abs(int(exp)) <= MAX_INLINE_POWER:
        return
    if exp.is_Rational and exp.q == 2 and abs(exp.p) == 1:
        return
    raise ValueError(f"power {expr} cannot be printed without pow()")


def power(printer: Any, expr: Any, one: str, sqrt: str) -> str:
    """x**n as a product, x**-n as one over it, x**(+-1/2) through ``sqrt``: never pow()."""
    _check_power(expr)
    base, exp = printer.parenthesize(expr.base, sp.printing.precedence.PRECEDENCE["Mul"] + 1), expr.exp
    if exp.is_Integer:
        n = int(exp)
        prod = "*".join([base] * abs(n))
        if n > 0:
            return prod if n == 1 else f"({prod})"
        return f"{one}/{base if n == -1 else '(' + prod + ')'}"
    root = f"{sqrt}({printer._print(expr.base)})"
    return root if exp > 0 else f"{one}/{root}"


def select(expr: Any, pr: Callable[[Any], str], fmt: Callable[[str, str, str], str]) -> str:
    """A two-way Piecewise((a, cond), (b, True)), the only kind the kernels build."""
    if len(expr.args) != 2 or expr.args[1].cond != sp.true:
        raise ValueError(f"only two-way selections can be printed: {expr}")
    (a, cond), (b, _) = expr.args
    return fmt(pr(cond), pr(a), pr(b))


class StatementPrinting:
    """The checks of a kernel printed as one condition: each backend's printer sets how a value
    is tested finite (``finite_fn``), how conditions are joined (``joiner``), when each is
    parenthesised (``wrap_conditions``: "always", as numpy's & binds tighter than comparisons, or
    "joined", only when several are joined, as MISRA C rule 12.1 asks), and may test several
    values at once (``all_finite``) or print comparison operands its own way (``operand``)."""

    finite_fn = "isfinite"
    joiner = " && "
    wrap_conditions = "joined"

    doprint: Callable[[Any], str]  # the SymPy printer's (every backend's printer is one)

    def operand(self, expr: Any) -> str:
        return self.doprint(expr)

    def condition(self, c: Cond) -> str:
        if c.op == "finite":
            return f"{self.finite_fn}({self.doprint(c.lhs)})"
        return f"{self.operand(c.lhs)} {c.op} {self.operand(c.rhs)}"

    def conditions(self, conds: Sequence[Cond]) -> str:
        """The conditions of one check, several finiteness tests as one where the printer can
        (``all_finite``), at the place of the first."""
        finite = [c.lhs for c in conds if c.op == "finite"]
        group = getattr(self, "all_finite", None)
        if group is None or len(finite) < 2:
            parts = [self.condition(c) for c in conds]
        else:
            parts, placed = [], False
            for c in conds:
                if c.op != "finite":
                    parts.append(self.condition(c))
                elif not placed:
                    parts.append(group(finite))
                    placed = True
        if self.wrap_conditions == "always" or (self.wrap_conditions == "joined" and len(parts) > 1):
            parts = [f"({p})" for p in parts]
        return self.joiner.join(parts)
