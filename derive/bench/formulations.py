"""The trig-free model a CasADi or SymForce user writes first, built once from the derivation.

    rho = sqrt(x^2 + z^2),  r = |p|
    R(p) = the model's R = R_y(alpha) R_x(-beta) with sin/cos of alpha and beta replaced by their
           p forms (the kernels' own rewriter: sin(alpha) = x/rho, cos(alpha) = z/rho,
           sin(beta) = y/r, cos(beta) = rho/r)
    q_i(p) = |p + R(p) b_i - a_i|                     (from the attachment points)
    J^-1 = dq/dp                                      (by the tool's automatic differentiation)
    inverse law (20):   v = J (qd_dot + K e),  J = (J^-1)^-1 by the tool's solve or inverse, or by
                        an explicit adjugate and one reciprocal of the determinant
    transpose law (22): v = (J^-1)^T K e
    CLDK outputs: p_next = p + dt v, v, e = q_d - q(p); K full 3x3, row-major.

Nothing is typed twice: R(p) comes from :mod:`derive.model` through the kernels' rewriter, the
points from the geometry; each tool then does the vector algebra, the differentiation and the
solve in its own API (:mod:`derive.bench.rivals`, :mod:`derive.bench.symforce_rival`).
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from . import pipeline_access as pa

# the functions the trig-free formulation defines, and which of them need J = (J^-1)^-1
FUNCTIONS = ("ik_p", "jinv", "jacobian", "cldk_step_inverse", "cldk_step_transpose")
NEEDS_INVERSE = ("jacobian", "cldk_step_inverse")


@dataclass(frozen=True)
class TrigFree:
    p: tuple                 # the SymPy symbols p0, p1, p2
    lets: tuple              # (symbol, expression) in order: rho2, r2, rho, r (functions of p)
    R: sp.Matrix             # R(p) in p, rho, r
    base: tuple              # a_i as float triples (frame 0)
    platform: tuple          # b_i as float triples (frame 3)


def trig_free(deriv) -> TrigFree:
    ps = tuple(sp.Symbol(f"p{i}", real=True) for i in range(3))
    sph, lets = pa.spherical(deriv, ps)
    R = deriv.numeric.R.applyfunc(lambda e: sph(e, powers={}))
    used = R.free_symbols
    # only the assignments R reads, and those they read (rho2 and r2 under rho and r)
    keep, order = set(), list(lets.items())
    for sym, expr in reversed(order):
        if sym in used or sym in keep:
            keep.add(sym)
            used = used | expr.free_symbols
    points = lambda pts: tuple(tuple(float(c) for c in v) for v in pts)  # noqa: E731
    return TrigFree(ps, tuple((s, e) for s, e in order if s in keep), R,
                    points(deriv.numeric.base), points(deriv.numeric.platform))


def variants(fn: str) -> tuple[str, ...]:
    """The ways of forming J that the trig-free formulation offers for ``fn``."""
    return ("solve", "adj") if fn in NEEDS_INVERSE else ("",)
