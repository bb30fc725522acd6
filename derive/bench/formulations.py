"""The trig-free model a CasADi or SymForce user writes first, built once from the derivation.

    rho = sqrt(x^2 + z^2),  r = |p|
    R(p) = the model's R = R_y(alpha) R_x(-beta) with sin/cos of alpha and beta replaced by their
           p forms (the kernels' own rewriter: sin(alpha) = x/rho, cos(alpha) = z/rho,
           sin(beta) = y/r, cos(beta) = rho/r), in two forms a user writes:
           "expanded": each entry a function of p, rho, r (z/rho, -x y/(rho r), x/r, ...);
           "sincos": the four sines and cosines as values of their own, R's entries products of them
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
FORMS = ("expanded", "sincos")


@dataclass(frozen=True)
class TrigFree:
    p: tuple                 # the SymPy symbols p0, p1, p2
    lets: tuple              # (symbol, expression) in order: rho2, r2, rho, r (functions of p)
    R: sp.Matrix             # R(p) in p, rho, r ("expanded")
    R_sincos: sp.Matrix      # R in the symbols of the sines and cosines ("sincos")
    sincos: tuple            # (symbol, expression in p, rho, r) of sin/cos of alpha and beta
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
    trig = pa.model.TRIG
    R_sincos = deriv.numeric.R.xreplace(trig)
    sincos = tuple((s, sph.subs[s]) for s in trig.values() if s in R_sincos.free_symbols)
    return TrigFree(ps, tuple((s, e) for s, e in order if s in keep), R, R_sincos, sincos,
                    points(deriv.numeric.base), points(deriv.numeric.platform))


def rotation(tf: TrigFree, form: str, env: dict, translate) -> list:
    """R(p) as rows of the tool's expressions: ``env`` maps p's symbols to the tool's inputs and gets
    rho2, r2, rho, r (and, in the "sincos" form, the sines and cosines) added; ``translate(expr, env)``
    turns a SymPy expression into the tool's."""
    for sym, expr in tf.lets:
        env[sym] = translate(expr, env)
    if form == "sincos":
        for sym, expr in tf.sincos:
            env[sym] = translate(expr, env)
    R = tf.R_sincos if form == "sincos" else tf.R
    return [[translate(R[i, j], env) for j in range(3)] for i in range(3)]


def variants(fn: str, tool: str) -> list[tuple[str, str, str]]:
    """(key, R form, way of forming J) of each trig-free variant of ``fn`` for ``tool`` ("casadi"
    or "symforce"): CasADi's J by ``ca.solve`` or the adjugate, SymForce's by ``inv()`` or the
    adjugate; ("", "") where no J is needed."""
    ways = {"casadi": ("solve", "adj"), "symforce": ("inv", "adj")}[tool] if fn in NEEDS_INVERSE else ("",)
    base = "casadi_ad" if tool == "casadi" else "symforce"
    return [(base + ("_sc" if form == "sincos" else "") + (f"_{way}" if way else ""), form, way)
            for form in FORMS for way in ways]
