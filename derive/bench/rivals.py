"""The same kernels written the ways a user could instead: CasADi's C code generator, SymPy's
plain ``cse`` + ``ccode``, and ``lambdify``.

Every rival is built from the kernel's own trig-free expressions (:mod:`derive.kernels`), so
all generators compute the same outputs from the same formulas: nothing is retyped.  The
checks of our kernels (``Require``/``Workspace``) have no counterpart in the rivals, which
only compute the outputs.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import sympy as sp
from sympy.printing.c import C99CodePrinter

from ..backends.casadi import to_sx
from ..kernels import Kernel, Let


@dataclass
class Rival:
    """One function as one rival generator produced it."""

    generator: str
    function: str
    source: str               # C text ("" for Python-only rivals)
    seconds: float            # generation time, from the kernel's expressions to C text


def outputs_in_inputs(k: Kernel) -> list:
    """The kernel's outputs with every assignment substituted: functions of the inputs only."""
    env = {}
    for st in k.body:
        if isinstance(st, Let):
            env[st.sym] = st.expr.xreplace(env)
    return [e.xreplace(env) for arg in k.outputs for e in arg.symbols]


def input_symbols(k: Kernel) -> list:
    return [s for a in k.inputs for s in a.symbols]


# --- CasADi -------------------------------------------------------------------------------

def casadi_function(k: Kernel, name: str | None = None) -> ca.Function:
    """The kernel as a CasADi SX Function: one SX input and one output per argument.

    Each assignment is translated once and its SX node reused wherever it is read, so the
    graph shares exactly what the kernel shares; CasADi's own CSE then runs on top."""
    ins = [ca.SX.sym(a.name, a.size) for a in k.inputs]
    env = {s: ins[i][j] for i, a in enumerate(k.inputs) for j, s in enumerate(a.symbols)}
    for st in k.body:
        if isinstance(st, Let):
            env[st.sym] = to_sx(st.expr, env)
    outs = [ca.vertcat(*[to_sx(e, env) for e in a.symbols]) for a in k.outputs]
    return ca.Function(name or k.name, ins, outs, [a.name for a in k.inputs], [a.name for a in k.outputs],
                       {"cse": True})


def casadi_rival(k: Kernel, generator: str = "casadi") -> tuple[Rival, dict]:
    """CasADi's generated C for kernel ``k`` (function ``<generator>_<name>``), and its work sizes."""
    t0 = time.perf_counter()
    f = casadi_function(k, f"{generator}_{k.name}")
    cg = ca.CodeGenerator(f"{generator}_{k.name}.c", {"with_header": False, "casadi_int": "long long int"})
    cg.add(f)
    text = cg.dump()
    seconds = time.perf_counter() - t0
    sizes = {"arg": f.sz_arg(), "res": f.sz_res(), "iw": f.sz_iw(), "w": f.sz_w()}
    return Rival(generator, k.name, text, seconds), sizes


# --- SymPy's plain route -----------------------------------------------------------------

def sympy_rival(k: Kernel) -> Rival:
    """``cse`` over the substituted outputs, each printed by ``ccode``, assembled into a C function
    ``int sympy_<name>(inputs..., outputs...)`` with the same argument order as ours."""
    t0 = time.perf_counter()
    exprs = outputs_in_inputs(k)
    reps, reduced = sp.cse(exprs)
    pr = C99CodePrinter()
    params = [f"const double {a.name}[{a.size}]" if a.shape else f"double {a.name}" for a in k.inputs]
    params += [f"double {a.name}[{a.size}]" for a in k.outputs]
    used = set().union(*(e.free_symbols for _, e in reps), *(e.free_symbols for e in reduced))
    lines = [f"int sympy_{k.name}({', '.join(params)})", "{"]
    for a in k.inputs:
        if a.shape:
            loads = [f"    const double {s.name} = {a.name}[{j}];" for j, s in enumerate(a.symbols) if s in used]
            lines += loads or [f"    (void){a.name};"]
    lines += [f"    const double {sym} = {pr.doprint(e)};" for sym, e in reps]
    flat_outputs = [(a.name, j) for a in k.outputs for j in range(a.size)]
    lines += [f"    {name}[{j}] = {pr.doprint(e)};" for (name, j), e in zip(flat_outputs, reduced)]
    lines += ["    return 0;", "}", ""]
    body = "\n".join(lines)
    return Rival("sympy", k.name, body, time.perf_counter() - t0)


def lambdified(k: Kernel):
    """SymPy's ``lambdify`` of the substituted outputs (numpy, with CSE): f(*input scalars)."""
    return sp.lambdify(input_symbols(k), outputs_in_inputs(k), modules="numpy", cse=True)
