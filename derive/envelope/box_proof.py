"""The box path's proof: over the workspace box, every check of p a kernel makes holds, proven
once per geometry by interval arithmetic with adaptive subdivision.

A kernel whose prelude is :meth:`derive.kernels.builder.Builder.from_p` tests p against the box
without trig (r^2 against r_min^2 and r_max^2, each angle limit as the sign of a linear form in
p); a NaN or an infinity fails that test.  Its *checks of p* are the ``Require`` statements that
read nothing but p (through the kernel's assignments): p finite, rho^2 > 0, every leg's Q_i > 0,
J^-1's singularity test, and the outputs' finiteness when the outputs read only p.  Where every
one of them is proven to pass for every p that passes the box test, the kernel's box path
(:class:`BoxPath`) is its lowered program without them: the box test first, then the same
assignments and the checks of the other inputs (q_d, K, dt, tau, u), status OK.  Everything
else takes the full path, unchanged.  The two paths compute the same values and statuses: the
full path's dropped checks would all pass, and its workspace test is the box test.

The domain.  p is parametrised without trig by (r, u, v), u = x/z = tan(alpha) and v = y/rho =
tan(beta): rho = r / sqrt(1 + v^2), z = rho / sqrt(1 + u^2), x = u z, y = v rho; every p with
z > 0 and rho > 0 has one such (r, u, v).  A p that passes the box test as the kernel computes it
in float (unit roundoff u_f = 2^-24; double is finer) may lie slightly outside the exact box: r^2
carries three roundings, x against fl(tan * z) two, y against fl(tan * fl(rho)) five, so each of
r, u and v lies within about 5 u_f of the exact range relatively.  The domain is the box widened
by :data:`WIDEN` = 1e-6 relatively (about 17 u_f) on every face, which contains every such p.

The enclosures.  Each assignment is evaluated over a sub-box as an interval that contains the
exact value and every value the kernel computes in float or double: each operation's interval is
widened by gamma_{n-1} = (n-1) u_f / (1 - (n-1) u_f) times the magnitude of its operands (a sum or
product of n terms, in any order and with any fused multiply-add), each literal by u_f, and by
2^-40 relatively more for the double arithmetic of the bounds themselves.  A check is proven on a
sub-box when its enclosures decide it: ``a > b`` when min a > max b, finite when the enclosure lies
within +-1e30 (float's largest is 3.4e38).  J^-1's test reads the tolerance: the proof takes the
larger default (float's), and a C build that sets another tolerance takes the full path
(templates/c/source.c.j2).  A sub-box left undecided is halved along its widest side (relative to
the domain) until every check is proven, a check is seen to fail at a sub-box's centre (refuted:
the kernel is singular or undefined inside the box; the centre and two opposite corners of each are
tried), or :data:`MAX_BOXES` sub-boxes were
evaluated (undecided).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy as sp

from ..conventions.tolerances import KERNEL as KERNEL_TOLERANCES
from ..geometry import Geometry
from ..kernels import Flag, Let, Require, Workspace
from ..kernels.ir import SINGULAR_TOL2, Cond, Statement
from ..lowering import Lowered, Store

U_FLOAT = 2.0**-24  # the unit roundoff of float, the coarser of the two precisions
SLACK = 2.0**-40  # relative: the double arithmetic of the enclosures' own bounds
TINY = 2.0**-140  # absolute, per operation: float's gradual underflow (its spacing is 2^-149)
WIDEN = 1e-6  # relative widening of every face of the box (the box test's float rounding)
FINITE_BOUND = 1e30  # an enclosure within +-this is finite in float
GRID = (4, 4, 4)  # the first subdivision of (r, u, v)
MAX_BOXES = 4000  # sub-boxes evaluated per kernel before the proof gives up (undecided)
# the tolerance J^-1's singularity test reads: the larger default of the two precisions
PROOF_SINGULAR_TOL2 = max(float(t["SINGULAR_TOL"]) for t in KERNEL_TOLERANCES.values()) ** 2

Interval = tuple[np.ndarray, np.ndarray]


class NoEnclosure(Exception):
    """An expression the evaluator has no sound enclosure for."""


@dataclass
class BoxPath:
    """One kernel's proof and, where proven, its box path (what the C backend prints first)."""

    kernel: str
    verdict: str  # "proven", "refuted", "undecided", "not applicable"
    reason: str  # one line for the report and the manifest
    boxes: int = 0  # sub-boxes evaluated
    uses_tolerance: bool = False  # a dropped check reads SINGULAR_TOL2 (the C path needs the default)
    gate: tuple[Cond, ...] = ()
    prelude: list[Let] = field(default_factory=list)  # what the box test reads
    statements: list[Statement] = field(default_factory=list)  # after the box test
    stores: list[Store] = field(default_factory=list)
    lower_bounds: dict[str, float] = field(default_factory=dict)  # comparison -> least lhs - rhs proven

    @property
    def proven(self) -> bool:
        return self.verdict == "proven"

    def summary(self) -> dict[str, Any]:
        return {"path": "box" if self.proven else "full", "proof": self.verdict, "reason": self.reason}


# --- interval arithmetic ------------------------------------------------------------------


def _gamma(n: int) -> float:
    return n * U_FLOAT / (1.0 - n * U_FLOAT) if n > 0 else 0.0


_ROUNDING = [1.0]  # 0 while a point is evaluated in plain double (looking for a check that fails)


def _widen(lo: np.ndarray, hi: np.ndarray, mag: np.ndarray, rel: float, ops: int) -> Interval:
    if not _ROUNDING[0]:
        return lo, hi
    err = (rel + SLACK) * mag * (1.0 + SLACK) + ops * TINY
    return lo - err, hi + err


def _mag(iv: Interval) -> np.ndarray:
    return np.maximum(np.abs(iv[0]), np.abs(iv[1]))


def _const(value: float, n: int) -> Interval:
    v = np.full(n, value)
    return _widen(v, v.copy(), np.abs(v), U_FLOAT, 1)


def _add(terms: list[Interval]) -> Interval:
    lo = np.sum([t[0] for t in terms], axis=0)
    hi = np.sum([t[1] for t in terms], axis=0)
    mag = np.sum([_mag(t) for t in terms], axis=0)
    return _widen(lo, hi, mag, _gamma(len(terms) - 1), len(terms))


def _mul2(a: Interval, b: Interval) -> Interval:
    products = np.stack([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    return products.min(axis=0), products.max(axis=0)


def _mul(factors: list[Interval]) -> Interval:
    lo, hi = factors[0]
    for f in factors[1:]:
        lo, hi = _mul2((lo, hi), f)
    return _widen(lo, hi, _mag((lo, hi)), _gamma(len(factors) - 1), len(factors))


def _power(a: Interval, n: int) -> Interval:
    """a**n, n >= 1, as the kernels print it (a product of n factors)."""
    lo, hi = a[0] ** n, a[1] ** n
    if n % 2 == 0:
        straddles = (a[0] < 0) & (a[1] > 0)
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
        lo = np.where(straddles, 0.0, lo)
    return _widen(lo, hi, _mag((lo, hi)), _gamma(n - 1), n)


def _reciprocal(a: Interval) -> Interval:
    straddles = ~((a[0] > 0) | (a[1] < 0))  # also True for NaN
    lo = np.where(straddles, -np.inf, 1.0 / a[1])
    hi = np.where(straddles, np.inf, 1.0 / a[0])
    return _widen(lo, hi, _mag((lo, hi)), _gamma(1), 1)


def _sqrt(a: Interval) -> Interval:
    undefined = ~(a[0] >= 0)  # a negative (or NaN) argument: NaN in the kernel
    lo = np.where(undefined, np.nan, np.sqrt(np.maximum(a[0], 0.0)))
    hi = np.where(undefined, np.nan, np.sqrt(np.maximum(a[1], 0.0)))
    return _widen(lo, hi, _mag((lo, hi)), _gamma(1), 1)


def _hull(a: Interval, b: Interval) -> Interval:
    return np.minimum(a[0], b[0]), np.maximum(a[1], b[1])


Env = dict[sp.Symbol, Interval]
Evaluator = Callable[[Env, int], Interval]


def compile_enclosure(expr: Any) -> Evaluator:
    """A function (env, n) -> the enclosure of ``expr`` over n sub-boxes (env: symbol -> interval)."""
    expr = sp.sympify(expr)
    if expr.is_Symbol:
        if expr == SINGULAR_TOL2:
            return lambda env, n: _const(PROOF_SINGULAR_TOL2, n)
        return lambda env, n: env[expr]
    if expr.is_number:
        value = float(expr)
        return lambda env, n: _const(value, n)
    if expr.is_Add:
        parts = [compile_enclosure(a) for a in expr.args]
        return lambda env, n: _add([p(env, n) for p in parts])
    if expr.is_Mul:
        parts = [compile_enclosure(a) for a in expr.args]
        return lambda env, n: _mul([p(env, n) for p in parts])
    if expr.is_Pow and expr.exp.is_Integer:
        base, k = compile_enclosure(expr.base), int(expr.exp)
        if k > 0:
            return lambda env, n: _power(base(env, n), k)
        return lambda env, n: _reciprocal(_power(base(env, n), -k) if k < -1 else base(env, n))
    if expr.is_Pow and expr.exp in (sp.Rational(1, 2), sp.Rational(-1, 2)):
        base, inverse = compile_enclosure(expr.base), expr.exp < 0
        return lambda env, n: _reciprocal(_sqrt(base(env, n))) if inverse else _sqrt(base(env, n))
    if isinstance(expr, sp.Piecewise) and len(expr.args) == 2:
        a, b = compile_enclosure(expr.args[0].expr), compile_enclosure(expr.args[1].expr)
        return lambda env, n: _hull(a(env, n), b(env, n))
    name = type(expr).__name__
    if name == "atan2":
        y, x = (compile_enclosure(a) for a in expr.args)
        return lambda env, n: _bounded(math.pi, y(env, n), x(env, n))
    if name in ("sin", "cos"):
        (a,) = (compile_enclosure(a) for a in expr.args)
        return lambda env, n: _bounded(1.0, a(env, n))
    raise NoEnclosure(f"no enclosure for {name}")


def _bounded(limit: float, *args: Interval) -> Interval:
    """[-limit, limit] (widened) where every argument is finite, NaN where one may not be."""
    finite = np.logical_and.reduce([np.isfinite(a[0]) & np.isfinite(a[1]) for a in args])
    edge = limit * (1.0 + 8 * U_FLOAT)
    return np.where(finite, -edge, np.nan), np.where(finite, edge, np.nan)


# --- the domain ----------------------------------------------------------------------------


def domain(geo: Geometry) -> np.ndarray:
    """[(lo, hi)] of (r, u = tan(alpha), v = tan(beta)), every face widened by :data:`WIDEN`."""
    rows = [geo.r_range, tuple(math.tan(a) for a in geo.alpha_range), tuple(math.tan(b) for b in geo.beta_range)]
    out = []
    for lo, hi in rows:
        out.append((lo - WIDEN * abs(lo) - 1e-12, hi + WIDEN * abs(hi) + 1e-12))
    return np.array(out)


def _p_of(box_lo: np.ndarray, box_hi: np.ndarray) -> list[Interval]:
    """Enclosures of p = (x, y, z) over sub-boxes of (r, u, v)."""
    n = len(box_lo)
    r = (box_lo[:, 0], box_hi[:, 0])
    u = (box_lo[:, 1], box_hi[:, 1])
    v = (box_lo[:, 2], box_hi[:, 2])
    one = _const(1.0, n)
    rho = _mul([r, _reciprocal(_sqrt(_add([one, _power(v, 2)])))])
    z = _mul([rho, _reciprocal(_sqrt(_add([one, _power(u, 2)])))])
    return [_mul([u, z]), _mul([v, rho]), z]


# --- the proof of one kernel ---------------------------------------------------------------


def _p_workspace(low: Lowered) -> Workspace | None:
    spaces = [st for st in low.statements if isinstance(st, Workspace)]
    if len(spaces) == 1 and spaces[0].domain == "p":
        return spaces[0]
    return None


def _reads(st: Statement) -> set[Any]:
    if isinstance(st, Let):
        return set(st.expr.free_symbols)
    return set().union(*(c.lhs.free_symbols | sp.sympify(c.rhs).free_symbols for c in st.conds))


def prove(geo: Geometry, low: Lowered) -> BoxPath:
    """The proof over the box for one lowered kernel, and its box path where proven."""
    k = low.kernel
    space = _p_workspace(low)
    if space is None:
        why = "its checks read inputs in a box other than p's alone (x, the wrist's angles, a pose)"
        return BoxPath(k.name, "not applicable", why)
    if any(isinstance(st, Flag) for st in low.statements):
        return BoxPath(k.name, "not applicable", "it writes its outputs on a flagged status")
    p_arg = next((a for a in k.inputs if a.name == "p"), None)
    if p_arg is None:
        return BoxPath(k.name, "not applicable", "its box test reads a p it computes, not an input")
    p_syms = set(p_arg.symbols)
    # what reads only p: p itself and the assignments over it (the tolerance is a constant)
    of_p = set(p_syms) | {SINGULAR_TOL2}
    lets: dict[Any, Let] = {}
    for st in low.statements:
        if isinstance(st, Let):
            lets[st.sym] = st
            if st.expr.free_symbols <= of_p:
                of_p.add(st.sym)
    if not _reads(space) <= of_p:
        return BoxPath(k.name, "not applicable", "its box test reads more than the input p")
    checks = [st for st in low.statements if isinstance(st, Require) and _reads(st) <= of_p]
    try:
        result = _subdivide(geo, p_arg.symbols, lets, checks)
    except NoEnclosure as err:
        return BoxPath(k.name, "undecided", str(err))
    verdict, reason, boxes, bounds = result
    if verdict == "proven":
        reason = "every check of p holds in the box (" + "; ".join(dict.fromkeys(st.why for st in checks)) + ")"
    path = BoxPath(k.name, verdict, reason, boxes, lower_bounds=bounds)
    if verdict == "proven":
        path.uses_tolerance = any(SINGULAR_TOL2 in _closure(_reads(c), lets) for c in checks)
        _split(path, low, space, set(map(id, checks)), lets)
    return path


def _closure(syms: set[Any], lets: dict[Any, Let]) -> set[Any]:
    out, todo = set(), list(syms)
    while todo:
        s = todo.pop()
        if s in out:
            continue
        out.add(s)
        if s in lets:
            todo.extend(lets[s].expr.free_symbols)
    return out


def _split(path: BoxPath, low: Lowered, space: Workspace, dropped: set[int], lets: dict[Any, Let]) -> None:
    """The box path: the assignments the box test reads, the test, then the rest in order."""
    gate_reads = _closure(_reads(space), lets)
    path.gate = space.conds
    path.prelude = [st for st in low.statements if isinstance(st, Let) and st.sym in gate_reads]
    path.statements = [
        st
        for st in low.statements
        if not isinstance(st, Workspace)
        and id(st) not in dropped
        and not (isinstance(st, Let) and st.sym in gate_reads)
    ]
    path.stores = list(low.stores)


def _subdivide(geo: Geometry, p_syms: Any, lets: dict[Any, Let], checks: list[Require]) -> Any:
    conds = [c for st in checks for c in st.conds]
    needed = _closure(set().union(*(_reads(st) for st in checks)) if checks else set(), lets)
    prelude = _prelude(p_syms)

    def direct_ops(sym: Any, expr: Any) -> int | None:
        form = prelude.get(sym.name)
        return (
            form[1] if form is not None and str(expr) == str(form[0]) else None
        )  # by name: the symbols carry assumptions

    program = [(s, compile_enclosure(lt.expr), direct_ops(s, lt.expr)) for s, lt in lets.items() if s in needed]
    tests = [(c, compile_enclosure(c.lhs), compile_enclosure(c.rhs)) for c in conds]
    # a selection's enclosure is both branches' hull, even at a point: no refutation through one
    refutable = not any(lets[s].expr.has(sp.Piecewise) for s in needed if s in lets)
    dom = domain(geo)
    widths = dom[:, 1] - dom[:, 0]
    axes = [np.linspace(dom[i, 0], dom[i, 1], GRID[i] + 1) for i in range(3)]
    grid = np.array(np.meshgrid(*[np.arange(g) for g in GRID], indexing="ij")).reshape(3, -1).T
    lo = np.stack([axes[i][grid[:, i]] for i in range(3)], axis=1)
    hi = np.stack([axes[i][grid[:, i] + 1] for i in range(3)], axis=1)
    evaluated = 0
    bounds = {_label(c): math.inf for c in conds if c.op != "finite"}
    open_checks: list[Cond] = []
    why = {c: st.why for st in checks for c in st.conds}
    while len(lo):
        evaluated += len(lo)
        decided = _decide(program, tests, p_syms, lo, hi, bounds, open_checks)
        if refutable and not decided.all():
            points = np.concatenate([(lo[~decided] + hi[~decided]) / 2, lo[~decided], hi[~decided]])
            failed = _fails_at(program, tests, p_syms, points)
            if failed is not None:
                c, point = failed
                where = f"r, tan alpha, tan beta = {point}"
                return "refuted", f"{_label(c)} fails in the box (at {where})", evaluated, {}
        lo, hi = lo[~decided], hi[~decided]
        if evaluated + 2 * len(lo) > MAX_BOXES:
            left = "; ".join(dict.fromkeys(why[c] for c in open_checks))
            return "undecided", f"not decided within {evaluated} sub-boxes ({len(lo)} left): {left}", evaluated, {}
        axis = np.argmax((hi - lo) / widths, axis=1)
        split = (lo[np.arange(len(lo)), axis] + hi[np.arange(len(lo)), axis]) / 2
        lo2, hi1 = lo.copy(), hi.copy()
        hi1[np.arange(len(lo)), axis] = split
        lo2[np.arange(len(lo)), axis] = split
        lo, hi = np.concatenate([lo, lo2]), np.concatenate([hi1, hi])
    return "proven", "", evaluated, bounds


def _prelude(p_syms: Any) -> dict[str, tuple[Any, int]]:
    """from_p's assignments, as the kernel computes them, and the roundings each carries (relative
    to its value: every term is nonnegative, so no cancellation)."""
    x, y, z = p_syms
    rho2, r2, rho, r = (sp.Symbol(n, real=True) for n in ("rho2", "r2", "rho", "r"))
    return {
        "rho2": (x**2 + z**2, 3),
        "r2": (rho2 + y**2, 5),
        "rho": (sp.sqrt(rho2), 4),
        "r": (sp.sqrt(r2), 5),
        "irho": (1 / rho, 5),
        "ir": (1 / r, 6),
    }


def _direct(ruv: list[Interval]) -> dict[str, Interval]:
    """Enclosures of rho^2, r^2, rho, r, 1/rho, 1/r straight from (r, u, v): r^2 = r r and rho =
    r / sqrt(1 + v^2) (the same quantities through x, y, z lose that they belong together)."""
    r, _, v = ruv
    n = len(r[0])
    rho = _mul([r, _reciprocal(_sqrt(_add([_const(1.0, n), _power(v, 2)])))])
    return {
        "rho2": _power(rho, 2),
        "r2": _power(r, 2),
        "rho": rho,
        "r": r,
        "irho": _reciprocal(rho),
        "ir": _reciprocal(r),
    }


def _env(program: Any, p_syms: Any, p: list[Interval], n: int, ruv: list[Interval] | None = None) -> Env:
    """Every assignment's enclosure; from_p's prelude also straight from (r, u, v), intersected."""
    env: Env = dict(zip(p_syms, p))
    direct = _direct(ruv) if ruv is not None else {}
    with np.errstate(all="ignore"):  # inf - inf, 0 * inf: NaN, an undecided enclosure
        for sym, f, ops in program:
            lo, hi = f(env, n)
            if ops is not None and direct:
                d_lo, d_hi = direct[sym.name]
                d_lo, d_hi = _widen(d_lo, d_hi, _mag((d_lo, d_hi)), _gamma(ops), ops)
                lo, hi = np.maximum(lo, d_lo), np.minimum(hi, d_hi)
            env[sym] = (lo, hi)
    return env


def _decide(
    program: Any,
    tests: Any,
    p_syms: Any,
    lo: np.ndarray,
    hi: np.ndarray,
    bounds: dict[str, float],
    open_checks: list[Cond],
) -> np.ndarray:
    n = len(lo)
    ruv = [(lo[:, i], hi[:, i]) for i in range(3)]
    env = _env(program, p_syms, _p_of(lo, hi), n, ruv)
    ok = np.ones(n, dtype=bool)
    open_checks.clear()
    for c, lhs, rhs in tests:
        with np.errstate(all="ignore"):
            held, margin = _holds(c, lhs(env, n), rhs(env, n))
        ok &= held
        if not held.all():
            open_checks.append(c)
        if held.any() and c.op != "finite":
            bounds[_label(c)] = min(bounds[_label(c)], float(margin[held].min()))
    return ok


def _holds(c: Cond, a: Interval, b: Interval) -> tuple[np.ndarray, np.ndarray]:
    """Where the enclosures decide ``c`` true, and its margin there (a comparison: the least
    lhs - rhs, or rhs - lhs; finite: the largest magnitude, as a negative margin)."""
    if c.op == "finite":
        held = (a[0] > -FINITE_BOUND) & (a[1] < FINITE_BOUND)
        return held, -_mag(a)
    if c.op in (">", ">="):
        gap = a[0] - b[1]
    elif c.op in ("<", "<="):
        gap = b[0] - a[1]
    else:
        raise NoEnclosure(f"no proof for the comparison {c.op}")
    return gap > 0, gap


def _fails_at(program: Any, tests: Any, p_syms: Any, mid: np.ndarray) -> Any:
    """A check that fails at one of these points of (r, u, v), evaluated in plain double."""
    _ROUNDING[0] = 0.0
    try:
        return _first_failure(program, tests, p_syms, mid)
    finally:
        _ROUNDING[0] = 1.0


def _first_failure(program: Any, tests: Any, p_syms: Any, mid: np.ndarray) -> Any:
    n = len(mid)
    r, u, v = mid[:, 0], mid[:, 1], mid[:, 2]
    rho = r / np.sqrt(1 + v * v)
    z = rho / np.sqrt(1 + u * u)
    env = _env(program, p_syms, [(u * z, u * z), (v * rho, v * rho), (z, z)], n)
    for c, lhs, rhs in tests:
        with np.errstate(all="ignore"):
            a, b = lhs(env, n)[0], rhs(env, n)[0]  # points: lo == hi
            if c.op == "finite":
                bad = ~np.isfinite(a)
            elif c.op == ">":
                bad = ~(a > b)
            elif c.op == ">=":
                bad = ~(a >= b)
            elif c.op == "<":
                bad = ~(a < b)
            else:
                bad = ~(a <= b)
        if bad.any():
            i = int(np.argmax(bad))
            return c, ", ".join(f"{x:.6g}" for x in mid[i])
    return None


def _label(c: Cond) -> str:
    if c.op == "finite":
        return f"finite({c.lhs})"
    return f"{c.lhs} {c.op} {c.rhs}"


def prove_all(geo: Geometry, lowered: list[Lowered]) -> None:
    """Attach each kernel's proof and box path to its lowered program (``low.box``)."""
    for low in lowered:
        low.box = prove(geo, low)
