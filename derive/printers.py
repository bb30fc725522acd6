"""Expression printers for the two backends, and the operation counter that matches them.

Both print integer powers as products and half-integer powers as square roots, so no
``pow()`` call is ever emitted; any other power is an error.
"""
from __future__ import annotations

from collections import Counter

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.numpy import NumPyPrinter

MAX_INLINE_POWER = 8


def _float_text(value) -> str:
    text = repr(float(value))
    return text if any(c in text for c in ".enN") else text + ".0"


def _check_power(expr):
    exp = expr.exp
    if exp.is_Integer and abs(int(exp)) <= MAX_INLINE_POWER:
        return
    if exp.is_Rational and exp.q == 2 and abs(exp.p) == 1:
        return
    raise ValueError(f"power {expr} cannot be printed without pow()")


def _power(printer, expr, one: str, sqrt: str) -> str:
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


class CPrinter(C99CodePrinter):
    """C99 with the real type's literal and math macros of the generated file.

    Every operand that is itself an operation is parenthesised (``(a*b) + c``, ``(x >= c) &&
    ...``), so that no expression relies on operator precedence (MISRA C rule 12.1); the
    parentheses only spell out the parse C makes anyway, so the object code is the same.
    """

    def __init__(self, prefix: str):
        super().__init__({"strict": True})
        self.macro = prefix.upper()

    def _lit(self, value) -> str:
        return f"{self.macro}_R({_float_text(value)})"

    def _print_Float(self, expr):
        return self._lit(expr)

    def _print_Rational(self, expr):
        return self._lit(float(expr))

    def _print_Integer(self, expr):
        # Every number in a kernel is a real, so an integer is printed as a real literal (MISRA C
        # rules 10.3 and 10.4: no int operand in a real expression or comparison).  The compiler
        # converted the int at compile time before, so the object code is the same.
        return self._lit(int(expr))

    def operand(self, expr) -> str:
        """``expr`` printed as an operand: in parentheses when it is an operation."""
        text = self._print(expr)
        return f"({text})" if _has_operator(text) else text

    def _print_Add(self, expr, order=None):
        # as SymPy's, with each term that is a product or quotient in parentheses; a leading
        # minus stays with its term, -a*b as (-a*b), which C reads as (-a)*b as before
        parts = []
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

    def _print_Relational(self, expr):
        return f"{self.operand(expr.lhs)} {expr.rel_op} {self.operand(expr.rhs)}"

    def _print_Symbol(self, expr):
        if expr.name == "SINGULAR_TOL2":
            return f"{self.macro}_SINGULAR_TOL2"
        return expr.name

    def _print_Pow(self, expr):
        return _power(self, expr, self._lit(1), f"{self.macro}_SQRT")

    def all_finite(self, exprs) -> str:
        """One test that every value is finite: x - x is +0 exactly when x is finite and NaN
        otherwise, so a pairwise sum of those is 0 only when all are (one branch, no libm)."""
        terms = [f"({self._print(e)} - {self._print(e)})" for e in exprs]
        while len(terms) > 1:
            terms = [f"({terms[i]} + {terms[i + 1]})" if i + 1 < len(terms) else terms[i]
                     for i in range(0, len(terms), 2)]
        return f"{terms[0]} == {self._lit(0)}"

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name in ("sin", "cos", "atan2"):
            return f"{self.macro}_{name.upper()}({', '.join(self._print(a) for a in expr.args)})"
        raise ValueError(f"no C mapping for {name}")

    _print_sin = _print_cos = _print_atan2 = _print_Function

    def _print_Piecewise(self, expr):
        return _select(expr, self._print, lambda c, a, b: f"(({c}) ? ({a}) : ({b}))")


def _select(expr, pr, fmt):
    """A two-way Piecewise((a, cond), (b, True)), the only kind the kernels build."""
    if len(expr.args) != 2 or expr.args[1].cond != sp.true:
        raise ValueError(f"only two-way selections can be printed: {expr}")
    (a, cond), (b, _) = expr.args
    return fmt(pr(cond), pr(a), pr(b))


class PythonPrinter(NumPyPrinter):
    """numpy expressions over arrays; ``np`` is the module alias in the generated file."""

    def __init__(self):
        super().__init__({"fully_qualified_modules": True, "strict": True})
        self.module_imports.clear()

    def _module_format(self, fqn, register=True):
        return fqn.replace("numpy.", "np.")

    def _print_Float(self, expr):
        return _float_text(expr)

    def _print_Rational(self, expr):
        return _float_text(float(expr))

    def _print_Symbol(self, expr):
        return expr.name

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name == "atan2":
            return f"np.arctan2({', '.join(self._print(a) for a in expr.args)})"
        return super()._print_Function(expr)

    def _print_Piecewise(self, expr):
        return _select(expr, self._print, lambda c, a, b: f"np.where({c}, {a}, {b})")

    def _print_Pow(self, expr, rational=False):
        return _power(self, expr, "1.0", "np.sqrt")


def count_ops(expr) -> Counter:
    """Operations as the printers emit them: add, mul, div, sqrt and each libm function."""
    c = Counter()

    def walk(e):
        if e.is_Atom:
            return
        if e.is_Add:
            c["add"] += len(e.args) - 1
        elif e.is_Mul:
            num = [f for f in e.args if not (f.is_Pow and f.exp.is_negative) and f != -1]
            den = [f for f in e.args if f.is_Pow and f.exp.is_negative]
            c["mul"] += max(len(num) - 1, 0)
            if den:
                c["div"] += 1
                c["mul"] += len(den) - 1
                for f in den:
                    walk(1 / f)
                for f in num:
                    walk(f)
                return
        elif e.is_Pow:
            n = e.exp
            if n.is_Integer:
                c["mul"] += abs(int(n)) - 1
                if n < 0:
                    c["div"] += 1
            else:
                c["sqrt"] += 1
                if n < 0:
                    c["div"] += 1
        elif isinstance(e, sp.Function):
            c[type(e).__name__] += 1
        for arg in e.args:
            walk(arg)

    walk(sp.sympify(expr))
    return c
