"""Operations of an expression as the backends print it: the counts in every banner, the
manifest and the op budget."""
from __future__ import annotations

from collections import Counter

import sympy as sp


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
        elif isinstance(e, sp.Function) and type(e).__name__ == "nearest":
            c["add"] += 2          # (x + 2^52) - 2^52 and its selects: no libm
        elif isinstance(e, sp.Function):
            c[type(e).__name__] += 1
        for arg in e.args:
            walk(arg)

    walk(sp.sympify(expr))
    return c
