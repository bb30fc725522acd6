"""wrenfold's C++ code generation of the trig-free model: the same formulations as SymForce's.

What a wrenfold user writes (``wrenfold`` 0.5, its Python front end over a C++ core): a
``FunctionDescription`` with our arguments (p, q_d, qd_dot as 3x1 matrices, K as 3x3, dt a float
scalar); R(p) from the derivation (:mod:`derive.bench.formulations`, both forms); q_i =
``(p + R b_i - a_i).norm()``, or where every platform point has z = 0 the plane identity q_i =
sqrt(r^2 + |b_i|^2 + |a_i|^2 - 2 a_i . (p + R b_i)) (variants ``_pl``); J^-1 = ``q.jacobian(p)``; J as the
adjugate times one reciprocal of ``det()`` (wrenfold has no symbolic inverse); the outputs as output
arguments.  The whole machine (tool_pose, tool_jacobian): the product of exponentials as SymForce's
rival composes it (:func:`machine_outputs`).  Code generation: ``transpile`` (its CSE, factorisation
and control flow) and ``CppGenerator`` with its default generic spans.

wrenfold at its best:

* its optimisation options: every variant is transpiled with each ``OptimizationParams`` of
  :data:`OPTIONS` (the factorisation passes, binary or n-ary operations) and the one whose code has
  the fewest operations by wrenfold's own count is kept, a division or a call (std::sqrt) weighed as
  :data:`DIVISION_WEIGHT` operations (about their cost relative to an add or a multiply in the
  bench's operation micro-benchmark); the options kept are in the rival's ``options``;
* no copies: the ``extern "C"`` wrapper (our argument order, flat arrays, matrices row-major) hands
  the generated function ``wf::span`` views of our arrays with row-major strides, which is how
  wrenfold's generated functions are meant to be called from plain arrays;
* its own translation unit per variant (C++17, the bench's flags), with wrenfold's span headers.

wrenfold is imported in the bench's process (a compiled extension that changes nothing of SymPy's).
"""
from __future__ import annotations

import importlib.metadata
import re
import time

from . import formulations
from . import pipeline_access as pa
from .rivals import Rival

# factorization_passes x binarize_operations tried for each variant (wrenfold's default: 3, True)
OPTIONS = tuple((passes, binarize) for passes in (3, 0, 1, 2, 4) for binarize in (True, False))
DIVISION_WEIGHT = 8
HEADERS = ("span.h", "span_detail.h")


def version() -> str:
    import wrenfold

    return wrenfold.__version__


def headers() -> dict:
    """{path under the include folder: text} of wrenfold's span headers, from its installed wheel."""
    dist = importlib.metadata.distribution("wrenfold")
    found = {f.name: f for f in dist.files or () if f.name in HEADERS and "include" in str(f)}
    missing = [h for h in HEADERS if h not in found]
    if missing:
        raise SystemExit(f"error: wrenfold's headers {', '.join(missing)} are not installed with it (make venv)")
    return {f"wrenfold/{name}": dist.locate_file(f).read_text() for name, f in found.items()}


def to_wf(expr, env: dict):
    """A SymPy expression of the trig-free model (sums, products, integer and half powers, numbers)
    as a wrenfold expression, ``env`` mapping its symbols to wrenfold values."""
    from wrenfold import sym

    memo = {}

    def walk(e):
        if e in memo:
            return memo[e]
        if e.is_Symbol:
            out = env[e]
        elif e.is_Integer:
            out = sym.integer(int(e))
        elif e.is_Number:
            out = sym.float_constant(float(e))
        elif e.is_Add or e.is_Mul:
            args = [walk(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = out + a if e.is_Add else out * a
        elif e.is_Pow and e.exp.is_Integer:
            out = walk(e.base) ** int(e.exp)
        elif e.is_Pow and e.exp.is_Rational and e.exp.q == 2 and abs(e.exp.p) == 1:
            out = sym.sqrt(walk(e.base)) ** int(e.exp.p)
        else:
            raise ValueError(f"no wrenfold translation for {e}")
        memo[e] = out
        return out

    return walk(expr)


def _legs(tf: formulations.TrigFree, p, form: str, plane: bool):
    from wrenfold import sym

    env = {s: p[i] for i, s in enumerate(tf.p)}
    rows = formulations.rotation(tf, form, env, to_wf)
    if plane:
        return sym.vector(*formulations.plane_leg_lengths(tf, [p[i] for i in range(3)], rows,
                                                          formulations.r2_of(tf, env), sym.sqrt))
    R = sym.matrix(rows)
    return sym.vector(*[(p + R * sym.vector(*b) - sym.vector(*a)).norm() for a, b in zip(tf.base, tf.platform)])


def outputs(tf: formulations.TrigFree, fn: str, ins: dict, form: str, plane: bool) -> dict:
    """{output name: wrenfold matrix} of ``fn`` in the trig-free formulation."""
    from wrenfold import sym

    p = ins["p"]
    q = _legs(tf, p, form, plane)
    if fn == "ik_p":
        return {"q": q}
    Ji = q.jacobian(p)
    if fn == "jinv":
        return {"Jinv": Ji}
    adj = sym.matrix(formulations.adjugate3(Ji))

    def solve(rhs):
        return adj * rhs * (1 / Ji.det())

    if fn == "jacobian":
        return {"J": solve(sym.eye(3))}
    e = ins["qd"] - q
    if fn == "cldk_step_inverse":
        v = solve(ins["qd_dot"] + ins["K"] * e)
    elif fn == "cldk_step_transpose":
        v = Ji.T * (ins["K"] * e)
    else:
        raise ValueError(f"the trig-free formulation has no {fn}")
    return {"p_next": p + ins["dt"] * v, "v": v, "e": e}


def _rodrigues(w, theta):
    from wrenfold import sym

    K = sym.matrix([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    return sym.eye(3) + sym.sin(theta) * K + (1 - sym.cos(theta)) * (K * K)


def machine_outputs(tf, wr: formulations.Wrist, fn: str, ins: dict, form: str, plane: bool) -> dict:
    """The whole machine as SymForce's rival composes it (:func:`symforce_rival.machine_pose`):
    [R(p) p; 0 1] E_1 .. E_n [R0 t0; 0 1] as (rotation, translation) pairs, Rot_j by Rodrigues from
    ``sym.cos``/``sym.sin`` of theta_j; tool_pose: T = (P, R_tool row-major); tool_jacobian:
    [P.jacobian(x); omega_k = vee(dR_tool/dx_k R_tool^T)] blockdiag(J, I), x = (p, theta), J of the legs
    by the adjugate (q with ``plane`` by the plane identity)."""
    from wrenfold import sym

    p, theta = ins["p"], ins["theta"]
    n = len(wr.axes)
    env = {s: p[i] for i, s in enumerate(tf.p)}
    R = sym.matrix(formulations.rotation(tf, form, env, to_wf))
    t = p
    for j, (w, c) in enumerate(zip(wr.axes, wr.points)):
        rot = _rodrigues(w, theta[j])
        t = t + R * ((sym.eye(3) - rot) * sym.vector(*c))
        R = R * rot
    P, Rt = t + R * sym.vector(*wr.t0), R * sym.matrix(wr.R0)
    if fn == "tool_pose":
        return {"T": sym.vector(*[P[i] for i in range(3)], *[Rt[i, j] for i in range(3) for j in range(3)])}
    xs = [p[i] for i in range(3)] + [theta[j] for j in range(n)]
    rows = [[P[i].diff(x) for x in xs] for i in range(3)]
    om = []
    for x in xs:
        S = Rt.diff(x) * Rt.T
        om.append((S[2, 1], S[0, 2], S[1, 0]))
    rows += [[om[c][i] for c in range(len(xs))] for i in range(3)]
    Ji = _legs(tf, p, form, plane).jacobian(p)
    J = sym.matrix(formulations.adjugate3(Ji)) * (1 / Ji.det())
    legs = sym.matrix([row[:3] for row in rows]) * J
    return {"J": sym.matrix([[legs[i, j] for j in range(3)] + rows[i][3:] for i in range(6)])}


def _description(tf, k: pa.Kernel, name: str, form: str, plane: bool, wr=None):
    import wrenfold as wf
    from wrenfold import type_info

    desc = wf.FunctionDescription(name)
    ins = {}
    for a in k.inputs:
        if not a.shape:
            ins[a.name] = desc.add_input_argument(a.name, type_info.ScalarType(type_info.NumericType.Float))
        else:
            rows, cols = (tuple(a.shape) + (1,))[:2]
            ins[a.name] = desc.add_input_argument(a.name, type_info.MatrixType(rows, cols))
    if k.name in formulations.MACHINE_FUNCTIONS:
        outs = machine_outputs(tf, wr, k.name, ins, form, plane)
    else:
        outs = outputs(tf, k.name, ins, form, plane)
    for a in k.outputs:
        desc.add_output_argument(a.name, False, outs[a.name])
    return desc


_COUNT = re.compile(r"^\s*// (\w+): (\d+)$", re.M)


def cost(code: str) -> int:
    """wrenfold's own operation count of generated code, a division or a call weighed DIVISION_WEIGHT."""
    counts = {kind: int(n) for kind, n in _COUNT.findall(code)}
    return counts.get("total", 0) + (DIVISION_WEIGHT - 1) * (counts.get("divide", 0) + counts.get("call", 0))


def generate(tf, k: pa.Kernel, v: formulations.Formulation, wr=None) -> tuple[str, dict]:
    """(C++ of function ``v.key``_``k.name``'s implementation, the options kept) at wrenfold's best
    options (:data:`OPTIONS`, the first of the cheapest)."""
    import wrenfold as wf

    best = None
    for passes, binarize in OPTIONS:
        params = wf.OptimizationParams()
        params.factorization_passes, params.binarize_operations = passes, binarize
        desc = _description(tf, k, f"{v.key}_{k.name}_impl", v.form, v.plane, wr)
        code = wf.CppGenerator().generate(wf.transpile(desc, optimization_params=params))
        if best is None or cost(code) < best[0]:
            best = (cost(code), code, {"factorization_passes": passes, "binarize_operations": binarize})
    return best[1], best[2]


def _span(a) -> str:
    rows, cols = (tuple(a.shape) + (1,))[:2]
    return (f"wf::make_span({a.name}, wf::make_constant_value_pack<{rows}, {cols}>(), "
            f"wf::make_constant_value_pack<{cols}, 1>())")


def unit(k: pa.Kernel, key: str, code: str) -> str:
    """One C++ translation unit: the generated function in a namespace of its own and the
    ``extern "C" int <key>_<name>(inputs..., outputs...)`` wrapper that calls it on spans."""
    params = ", ".join([f"const double {a.name}[{a.size}]" if a.shape else f"double {a.name}" for a in k.inputs]
                       + [f"double {a.name}[{a.size}]" for a in k.outputs])
    args = [_span(a) if a.shape else a.name for a in k.inputs] + [_span(a) for a in k.outputs]
    name = f"{key}_{k.name}"
    return "\n".join([
        f"// wrenfold {version()}'s C++ of {name} (rendered by derive/bench/wrenfold_rival.py; benchmark only).",
        "#include <cmath>", "", '#include "wrenfold/span.h"', "",
        f"namespace {name}_gen {{", code.rstrip(), "}", "",
        f'extern "C" int {name}({params});',
        f'extern "C" int {name}({params})', "{",
        f"    {name}_gen::{name}_impl<double>({', '.join(args)});", "    return 0;", "}", ""])


def rivals(tf: formulations.TrigFree, k: pa.Kernel, wr: formulations.Wrist | None = None) -> list[Rival]:
    """wrenfold's variants of kernel ``k``'s function (none for a function it has no formulation of;
    the whole machine's with ``wr``, the geometry's wrist)."""
    made = []
    if k.name in formulations.MACHINE_FUNCTIONS and wr is None:
        return made
    for v in formulations.variants(k.name, "wrenfold", tf.in_plane):
        t0 = time.perf_counter()
        code, options = generate(tf, k, v, wr)
        text = unit(k, v.key, code)
        made.append(Rival(v.key, k.name, text, time.perf_counter() - t0, "plain", suffix=".cc",
                          headers=headers(), options=options))
    return made
