"""The model's kernels as CasADi functions: :func:`to_sx`, the printer of SymPy expressions into
CasADi SX that every CasADi user of the model shares; :func:`to_function`, a lowered kernel
translated node by node into a ``ca.Function`` (the ordered ``Let`` statements, then the stores,
so it computes what the C computes, in the same order); :func:`functions`, a geometry's exported
functions (saved by the CasADi backend, :mod:`derive.backends.casadi`); and
:func:`geometry_functions`, the same kernels with the geometry as an input, which design
optimisation (:mod:`derive.optimize.problem`) and calibration differentiate.

What differs from the C API:

* no status: the checks (``Require``) and the workspace flag are dropped, so each function is a
  smooth expression of its inputs.  Where the C returns OK or OUTSIDE_WORKSPACE the values agree;
  where it returns INVALID_INPUT or SINGULAR the CasADi value is whatever the arithmetic gives
  (NaN, inf or a huge number).  Test the status with the C or Python kernels when it matters.
* 3x3 arguments are CasADi 3x3 matrices: entry (i, j) is element ``[3*i + j]`` of the C array
  (K, J, J^-1, T_A).  Vectors are 3x1 columns, the scalar ``dt`` and the ratios are 1x1.
* the names are the C names without prefix for inputs and outputs (``p``, ``q``, ``Jinv``...),
  and ``<name>_<function>`` for the function, so ``f(p=...)["q"]`` works.

``ratios(p, u) -> (nu, phi)`` is the C API's ``ratios`` kernel, the transformation ratios of
eqs. (16)-(17) along a direction u (any nonzero length): since (J J^T)^-1 = J^-T J^-1,

    nu  = |u| / |J^-1 u|     (velocity),        phi = |u| / |J^T u|     (force).

Geometry as an input (:func:`geometry_functions`): the same kernels built from a
:class:`derive.model.parallel.Model` whose attachment points are symbols, either the two sides a, b of
the equilateral layout (inputs ``a``, ``b`` in mm) or all six points (inputs ``base`` and
``platform``, 3x3 matrices whose row i is the point a_i or b_i in mm, 18 numbers).  The
workspace limits enter none of these functions (they only set the C API's OUTSIDE_WORKSPACE
flag); they matter for the design problem of :mod:`derive.optimize.problem`, which takes them as its own
variables.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import sympy as sp

from ..kernels import (
    BY_NAME,
    NEAREST,
    ORTHONORMAL_TOL,
    REACH_TOL,
    SINGULAR_TOL2,
    SPECS,
    TOLERANCES,
    Arg,
    Builder,
    Kernel,
    Let,
    present,
    specs,
)
from ..lowering import Lowered, lower
from ..model import parallel as M

# The exported functions of the parallel structure (every geometry), in the order of the C API.
EXPORTED = tuple(s.name for s in SPECS if s.casadi and not s.machine and not s.dynamics)
GEOMETRY_KINDS = ("sides", "points")


def exported(geo) -> tuple:
    """The exported functions of one geometry: with a [wrist] or [tool] also tool_pose, tool_ik
    (ref required: the no-ref choice belongs to the C and Python API) and tool_jacobian."""
    return tuple(s.name for s in specs(geo) if s.casadi)


def build_kernel(builder: Builder, name: str) -> Kernel:
    """One exported function's kernel IR, by its C API name."""
    return BY_NAME[name].build(builder)


# --- SymPy to SX ------------------------------------------------------------------------------

_FUNCTIONS = {
    sp.sin: ca.sin,
    sp.cos: ca.cos,
    sp.atan2: ca.atan2,
    sp.tan: ca.tan,
    NEAREST: lambda x: ca.floor(x + 0.5),
}  # ties differ from the C's (to even): measure zero


_RELATIONS = {
    ">=": lambda a, b: a >= b,
    "<=": lambda a, b: a <= b,
    ">": lambda a, b: a > b,
    "<": lambda a, b: a < b,
    "!=": lambda a, b: a != b,
    "==": lambda a, b: a == b,
}


def _fold(join, parts):
    out = parts[0]
    for part in parts[1:]:
        out = join(out, part)
    return out


class _SX:
    """One translation: each SymPy node kind by its own method, every subexpression once."""

    def __init__(self, env: dict):
        self.env, self.memo = env, {}

    def walk(self, e):
        if e not in self.memo:
            self.memo[e] = self.node(e)
        return self.memo[e]

    def args(self, e) -> list:
        return [self.walk(a) for a in e.args]

    def node(self, e):
        if e.is_Symbol:
            return self.env[e]
        if e.is_Number:
            return ca.SX(float(e))
        if e is sp.pi:
            return ca.SX(ca.pi)
        if e is sp.true or e is sp.false:
            return ca.SX(1.0 if e is sp.true else 0.0)
        if e.is_Add:
            return _fold(lambda a, b: a + b, self.args(e))
        if e.is_Mul:
            return _fold(lambda a, b: a * b, self.args(e))
        if e.is_Pow:
            return self.power(e)
        if e.is_Relational:
            return _RELATIONS[e.rel_op](self.walk(e.lhs), self.walk(e.rhs))
        return self.logic(e)

    def power(self, e):
        base, exp = self.walk(e.base), e.exp
        if exp == sp.Rational(1, 2):
            return ca.sqrt(base)
        if exp == -sp.Rational(1, 2):
            return 1 / ca.sqrt(base)
        return base ** int(exp) if exp.is_Integer else base ** self.walk(exp)

    def logic(self, e):
        """Selections, connectives and the named functions."""
        if isinstance(e, sp.Piecewise):
            (a, cond), (b, _) = e.args
            return ca.if_else(self.walk(cond), self.walk(a), self.walk(b))
        if isinstance(e, sp.logic.boolalg.ITE):
            return ca.if_else(*self.args(e))
        if isinstance(e, (sp.And, sp.Or)):
            return _fold(ca.logic_and if isinstance(e, sp.And) else ca.logic_or, self.args(e))
        if isinstance(e, sp.Not):
            return ca.logic_not(self.walk(e.args[0]))
        if e.func in _FUNCTIONS:
            return _FUNCTIONS[e.func](*self.args(e))
        raise ValueError(f"no CasADi translation for {e.func}")


def to_sx(expr, env: dict):
    """Translate one SymPy expression into SX, with ``env`` mapping SymPy symbols to SX."""
    return _SX(env).walk(sp.sympify(expr))


def matrix_to_sx(mat: sp.Matrix, env: dict) -> ca.SX:
    rows = [[to_sx(mat[i, j], env) for j in range(mat.cols)] for i in range(mat.rows)]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def _symbolic_input(arg: Arg):
    """An SX input of the argument's shape, and its entries in the kernel's (row-major) order."""
    if arg.shape == (3, 3):
        mat = ca.SX.sym(arg.name, 3, 3)
        return mat, [mat[i, j] for i in range(3) for j in range(3)]
    sym = ca.SX.sym(arg.name, arg.size)
    return sym, [sym[i] for i in range(arg.size)]


def _shaped(entries, shape):
    if len(shape) == 2:
        rows, cols = shape
        return ca.vertcat(*[ca.horzcat(*entries[cols * i : cols * i + cols]) for i in range(rows)])
    return ca.vertcat(*entries)


def to_function(low: Lowered, name: str, params: list[tuple[str, ca.SX, dict]] = ()) -> ca.Function:
    """The lowered kernel as an SX function; ``params`` adds (input name, SX, {sympy symbol: SX
    entry}) inputs after the kernel's own, for the geometry symbols the expressions contain."""
    tol = {k: float(v) for k, v in TOLERANCES["double"].items()}
    env = {
        SINGULAR_TOL2: ca.SX(tol["SINGULAR_TOL"] ** 2),
        ORTHONORMAL_TOL: ca.SX(tol["ORTHONORMAL_TOL"]),
        REACH_TOL: ca.SX(tol["REACH_TOL"]),
    }  # tool_ik's selects read them (double's values)
    inputs, names = [], []
    for arg in low.kernel.inputs:
        sx, entries = _symbolic_input(arg)
        env.update(zip(arg.symbols, entries))
        if arg.optional:  # always given here: the choice without it is the C API's
            env[present(arg.name)] = ca.SX(1.0)
        inputs.append(sx)
        names.append(arg.name)
    for pname, sx, mapping in params:
        env.update(mapping)
        inputs.append(sx)
        names.append(pname)
    for st in low.statements:
        if isinstance(st, Let):  # Require and Workspace: no status here (see the module doc)
            env[st.sym] = to_sx(st.expr, env)
    values = {}
    for arg_name, _, expr in low.stores:
        values.setdefault(arg_name, []).append(to_sx(expr, env))
    outputs = [_shaped(values[arg.name], arg.shape) for arg in low.kernel.outputs]
    return ca.Function(name, inputs, outputs, names, [arg.name for arg in low.kernel.outputs])


def functions(deriv: M.Derivation, lowered: dict[str, Lowered] | None = None) -> dict[str, ca.Function]:
    """The exported functions of one geometry.  ``lowered`` may hold the pipeline's already
    lowered API kernels by name (they are lowered here otherwise)."""
    lowered = dict(lowered or {})
    builder = Builder(deriv)
    out = {}
    for name in exported(deriv.geometry):
        low = lowered.get(name) or lower(build_kernel(builder, name))
        out[name] = to_function(low, f"{deriv.geometry.name}_{name}")
    return out


# --- the geometry as an input ---------------------------------------------------------------


def symbolic_points():
    """Six symbolic attachment points: a_i = (a{i}x, a{i}y, a{i}z), b_i likewise (mm)."""

    def three(c):
        return tuple(sp.Matrix(sp.symbols(f"{c}{i}x {c}{i}y {c}{i}z", real=True)) for i in range(1, 4))

    return three("a"), three("b")


def geometry_model(kind: str) -> tuple[M.Model, list]:
    """The model with symbolic geometry, and the parameter inputs: (name, SX, {symbol: entry})."""
    if kind == "sides":
        a, b = ca.SX.sym("a"), ca.SX.sym("b")
        return M.symbolic_equilateral(), [("a", a, {M.a: a}), ("b", b, {M.b: b})]
    if kind == "points":
        base, platform = symbolic_points()
        params = []
        for pname, pts in (("base", base), ("platform", platform)):
            sx = ca.SX.sym(pname, 3, 3)
            params.append((pname, sx, {pts[i][j]: sx[i, j] for i in range(3) for j in range(3)}))
        return M.Model(base, platform), params
    raise ValueError(f"geometry kind must be one of {GEOMETRY_KINDS}, got {kind!r}")


def geometry_functions(geo, kind: str = "sides", names=EXPORTED) -> dict[str, ca.Function]:
    """The exported functions with the geometry as extra inputs after the kernel's own:
    ``(…, a, b)`` for ``kind="sides"``, ``(…, base, platform)`` for ``kind="points"``.
    ``geo`` supplies only the name (and the workspace, which these functions do not use)."""
    sym_model, params = geometry_model(kind)
    builder = Builder(M.Derivation(geo, sym_model, None))
    out = {}
    for name in names:
        out[name] = to_function(lower(build_kernel(builder, name)), f"{geo.name}_{name}_{kind}", params)
    return out


def call_flat(f: ca.Function, args: dict) -> list:
    """Call with the C API's flat arguments (K as 9 row-major numbers); outputs flat, row-major."""
    res = f(**{k: (np.reshape(v, (3, 3)) if k == "K" else v) for k, v in args.items()})
    return [np.ravel(np.array(res[o]), order="C") for o in f.name_out()]
