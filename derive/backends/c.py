"""The C backend: C99 firmware kernels (``c/<name>.h``, ``c/<name>.c``) from
``templates/c/``, printed by :class:`CPrinter`."""

from __future__ import annotations

from typing import Any

import sympy as sp
from sympy.printing.c import C99CodePrinter

from ..kernels.ir import float_text
from .common import RenderContext, environment, kernel_views
from .printing import StatementPrinting, power, select

NAME = "c"


def _has_operator(text: str) -> bool:
    """Whether printed C has a binary operator outside parentheses (a leading minus is unary)."""
    depth = 0
    for i, ch in enumerate(text):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif depth == 0 and ch in "*/+-<>=!&|?" and not (i == 0 and ch == "-"):
            return True
    return False


class CPrinter(StatementPrinting, C99CodePrinter):
    """C99 with the real type's literal and math macros of the generated file.

    Every operand that is itself an operation is parenthesised (``(a*b) + c``, ``(x >= c) &&
    ...``), so that no expression relies on operator precedence (MISRA C rule 12.1); the
    parentheses only spell out the parse C makes anyway, so the object code is the same.
    """

    def __init__(self, prefix: str) -> None:
        super().__init__({"strict": True})
        self.macro = prefix.upper()

    def _lit(self, value: Any) -> str:
        return f"{self.macro}_R({float_text(value)})"

    def _print_Float(self, expr: Any) -> str:
        return self._lit(expr)

    def _print_Rational(self, expr: Any) -> str:
        return self._lit(float(expr))

    def _print_Integer(self, expr: Any) -> str:
        # Every number in a kernel is a real, so an integer is printed as a real literal (MISRA C
        # rules 10.3 and 10.4: no int operand in a real expression or comparison).  The compiler
        # converted the int at compile time before, so the object code is the same.
        return self._lit(int(expr))

    def operand(self, expr: Any) -> str:
        """``expr`` printed as an operand: in parentheses when it is an operation."""
        text = self._print(expr)
        return f"({text})" if _has_operator(text) else text

    def _print_Add(self, expr: Any, order: str | None = None) -> str:
        # as SymPy's, with each term that is a product or quotient in parentheses; a leading
        # minus stays with its term, -a*b as (-a*b), which C reads as (-a)*b as before
        parts: list[str] = []
        for term in self._as_ordered_terms(expr, order=order):
            t = self._print(term)
            sign = "+"
            if t.startswith("-") and not term.is_Add:
                sign, t = "-", t[1:]
            if term.is_Add or _has_operator(t):
                t = f"({sign}{t})" if not parts and sign == "-" else f"({t})"
                if not parts:
                    sign = "+"
            parts += [sign, t]
        return ("" if parts[0] == "+" else parts[0]) + " ".join(parts[1:])

    def _print_Relational(self, expr: Any) -> str:
        return f"{self.operand(expr.lhs)} {expr.rel_op} {self.operand(expr.rhs)}"

    def _print_Symbol(self, expr: sp.Symbol) -> str:
        if expr.name in ("SINGULAR_TOL2", "ORTHONORMAL_TOL", "REACH_TOL"):
            return f"{self.macro}_{expr.name}"
        return str(expr.name)

    def _print_Pow(self, expr: Any) -> str:
        return power(self, expr, self._lit(1), f"{self.macro}_SQRT")

    def all_finite(self, exprs: list[Any]) -> str:
        """One test that every value is finite: x - x is +0 exactly when x is finite and NaN
        otherwise, so a pairwise sum of those is 0 only when all are (one branch, no libm)."""
        terms = [f"({self._print(e)} - {self._print(e)})" for e in exprs]
        while len(terms) > 1:
            terms = [
                f"({terms[i]} + {terms[i + 1]})" if i + 1 < len(terms) else terms[i] for i in range(0, len(terms), 2)
            ]
        return f"{terms[0]} == {self._lit(0)}"

    def _print_nearest(self, expr: Any) -> str:
        """x rounded to the nearest integer without libm (templates/c/machine_macros.c.j2): below
        ROUND_MAGIC adding and subtracting it rounds the fraction away; above, x is an integer."""
        (x,) = expr.args
        if not x.is_Symbol:
            raise ValueError(f"nearest() of an expression: name it first ({expr})")
        x, m, zero = self._print(x), f"{self.macro}_ROUND_MAGIC", self._lit(0.0)
        return (
            f"(({x} >= {zero}) ? (({x} < {m}) ? (({x} + {m}) - {m}) : {x}) : "
            f"(({x} > -{m}) ? (({x} - {m}) + {m}) : {x}))"
        )

    def _print_Function(self, expr: Any) -> str:
        name = type(expr).__name__
        if name == "nearest":
            return self._print_nearest(expr)
        if name in ("sin", "cos", "atan2"):
            return f"{self.macro}_{name.upper()}({', '.join(self._print(a) for a in expr.args)})"
        raise ValueError(f"no C mapping for {name}")

    _print_sin = _print_cos = _print_atan2 = _print_Function

    def _print_Piecewise(self, expr: Any) -> str:
        return select(expr, self._print, lambda c, a, b: f"(({c}) ? ({a}) : ({b}))")


def render(ctx: RenderContext) -> dict[str, str]:
    env = environment()
    views = kernel_views(ctx.lowered, CPrinter(ctx.geo.name))
    common = ctx.template_context(views)
    name = ctx.geo.name
    return {
        f"c/{name}.h": env.get_template("c/header.h.j2").render(**common),
        f"c/{name}.c": env.get_template("c/source.c.j2").render(**common),
        "c/CMakeLists.txt": env.get_template("c/CMakeLists.txt.j2").render(**common),
    }
