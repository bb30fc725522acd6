"""The trig-free model a CasADi or SymForce user writes first, built once from the derivation.

    rho = sqrt(x^2 + z^2),  r = |p|
    R(p) = the model's R = R_y(alpha) R_x(-beta) with sin/cos of alpha and beta replaced by their
           p forms (the kernels' own rewriter: sin(alpha) = x/rho, cos(alpha) = z/rho,
           sin(beta) = y/r, cos(beta) = rho/r), in two forms a user writes:
           "expanded": each entry a function of p, rho, r (z/rho, -x y/(rho r), x/r, ...);
           "sincos": the four sines and cosines as values of their own, R's entries products of them
    q_i(p) = |p + R(p) b_i - a_i|                     (from the attachment points)
    the plane identity, where every b_i has z = 0 (frame 3): R e_z = p / r, so p . R b_i = r b_i,z = 0
    and q_i(p) = sqrt(r^2 + |b_i|^2 + |a_i|^2 - 2 a_i . (p + R(p) b_i))   (variants "_pl")
    J^-1 = dq/dp                                      (by the tool's automatic differentiation)
    inverse law (20):   v = J (qd_dot + K e),  J = (J^-1)^-1 by the tool's solve or inverse, or by
                        an explicit adjugate and one reciprocal of the determinant
    transpose law (22): v = (J^-1)^T K e
    CLDK outputs: p_next = p + dt v, v, e = q_d - q(p); K full 3x3, row-major.

The whole machine (a geometry with a ``[wrist]``), as a user composes it:

    T(p, theta) = [R(p) p; 0 1] E_1(theta_1) .. E_n(theta_n) [R0 t0; 0 1],
    E_j = [Rot_j, (I - Rot_j) c_j; 0 1],  Rot_j the rotation by theta_j about w_j (from sin/cos of
    theta_j, or the tool's own rotation type), c_j a point of axis j
    tool_pose:     T[12] = (P, R_tool row-major)
    tool_jacobian: [dP/d(p, theta); omega_k = vee(dR_tool/dx_k R_tool^T)] blockdiag(J, I),
                   J = (J^-1)^-1 of the legs as above (by solve/inv or the adjugate)
    tool_ik:       the closed form of derive/machine/ik.py as our kernel states it (every branch,
                   the same selection rule), given to the tools that can express a selection.

Nothing is typed twice: R(p) comes from :mod:`derive.model.parallel` through the kernels' rewriter, the
points from the geometry; each tool then does the vector algebra, the differentiation and the
solve in its own API (:mod:`derive.bench.rivals`, :mod:`derive.bench.symforce_rival`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import sympy as sp

from . import pipeline_access as pa

# the functions the trig-free formulation defines, and which of them need J = (J^-1)^-1
FUNCTIONS = ("ik_p", "jinv", "jacobian", "cldk_step_inverse", "cldk_step_transpose")
NEEDS_INVERSE = ("jacobian", "cldk_step_inverse", "tool_jacobian")
# the functions that read the legs' lengths q(p) (where the plane identity can change them)
READS_LEGS = FUNCTIONS + ("tool_jacobian",)
# the ways each tool forms J = (J^-1)^-1 (wrenfold has no symbolic inverse: the adjugate only)
WAYS = {"casadi": ("solve", "adj"), "symforce": ("inv", "adj"), "wrenfold": ("adj",)}
BASES = {"casadi": "casadi_ad", "symforce": "symforce", "wrenfold": "wrenfold"}
# the whole machine's functions the product of exponentials defines (tool_ik: the closed form only)
MACHINE_FUNCTIONS = ("tool_pose", "tool_jacobian")
# the dynamics (a geometry with [dynamics]): Lagrange's equations by each tool's differentiation
# (derive.bench.lagrange for CasADi, derive.bench.symforce_rival for SymForce)
DYNAMICS_FUNCTIONS = ("inverse_dynamics", "forward_dynamics")
# rivals that cannot be built for a function, and why (the page says so)
NOT_BUILT: dict = {
    ("wrenfold", "tool_ik"): "wrenfold 0.5.3's transpile of the closed form (our IR, its selections as `sym.where`, "
    "its default options) grew past 22 GB of memory (of 23 GB) when tried and was killed by "
    "the system",
    ("sympy", "forward_dynamics"): "SymPy's plain route (the kernel's outputs substituted into functions of the "
    "inputs, `sympy.cse`, `ccode`) had not finished after 7 minutes when tried",
    ("symforce", "forward_dynamics"): "SymForce's code generation (`CppConfig()` defaults) of Lagrange's equations "
    "solved for the accelerations (the 6 x 6 M by `Matrix.solve`, SymEngine's LU) "
    "had not finished after 7 minutes when tried (its `inverse_dynamics` takes "
    "about 45 s per variant)",
    ("wrenfold", "inverse_dynamics"): "no Lagrangian formulation is written for wrenfold (the rivals of the dynamics "
    "are CasADi's and SymForce's)",
    ("wrenfold", "forward_dynamics"): "no Lagrangian formulation is written for wrenfold (the rivals of the dynamics "
    "are CasADi's and SymForce's)",
}
FORMS = ("expanded", "sincos")


@dataclass(frozen=True)
class TrigFree:
    p: tuple  # the SymPy symbols p0, p1, p2
    lets: tuple  # (symbol, expression) in order: rho2, r2, rho, r (functions of p)
    R: sp.Matrix  # R(p) in p, rho, r ("expanded")
    R_sincos: sp.Matrix  # R in the symbols of the sines and cosines ("sincos")
    sincos: tuple  # (symbol, expression in p, rho, r) of sin/cos of alpha and beta
    base: tuple  # a_i as float triples (frame 0)
    platform: tuple  # b_i as float triples (frame 3)

    @property
    def in_plane(self) -> bool:
        """Every platform point in the plane z = 0 of frame 3: where the plane identity holds."""
        return all(b[2] == 0.0 for b in self.platform)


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
    return TrigFree(
        ps,
        tuple((s, e) for s, e in order if s in keep),
        R,
        R_sincos,
        sincos,
        points(deriv.numeric.base),
        points(deriv.numeric.platform),
    )


@dataclass(frozen=True)
class Wrist:
    """The wrist and tool of a geometry with a [wrist], as float data a user types in."""

    axes: tuple  # w_j, unit directions (frame 3 at zero angles)
    points: tuple  # c_j, a point of each axis
    t0: tuple  # the tool point at zero angles (frame 3)
    R0: tuple  # the tool's rotation at zero angles, rows


def wrist(geo) -> Wrist:
    m = pa.Machine(geo)
    vec = lambda v: tuple(float(c) for c in v)  # noqa: E731
    return Wrist(
        tuple(vec(w) for w in m.w),
        tuple(vec(c) for c in m.points),
        vec(m.t0),
        tuple(tuple(float(m.R0[i, j]) for j in range(3)) for i in range(3)),
    )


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


class Formulation(NamedTuple):
    key: str  # the variant's name; its C symbol is <key>_<function>
    form: str  # R(p)'s form (FORMS), "" for our IR
    inverse: str  # the way J is formed (WAYS), "rot3", "ir", or "" where no J is needed
    plane: bool = False  # q(p) by the plane identity


def variants(fn: str, tool: str, plane: bool = False) -> list[Formulation]:
    """Each trig-free variant of ``fn`` for ``tool`` ("casadi", "symforce" or "wrenfold"): both forms
    of R(p), each way of forming J the tool has (WAYS), and, with ``plane`` (the geometry's
    :attr:`TrigFree.in_plane`), the same again with q(p) by the plane identity ("_pl") for the
    functions that read q (READS_LEGS)."""
    ways = WAYS[tool] if fn in NEEDS_INVERSE else ("",)
    base = BASES[tool]
    if fn == "tool_ik":  # the closed form: our IR with its selections as each tool writes them
        return [Formulation("symforce_ir", "", "ir")] if tool == "symforce" else []
    if fn in MACHINE_FUNCTIONS:
        base += "_poe"
    elif fn not in FUNCTIONS:
        return []
    identities = (False, True) if plane and fn in READS_LEGS else (False,)
    made = [
        Formulation(
            base + ("_sc" if form == "sincos" else "") + ("_pl" if pl else "") + (f"_{way}" if way else ""),
            form,
            way,
            pl,
        )
        for pl in identities
        for form in FORMS
        for way in ways
    ]
    if tool == "symforce" and fn == "tool_pose":
        made.append(Formulation("symforce_rot3", "expanded", "rot3"))  # sf.Rot3.from_angle_axis compositions
    return made


def adjugate3(m) -> list:
    """The adjugate of a 3x3 matrix (the transposed cofactors) as rows, for any tool whose matrix is
    indexed ``m[i, j]``; det(m) = sum_j m[0, j] adj[j][0]."""

    def c(i: int, j: int) -> Any:
        return (
            m[(i + 1) % 3, (j + 1) % 3] * m[(i + 2) % 3, (j + 2) % 3]
            - m[(i + 1) % 3, (j + 2) % 3] * m[(i + 2) % 3, (j + 1) % 3]
        )

    return [[c(j, i) for j in range(3)] for i in range(3)]


def r2_of(tf: TrigFree, env: dict):
    """r^2 = |p|^2 as the tool's value, from ``env`` once :func:`rotation` has filled it."""
    return env[next(s for s, _ in tf.lets if s.name == "r2")]


def plane_leg_lengths(tf: TrigFree, p, R, r2, sqrt) -> list:
    """q_i = sqrt(r^2 + |b_i|^2 + |a_i|^2 - 2 a_i . (p + R b_i)) as the tool's values (``p``: its three
    entries, ``R``: rows of its entries, ``r2``: |p|^2, ``sqrt``: its square root), the products with a
    zero coordinate of a_i or b_i left out as a user typing the constant vectors would.  Only where
    every b_i has z = 0: then p . R b_i = r (R e_z) . (R b_i) = r b_i,z = 0 (R e_z = p / r: the
    model's R = R_y(alpha) R_x(-beta) points frame 3's z axis along p)."""
    if not tf.in_plane:
        raise ValueError("the plane identity needs every platform point at z = 0 of frame 3")
    out = []
    for a, b in zip(tf.base, tf.platform):
        dot = None
        for k in range(3):
            if a[k] == 0.0:
                continue
            term = p[k]
            for j in range(2):  # b_z = 0
                if b[j] != 0.0:
                    term = term + R[k][j] * b[j]
            term = a[k] * term
            dot = term if dot is None else dot + term
        c = sum(x * x for x in a) + sum(x * x for x in b)
        out.append(sqrt(r2 + c - 2 * dot) if dot is not None else sqrt(r2 + c))
    return out
