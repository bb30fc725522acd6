"""Operations of an expression as the backends print it: the counts in every banner, the
manifest and the op budget."""

from __future__ import annotations

from collections import Counter
from typing import Any

import sympy as sp

Ops = Counter[str]


def _mul(e: sp.Mul, c: Ops) -> list[Any]:
    """A product's multiplications and division; the factors to walk (each divisor as 1/f)."""
    num = [f for f in e.args if not (f.is_Pow and f.exp.is_negative) and f != -1]
    den = [f for f in e.args if f.is_Pow and f.exp.is_negative]
    c["mul"] += max(len(num) - 1, 0)
    if not den:
        return list(e.args)
    c["div"] += 1
    c["mul"] += len(den) - 1
    return [1 / f for f in den] + num


def _pow(e: sp.Pow, c: Ops) -> None:
    n = e.exp
    if n.is_Integer:
        c["mul"] += abs(int(n)) - 1
    else:
        c["sqrt"] += 1
    if n < 0:
        c["div"] += 1


def _node(e: sp.Basic, c: Ops) -> list[Any]:
    """Count one node's operations; return the subexpressions to walk."""
    if e.is_Add:
        c["add"] += len(e.args) - 1
    elif e.is_Mul:
        return _mul(e, c)
    elif e.is_Pow:
        _pow(e, c)
    elif isinstance(e, sp.Function) and type(e).__name__ == "nearest":
        c["add"] += 2  # (x + 2^52) - 2^52 and its selects: no libm
    elif isinstance(e, sp.Function):
        c[type(e).__name__] += 1
    return list(e.args)


def count_ops(expr: Any) -> Ops:
    """Operations as the printers emit them: add, mul, div, sqrt and each libm function."""
    c: Ops = Counter()
    stack = [sp.sympify(expr)]
    while stack:
        e = stack.pop()
        if not e.is_Atom:
            stack.extend(reversed(_node(e, c)))
    return c
