"""A decision procedure for "is this expression identically zero?" on the model's expressions.

The expressions are rational in r, a, b, p and the sines and cosines of alpha and beta, with
square roots of known radicands (leg lengths, |p|, sqrt(x^2 + z^2)).  The test

1. names each square root by a symbol s with s^2 = radicand,
2. replaces sin/cos by the rational parametrisation sin = 2t/(1+t^2), cos = (1-t^2)/(1+t^2),
   which builds sin^2 + cos^2 = 1 in,
3. clears denominators and reduces every power of each radical symbol modulo s^2 = radicand.

What is left is a polynomial in the radical symbols of degree <= 1 in each, with rational
coefficients over Q(sqrt(3)); it is zero exactly when its expansion is (assuming, as holds for
the model's radicands, that no radicand is a perfect square).
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from typing import Any

import mpmath
import sympy as sp

from .parallel import alpha, beta

t_alpha, t_beta = sp.symbols("t_alpha t_beta", real=True)
_WEIERSTRASS = {
    sp.sin(alpha): 2 * t_alpha / (1 + t_alpha**2),
    sp.cos(alpha): (1 - t_alpha**2) / (1 + t_alpha**2),
    sp.sin(beta): 2 * t_beta / (1 + t_beta**2),
    sp.cos(beta): (1 - t_beta**2) / (1 + t_beta**2),
}


def name_radicals(expr: Any, radicals: Sequence[tuple[Any, Any]]) -> Any:
    """Replace radicand**(k/2) by s**k for each (s, radicand) in ``radicals``."""
    bases = {sp.sympify(rad): sym for sym, rad in radicals}

    def is_radical(e):
        return e.is_Pow and e.base in bases and e.exp.is_Rational and e.exp.q == 2

    return sp.sympify(expr).replace(is_radical, lambda e: bases[e.base] ** (2 * e.exp))


def _rationalise_trig(expr):
    return sp.expand_trig(sp.sympify(expr)).xreplace(_WEIERSTRASS)


def is_zero(expr, radicals=()) -> bool:
    """Whether ``expr`` vanishes identically: the symbolic test, confirmed where it says no."""
    return decide(expr, radicals)[0]


def decide(expr, radicals=()) -> tuple[bool, str]:
    """(is zero, how it was decided).  A 'no' of the symbolic test is confirmed by evaluation at
    rational points (60 digits): the reduction could only err towards 'no', if a radicand were a
    perfect square, and a true non-zero shows at once as a value far above the working precision."""
    if symbolic_zero(expr, radicals):
        return True, "symbolic"
    if evaluates_to_zero(expr, radicals):
        return True, "rational points"
    return False, "symbolic, confirmed at rational points"


def evaluates_to_zero(expr, radicals=(), points: int = 5, digits: int = 60, seed: int = 3) -> bool:
    e = sp.sympify(expr).xreplace({sym: sp.sqrt(rad) for sym, rad in radicals})
    rng = random.Random(seed)
    syms = sorted(e.free_symbols, key=str)
    with mpmath.workdps(digits):
        for _ in range(points):
            point = {s: sp.Rational(rng.randint(101, 999), rng.randint(101, 999)) for s in syms}
            if abs(sp.N(e.subs(point), digits)) > sp.Float(10) ** (20 - digits):
                return False
    return True


def symbolic_zero(expr, radicals=()) -> bool:
    """The decision procedure of the module docstring."""
    e = _rationalise_trig(name_radicals(expr, radicals))
    rads = [(s, _rationalise_trig(rad)) for s, rad in radicals]
    num = sp.numer(sp.together(e))
    for _ in range(len(rads) + 2):
        num = sp.expand(num)
        if num == 0:
            return True
        reduced = num
        for sym, rad in rads:
            if reduced.has(sym):
                poly = sp.Poly(reduced, sym)
                reduced = sum(c * rad ** (k // 2) * sym ** (k % 2) for (k,), c in poly.terms())
        reduced = sp.numer(sp.together(reduced))
        if sp.expand(reduced - num) == 0:
            break
        num = reduced
    return sp.expand(num) == 0


def witness(expr_a, expr_b, symbols, seed: int = 1, digits: int = 30):
    """Evaluate two expressions at one pseudo-random point (for the report's side-by-side)."""
    rng = random.Random(seed)
    point = {s: sp.Rational(rng.randint(1, 99), 100) for s in symbols}
    with mpmath.workdps(digits):
        va = sp.N(sp.sympify(expr_a).subs(point), digits)
        vb = sp.N(sp.sympify(expr_b).subs(point), digits)
    return point, va, vb
