"""The Python backend: one numpy module (``python/<name>.py``), vectorised, the C API's twin,
from ``templates/python/``, printed by :class:`PythonPrinter`."""

from __future__ import annotations

from typing import Any

import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from ..kernels.ir import float_text
from .common import RenderContext, environment, kernel_views
from .printing import StatementPrinting, power, select

NAME = "python"


class PythonPrinter(StatementPrinting, NumPyPrinter):
    """numpy expressions over arrays; ``np`` is the module alias in the generated file."""

    finite_fn = "np.isfinite"
    joiner = " & "
    wrap_conditions = "always"

    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": True, "strict": True})
        self.module_imports.clear()

    def _module_format(self, fqn: str, register: bool = True) -> str:
        return fqn.replace("numpy.", "np.")

    def _print_Float(self, expr: Any) -> str:
        return float_text(expr)

    def _print_Rational(self, expr: Any) -> str:
        return float_text(float(expr))

    def _print_Symbol(self, expr: sp.Symbol) -> str:
        return str(expr.name)

    def _print_Function(self, expr: Any) -> str:
        name = type(expr).__name__
        if name == "atan2":
            return f"np.arctan2({', '.join(self._print(a) for a in expr.args)})"
        if name == "nearest":
            return f"np.rint({self._print(expr.args[0])})"
        return str(super()._print_Function(expr))

    def _print_Piecewise(self, expr: Any) -> str:
        return select(expr, self._print, lambda c, a, b: f"np.where({c}, {a}, {b})")

    def _print_Pow(self, expr: Any, rational: bool = False) -> str:
        return power(self, expr, "1.0", "np.sqrt")


def render(ctx: RenderContext) -> dict[str, str]:
    views = kernel_views(ctx.lowered, PythonPrinter())
    text = environment().get_template("python/module.py.j2").render(**ctx.template_context(views))
    return {f"python/{ctx.geo.name}.py": text}
