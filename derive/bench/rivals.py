"""The same functions written the ways a user could instead, each rival in each of its natural
formulations.

* CasADi's C code generator (``cse: True``):
  - ``casadi``: the model's formulation, J^-1 = J_A^-1 T_A rewritten in p entry by entry
    (``build_kernels(structured=False)``);
  - ``casadi_ir``: exactly our kernels' expressions (what our formulation buys, apart from what
    our code generation buys);
  - ``casadi_ad[_sc][_solve|_adj]``: the trig-free q(p) built from the attachment points
    (:mod:`derive.bench.formulations`; ``_sc``: R from sine and cosine values), J^-1 by
    ``ca.jacobian``, J by ``ca.solve`` or by an explicit adjugate times one reciprocal of ``ca.det``.
* SymPy's plain route (``sympy``): the model's formulation substituted into functions of the
  inputs, ``sympy.cse``, ``ccode``; ``sympy_pl`` (where every platform point has z = 0): the trig-free
  q(p) by the plane identity, differentiated by SymPy, J by the cofactors, then the same route.
* SymForce: :mod:`derive.bench.symforce_rival` (run in its own process); wrenfold:
  :mod:`derive.bench.wrenfold_rival`.
* ``_pl`` variants (CasADi AD, SymForce, wrenfold, SymPy), where every platform point has z = 0: q(p)
  by the plane identity p . R b_i = 0 (:func:`formulations.plane_leg_lengths`).
* ``ours_nochecks``: our lowered kernels with every check dropped (for the benchmark only).

The checks of our kernels (``Require``/``Workspace``, the outputs' finiteness) have no
counterpart in the rivals, which only compute the outputs.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import jinja2
import sympy as sp
from sympy.printing.c import C99CodePrinter

from . import formulations
from . import pipeline_access as pa


@dataclass
class Rival:
    """One function as one rival generator produced it."""

    variant: str              # e.g. casadi_ad_adj; the C symbol is <variant>_<function>
    function: str
    source: str               # C (or C++) text; "" for Python-only rivals
    seconds: float            # generation time, from the expressions to the source text
    convention: str = "plain"  # plain: int f(inputs..., outputs...) like ours; casadi: f(arg, res, iw, w, mem)
    sizes: dict = field(default_factory=dict)   # CasADi's work sizes
    suffix: str = ".c"        # the unit's language: ".c" or ".cc" (C++)
    headers: dict = field(default_factory=dict)  # {path under the include folder: text} the unit includes
    options: dict = field(default_factory=dict)  # the generator's options kept (wrenfold's best)


def outputs_in_inputs(k: pa.Kernel) -> list:
    """The kernel's outputs with every assignment substituted: functions of the inputs only."""
    env = {s: sp.Float(v, 17) for s, v in pa.constants(k).items()}
    for st in k.body:
        if isinstance(st, pa.Let):
            env[st.sym] = st.expr.xreplace(env)
    return [e.xreplace(env) for arg in k.outputs for e in arg.symbols]


def input_symbols(k: pa.Kernel) -> list:
    return [s for a in k.inputs for s in a.symbols]


# --- CasADi -------------------------------------------------------------------------------

def casadi_function(k: pa.Kernel, name: str | None = None) -> ca.Function:
    """The kernel as a CasADi SX Function: one SX input and one output per argument.

    Each assignment is translated once and its SX node reused wherever it is read, so the
    graph shares exactly what the kernel shares; CasADi's own CSE then runs on top."""
    ins = [ca.SX.sym(a.name, a.size) for a in k.inputs]
    env = {s: ins[i][j] for i, a in enumerate(k.inputs) for j, s in enumerate(a.symbols)}
    env.update({s: ca.SX(v) for s, v in pa.constants(k).items()})
    for st in k.body:
        if isinstance(st, pa.Let):
            env[st.sym] = pa.to_sx(st.expr, env)
    outs = [ca.vertcat(*[pa.to_sx(e, env) for e in a.symbols]) for a in k.outputs]
    return ca.Function(name or k.name, ins, outs, [a.name for a in k.inputs], [a.name for a in k.outputs],
                       {"cse": True})


def _row_major(m: ca.SX) -> ca.SX:
    return ca.vertcat(*[m[i, j] for i in range(m.shape[0]) for j in range(m.shape[1])])


def casadi_legs(tf: formulations.TrigFree, p: ca.SX, form: str, plane: bool = False) -> ca.SX:
    """q(p) in CasADi, R(p) in ``form``: ``ca.norm_2(p + R b_i - a_i)``, or with ``plane`` the plane
    identity (:func:`formulations.plane_leg_lengths`, r^2 the value R's r is the root of)."""
    env = {s: p[i] for i, s in enumerate(tf.p)}
    R = formulations.rotation(tf, form, env, pa.to_sx)
    if plane:
        return ca.vertcat(*formulations.plane_leg_lengths(tf, [p[i] for i in range(3)], R,
                                                          formulations.r2_of(tf, env), ca.sqrt))
    R = ca.vertcat(*[ca.horzcat(*row) for row in R])
    return ca.vertcat(*[ca.norm_2(p + R @ ca.DM(b) - ca.DM(a)) for a, b in zip(tf.base, tf.platform)])


def casadi_ad_function(tf: formulations.TrigFree, k: pa.Kernel, form: str, inverse: str,
                       name: str | None = None, plane: bool = False) -> ca.Function:
    """The trig-free formulation in CasADi: R(p) in ``form`` ("expanded" or "sincos"), q(p) from the
    attachment points (with ``plane``, by the plane identity), J^-1 = ca.jacobian(q, p), J by
    ``ca.solve`` (inverse="solve") or by ``ca.adj`` times 1/``ca.det`` (inverse="adj").  Inputs and
    outputs as those of kernel ``k`` (matrices row-major)."""
    ins = {a.name: ca.SX.sym(a.name, a.size) for a in k.inputs}
    p = ins["p"]
    q = casadi_legs(tf, p, form, plane)
    outs = {}
    if k.name == "ik_p":
        outs["q"] = q
    else:
        Ji = ca.jacobian(q, p)

        def solve(rhs):
            if inverse == "solve":
                return ca.solve(Ji, rhs)
            return ca.mtimes(ca.adj(Ji), rhs) * (1 / ca.det(Ji))

        if k.name == "jinv":
            outs["Jinv"] = _row_major(Ji)
        elif k.name == "jacobian":
            outs["J"] = _row_major(solve(ca.SX.eye(3)))
        elif k.name in ("cldk_step_inverse", "cldk_step_transpose"):
            e = ins["qd"] - q
            K = ca.reshape(ins["K"], 3, 3).T                 # row-major input
            if k.name == "cldk_step_inverse":
                v = solve(ins["qd_dot"] + ca.mtimes(K, e))
            else:
                v = ca.mtimes(Ji.T, ca.mtimes(K, e))
            outs.update({"p_next": p + ins["dt"] * v, "v": v, "e": e})
        else:
            raise ValueError(f"the trig-free formulation has no {k.name}")
    return ca.Function(name or k.name, list(ins.values()), [outs[a.name] for a in k.outputs],
                       list(ins), [a.name for a in k.outputs], {"cse": True})


def _rodrigues(w, c, s, eye, cross_matrix):
    K = cross_matrix(w)
    return eye + s * K + (1 - c) * (K @ K)


def _sx_skew(w) -> ca.SX:
    x, y, z = (float(v) for v in w)
    return ca.SX(ca.DM([[0, -z, y], [z, 0, -x], [-y, x, 0]]))


def casadi_poe(tf: formulations.TrigFree, wr: formulations.Wrist, p: ca.SX, theta: ca.SX, form: str):
    """(P, R_tool) of the product of exponentials in CasADi: [R(p) p; 0 1] E_1 .. E_n [R0 t0; 0 1] as 4 x 4
    SX products, Rot_j = I + sin(theta_j) [w_j]x + (1 - cos(theta_j)) [w_j]x^2."""
    env = {s: p[i] for i, s in enumerate(tf.p)}
    R = ca.vertcat(*[ca.horzcat(*row) for row in formulations.rotation(tf, form, env, pa.to_sx)])

    def homogeneous(rot, t):
        return ca.vertcat(ca.horzcat(rot, t), ca.SX(ca.DM([[0, 0, 0, 1]])))

    eye = ca.SX.eye(3)
    T = homogeneous(R, p)
    for j, (w, c) in enumerate(zip(wr.axes, wr.points)):
        rot = _rodrigues(w, ca.cos(theta[j]), ca.sin(theta[j]), eye, _sx_skew)
        T = T @ homogeneous(rot, (eye - rot) @ ca.DM(c))
    T = T @ homogeneous(ca.SX(ca.DM(wr.R0)), ca.SX(ca.DM(wr.t0)))
    return T[0:3, 3], T[0:3, 0:3]


def casadi_machine_function(tf: formulations.TrigFree, wr: formulations.Wrist, k: pa.Kernel, form: str,
                            inverse: str, name: str | None = None, plane: bool = False) -> ca.Function:
    """tool_pose or tool_jacobian from the product of exponentials (:func:`casadi_poe`); the Jacobian as
    a CasADi user writes it: d(P, omega)/d(p, theta) by ``ca.jacobian`` (omega_k = vee(dR_tool/dx_k
    R_tool^T)) times blockdiag(J, I), J of the legs by ``ca.solve`` or the adjugate of ``ca.jacobian(q, p)``."""
    p, theta = ca.SX.sym("p", 3), ca.SX.sym("theta", len(wr.axes))
    P, Rt = casadi_poe(tf, wr, p, theta, form)
    if k.name == "tool_pose":
        out = ca.vertcat(P, _row_major(Rt))
    elif k.name == "tool_jacobian":
        x = ca.vertcat(p, theta)
        dP = ca.jacobian(P, x)
        dR = ca.jacobian(ca.vec(Rt), x)           # column-major vec: entry (i, j) at 3 j + i
        cols = []
        for c in range(x.shape[0]):
            S = ca.reshape(dR[:, c], 3, 3) @ Rt.T
            cols.append(ca.vertcat(S[2, 1], S[0, 2], S[1, 0]))
        D = ca.vertcat(dP, ca.horzcat(*cols))
        Ji = ca.jacobian(casadi_legs(tf, p, form, plane), p)
        J = ca.solve(Ji, ca.SX.eye(3)) if inverse == "solve" else ca.adj(Ji) * (1 / ca.det(Ji))
        n = len(wr.axes)
        out = _row_major(ca.horzcat(D[:, 0:3] @ J, D[:, 3:3 + n]))
    else:
        raise ValueError(f"the product of exponentials has no {k.name}")
    # dense: the C API's layout (structural zeros of the wrist's columns are written, as ours writes them)
    return ca.Function(name or k.name, [p, theta], [ca.densify(out)], ["p", "theta"], [k.outputs[0].name],
                       {"cse": True})


def casadi_c(f: ca.Function) -> tuple[str, dict]:
    # the harness reads every output densely (a sparse one would be written compressed)
    assert all(f.sparsity_out(i).is_dense() for i in range(f.n_out())), f"{f.name()}: a sparse output"
    cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False, "casadi_int": "long long int"})
    cg.add(f)
    return cg.dump(), {"arg": f.sz_arg(), "res": f.sz_res(), "iw": f.sz_iw(), "w": f.sz_w()}


def casadi_rival(k: pa.Kernel, variant: str = "casadi") -> Rival:
    """CasADi's generated C for kernel ``k`` (function ``<variant>_<name>``)."""
    t0 = time.perf_counter()
    text, sizes = casadi_c(casadi_function(k, f"{variant}_{k.name}"))
    return Rival(variant, k.name, text, time.perf_counter() - t0, "casadi", sizes)


def casadi_ad_rivals(tf: formulations.TrigFree, k: pa.Kernel, wr: formulations.Wrist | None = None) -> list[Rival]:
    return [casadi_ad_rival(tf, k, v, wr) for v in formulations.variants(k.name, "casadi", tf.in_plane)]


def casadi_ad_function_of(tf, k, form, inverse, name=None, wr=None, plane=False) -> ca.Function:
    """The trig-free q(p) (parallel functions) or the product of exponentials (whole machine)."""
    if k.name in formulations.MACHINE_FUNCTIONS:
        return casadi_machine_function(tf, wr, k, form, inverse, name, plane)
    return casadi_ad_function(tf, k, form, inverse, name, plane)


def casadi_ad_rival(tf: formulations.TrigFree, k: pa.Kernel, v: formulations.Formulation,
                    wr: formulations.Wrist | None = None) -> Rival:
    t0 = time.perf_counter()
    text, sizes = casadi_c(casadi_ad_function_of(tf, k, v.form, v.inverse, f"{v.key}_{k.name}", wr, v.plane))
    return Rival(v.key, k.name, text, time.perf_counter() - t0, "casadi", sizes)


# --- SymPy's plain route -----------------------------------------------------------------

def c_params(k: pa.Kernel, real: str = "double") -> str:
    params = [f"const {real} {a.name}[{a.size}]" if a.shape else f"{real} {a.name}" for a in k.inputs]
    params += [f"{real} {a.name}[{a.size}]" for a in k.outputs]
    return ", ".join(params)


def sympy_rival(k: pa.Kernel) -> Rival:
    """``cse`` over the substituted outputs, each printed by ``ccode``, assembled into a C function
    ``int sympy_<name>(inputs..., outputs...)`` with the same argument order as ours."""
    t0 = time.perf_counter()
    text = sympy_c("sympy", k, outputs_in_inputs(k))
    return Rival("sympy", k.name, text, time.perf_counter() - t0)


def sympy_plane_outputs(tf: formulations.TrigFree, k: pa.Kernel) -> list:
    """The trig-free formulation in SymPy with q(p) by the plane identity, as a SymPy user writes it:
    R(p) expanded (rho, r substituted), q_i = sqrt(r^2 + |b_i|^2 + |a_i|^2 - 2 a_i . (p + R b_i)),
    J^-1 = ``q.jacobian(p)``, J = the adjugate (the cofactors) times one reciprocal of the determinant;
    the outputs of kernel ``k`` (matrices row-major) in its input symbols."""
    ins = {a.name: a.symbols for a in k.inputs}
    p = sp.Matrix(ins["p"])
    env = {s: p[i] for i, s in enumerate(tf.p)}
    R = formulations.rotation(tf, "expanded", env, lambda e, en: e.xreplace(en))
    q = sp.Matrix(formulations.plane_leg_lengths(tf, list(p), R, formulations.r2_of(tf, env), sp.sqrt))
    outs = {}
    if k.name == "ik_p":
        outs["q"] = q
    else:
        Ji = q.jacobian(p)

        def solve(rhs):         # the cofactors typed out: SymPy's adjugate() and det() expand for minutes
            adj = sp.Matrix(formulations.adjugate3(Ji))
            return adj * rhs * (1 / sum(Ji[0, j] * adj[j, 0] for j in range(3)))

        if k.name == "jinv":
            outs["Jinv"] = Ji
        elif k.name == "jacobian":
            outs["J"] = solve(sp.eye(3))
        elif k.name in ("cldk_step_inverse", "cldk_step_transpose"):
            e = sp.Matrix(ins["qd"]) - q
            K = sp.Matrix(3, 3, ins["K"])                     # row-major input
            v = solve(sp.Matrix(ins["qd_dot"]) + K * e) if k.name == "cldk_step_inverse" else Ji.T * (K * e)
            outs.update({"p_next": p + ins["dt"][0] * v, "v": v, "e": e})
        else:
            raise ValueError(f"the trig-free formulation has no {k.name}")
    return [x for a in k.outputs for x in outs[a.name]]      # sp.Matrix iterates row-major


def sympy_plane_rival(tf: formulations.TrigFree, k: pa.Kernel) -> Rival:
    """SymPy's cse + ccode of :func:`sympy_plane_outputs` (``int sympy_pl_<name>(...)``), a C unit of its own."""
    t0 = time.perf_counter()
    text = sympy_c("sympy_pl", k, sympy_plane_outputs(tf, k))
    return Rival("sympy_pl", k.name, "#include <math.h>\n\n" + text, time.perf_counter() - t0)


def sympy_c(prefix: str, k: pa.Kernel, exprs: list) -> str:
    """``cse`` over the outputs ``exprs`` (functions of the inputs), each printed by ``ccode``, as a C
    function ``int <prefix>_<name>(inputs..., outputs...)`` with the same argument order as ours."""
    reps, reduced = sp.cse(exprs)
    pr = C99CodePrinter()
    used = set().union(*(e.free_symbols for _, e in reps), *(e.free_symbols for e in reduced))
    lines = [f"int {prefix}_{k.name}({c_params(k)})", "{"]
    for a in k.inputs:
        if a.shape:
            loads = [f"    const double {s.name} = {a.name}[{j}];" for j, s in enumerate(a.symbols) if s in used]
            lines += loads or [f"    (void){a.name};"]
    lines += [f"    const double {sym} = {pr.doprint(e)};" for sym, e in reps]
    flat_outputs = [(a.name, j) for a in k.outputs for j in range(a.size)]
    lines += [f"    {name}[{j}] = {pr.doprint(e)};" for (name, j), e in zip(flat_outputs, reduced)]
    lines += ["    return 0;", "}", ""]
    return "\n".join(lines)


def sympy_steps_rival(k: pa.Kernel) -> Rival:
    """SymPy's plain route for a straight-line program it cannot substitute (tool_ik, whose selections
    SymPy's Piecewise folding rejects once substituted): ``sympy.cse`` over the kernel's own
    assignments and outputs, each printed by ``ccode`` (selections as ternaries, the nearest integer as
    ``floor(x + 1/2)``), in the program's order; ``int sympy_<name>(inputs..., outputs...)``."""
    t0 = time.perf_counter()
    env = {s: sp.Float(v, 17) for s, v in pa.constants(k).items()}
    nearest = {pa.NEAREST: lambda x: sp.floor(x + sp.Rational(1, 2))}
    lets = [(st.sym, st.expr.xreplace(env).replace(pa.NEAREST, nearest[pa.NEAREST]))
            for st in k.body if isinstance(st, pa.Let)]
    outs = [e.xreplace(env) for a in k.outputs for e in a.symbols]
    live = set().union(*(e.free_symbols for e in outs))      # only what the outputs read (the checks' values go)
    for sym, e in reversed(lets):
        if sym in live:
            live |= e.free_symbols
    lets = [(sym, e) for sym, e in lets if sym in live]
    reps, reduced = sp.cse([e for _, e in lets] + outs, symbols=sp.numbered_symbols("cse_"))
    pr = C99CodePrinter()
    rep_of = dict(reps)
    emitted, lines = set(), [f"int sympy_{k.name}({c_params(k)})", "{"]
    used = set().union(*(e.free_symbols for _, e in reps), *(e.free_symbols for e in reduced))
    for a in k.inputs:
        if a.shape:
            lines += [f"    const double {s.name} = {a.name}[{j}];" for j, s in enumerate(a.symbols) if s in used]

    def need(expr):                 # the common subexpressions expr reads, each once, dependencies first
        for s in sorted(expr.free_symbols, key=lambda x: x.name):
            if s in rep_of and s not in emitted:
                need(rep_of[s])
                emitted.add(s)
                lines.append(f"    const double {s.name} = {pr.doprint(rep_of[s])};")

    for (sym, _), e in zip(lets, reduced):
        need(e)
        lines.append(f"    const double {sym.name} = {pr.doprint(e)};")
    flat_outputs = [(a.name, j) for a in k.outputs for j in range(a.size)]
    for (name, j), e in zip(flat_outputs, reduced[len(lets):]):
        need(e)
        lines.append(f"    {name}[{j}] = {pr.doprint(e)};")
    lines += ["    return 0;", "}", ""]
    return Rival("sympy", k.name, "\n".join(lines), time.perf_counter() - t0)


def lambdified(k: pa.Kernel):
    """SymPy's ``lambdify`` of the substituted outputs (numpy, with CSE): f(*input scalars)."""
    return sp.lambdify(input_symbols(k), outputs_in_inputs(k), modules="numpy", cse=True)


# --- ours without the checks (measured, never shipped) -----------------------------------------

def stripped(k: pa.Kernel) -> pa.Kernel:
    """Kernel ``k`` with its checks (Require, Workspace) dropped: only the assignments and outputs."""
    return pa.Kernel(k.name, k.summary, k.equation, list(k.inputs), list(k.outputs),
                     [st for st in k.body if isinstance(st, pa.Let)])


def ours_nochecks_view(k: pa.Kernel, prefix: str) -> dict:
    """The lowered kernel without any check (the outputs' finiteness test that lowering adds is
    dropped too), as the C template prints it; the same CSE and printer as ours."""
    low = pa.lower(stripped(k))
    low.statements = [st for st in low.statements if isinstance(st, pa.Let)]
    view = pa.c_view(low, prefix)
    assert all(st["kind"] == "let" for st in view["statements"])
    return view


def ours_nochecks_source(ks: list, prefix: str, env: jinja2.Environment) -> tuple[str, dict]:
    """One C unit with ``int ours_nochecks_<name>(...)`` for each kernel; generation seconds."""
    seconds, views = {}, []
    for k in ks:
        t0 = time.perf_counter()
        views.append(ours_nochecks_view(k, prefix))
        seconds[k.name] = time.perf_counter() - t0
    text = env.get_template("ours_nochecks.c.j2").render(prefix=prefix, PREFIX=prefix.upper(), kernels=views)
    return text, seconds
