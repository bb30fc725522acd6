"""Lowering a kernel for the backends: one common-subexpression elimination over the whole
kernel, each temporary placed between the checks where it is first read, unread assignments
dropped, every output named and tested finite before it is stored, and the finiteness tests of
inputs that test finds taken off the common path (:func:`defer_finiteness`).

The result (:class:`Lowered`) is what every backend prints; its operation counts are those of
the banners, the manifest and the op budget.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import sympy as sp

from .conventions.status import Status
from .kernels import Flag, Kernel, Let, Require, Workspace, finite
from .kernels.ir import Statement, printed_conditions
from .kernels.ops import Ops, count_ops

# the operations every banner and the manifest count, in their column order
OPS_COLUMNS = ("add", "mul", "div", "sqrt", "sin", "cos", "atan2")

Store = tuple[str, int, Any]  # (output name, index, expression)
Pairs = list[tuple[sp.Symbol, Any]]  # assignments (symbol, expression)


@dataclass
class Lowered:
    """A kernel after CSE: statements in order, then stores (arg name, index, expr)."""

    kernel: Kernel
    statements: list[Statement]
    stores: list[Store]
    box: Any = None  # the box path's proof (derive.envelope.box_proof.BoxPath), attached by the pipeline

    @property
    def ops(self) -> Ops:
        total: Ops = Counter()
        for st in self.statements:
            if isinstance(st, Let):
                total += count_ops(st.expr)
            elif isinstance(st, (Require, Workspace, Flag)):
                for c in printed_conditions(st):
                    total += count_ops(c.lhs) + count_ops(c.rhs)
        for _, _, e in self.stores:
            total += count_ops(e)
        return total

    def op_counts(self) -> dict[str, int]:
        """The counts in the column order of :data:`OPS_COLUMNS`."""
        ops = self.ops
        return {op: ops.get(op, 0) for op in OPS_COLUMNS}


def lower(k: Kernel) -> Lowered:
    """One CSE over the whole kernel (assignments and outputs), then each new temporary is
    placed in the run of assignments, between two checks, where it is first read: what the
    runs share is computed once, and an early return still skips what only later runs need."""
    lets = [st for st in k.body if isinstance(st, Let)]
    finals = [e for arg in k.outputs for e in arg.symbols]
    run_of = _runs_of_lets(k)
    last = len(k.body) - len(lets)  # the run after the last check
    exprs = [_numeric_constants(lt.expr) for lt in lets] + [_numeric_constants(e) for e in finals]
    fresh = sp.numbered_symbols("t", real=True)
    reps, reduced = _inline_conditions(*sp.cse(exprs, symbols=fresh, order="canonical"))
    first = _first_reads(reps, reduced, run_of + [last] * len(finals))
    runs: list[list[tuple[sp.Symbol, Any]]] = [[] for _ in range(last + 1)]
    for sym, e in reps:
        if sym in first:
            runs[first[sym]].append((sym, e))
    for lt, e, where in zip(lets, reduced, run_of):
        runs[where].append((lt.sym, e))
    out: list[Statement] = []
    run = 0
    for st in k.body:
        if not isinstance(st, Let):
            out.extend(_in_dependency_order(runs[run]))
            out.append(st)
            run += 1
    out.extend(_in_dependency_order(runs[last]))
    outs = iter(_require_finite_outputs(k, reduced[len(lets) :], out))
    stores = [(arg.name, j, next(outs)) for arg in k.outputs for j in range(arg.size)]
    return Lowered(k, _drop_unused(implied_outputs(defer_finiteness(k, out)), stores), stores)


def _runs_of_lets(k: Kernel) -> list[int]:
    """The run index of each Let: the checks (every other statement) separate the runs."""
    run_of, run = [], 0
    for st in k.body:
        if isinstance(st, Let):
            run_of.append(run)
        else:
            run += 1
    return run_of


def _first_reads(reps: Pairs, reduced: Sequence[Any], where_read: Sequence[int]) -> dict[sp.Symbol, int]:
    """{temporary: the first run that reads it}, directly or through a later temporary."""
    temps = {sym for sym, _ in reps}
    first: dict[sp.Symbol, int] = {}

    def read_in(expr: Any, where: int) -> None:
        for s in expr.free_symbols & temps:
            first[s] = min(first.get(s, where), where)

    for e, where in zip(reduced, where_read):
        read_in(e, where)
    for sym, e in reversed(reps):  # a temporary is read only by later ones
        if sym in first:
            read_in(e, first[sym])
    return first


def _inline_conditions(reps: Pairs, reduced: Sequence[Any]) -> tuple[Pairs, list[Any]]:
    """CSE may name a condition that several selections share; it is put back into each (a C
    controlling expression stays Boolean, never a real temporary)."""
    subs: dict[sp.Symbol, Any] = {}
    kept: Pairs = []
    for sym, e in reps:
        e = e.xreplace(subs)
        if isinstance(e, sp.logic.boolalg.Boolean):
            subs[sym] = e
        else:
            kept.append((sym, e))
    return kept, [e.xreplace(subs) for e in reduced]


def _check_flag_order(k: Kernel) -> None:
    """The backends print a workspace test as "status = OUTSIDE_WORKSPACE": after a flag that
    would lower the status the flag set, so no workspace test may follow one."""
    flagged = False
    for st in k.body:
        flagged |= isinstance(st, Flag)
        if flagged and isinstance(st, Workspace):
            raise ValueError(f"{k.name}: a workspace test after a Flag would overwrite its status")


def _require_finite_outputs(k: Kernel, reduced: Sequence[Any], out: list[Statement]) -> list[Any]:
    """Name every computed output and end the call with INVALID_INPUT, outputs untouched, unless
    all are finite: finite inputs far outside any machine (a gain of 1e300, p of 1e-160 mm) can
    overflow, and a caller must never receive inf or NaN with OK or OUTSIDE_WORKSPACE."""
    named: list[Any] = []
    checked: list[Any] = []
    for arg in k.outputs:
        for j in range(arg.size):
            e = reduced[len(named)]
            if e.is_number:
                named.append(e)
                continue
            if not e.is_Symbol:
                sym = sp.Symbol(f"out_{arg.name}{j}", real=True)
                out.append(Let(sym, e))
                e = sym
            named.append(e)
            checked.append(e)
    if checked:
        out.append(Require(tuple(finite(*checked)), Status.INVALID_INPUT, OVERFLOW))
    return named


OVERFLOW = "the inputs are finite but so large (or small) that a result overflows"


def defer_finiteness(k: Kernel, statements: list[Statement]) -> list[Statement]:
    """Each ``deferrable`` finiteness test of inputs taken off the common path: the outputs'
    finiteness test (the last statement) finds a NaN or an infinity of those inputs, as each
    reaches a checked output through additions, subtractions, products, square roots and
    numerators alone (IEEE 754: an inf or NaN operand of +, -, * gives inf or NaN, 0 * inf
    included; only a denominator, a comparison or a selection can lose one), which is proven here
    on the lowered statements; an input no output reaches so (cldk_step_transpose's qd_dot, which
    it does not read) keeps its test in place.  A later check with another status (SINGULAR) tests
    the deferred conditions first where it fails, so INVALID_INPUT keeps its precedence: statuses
    and outputs are exactly those of the tests in place."""
    last = _outputs_test(statements)
    if last is None:
        return statements  # no outputs' test to find them: every test stays in place
    reach = _Reach(statements, [c.lhs for c in last.conds])
    kept: list[Statement] = []
    deferred: list[Require] = []
    for st in statements[:-1]:
        if isinstance(st, Require) and st.deferrable:
            found = tuple(c for c in st.conds if c.op == "finite" and reach.any_output(c.lhs))
            kept_here = tuple(c for c in st.conds if c not in found)
            if found:
                deferred.append(replace(st, conds=found))
            if kept_here:
                kept.append(replace(st, conds=kept_here, deferrable=False))
            continue
        if deferred and isinstance(st, Require) and st.status != Status.INVALID_INPUT:
            st = replace(st, first=tuple(c for d in deferred for c in d.conds), first_why=_joined(deferred))
        kept.append(st)
    if not deferred:
        return [*kept, last]
    syms = {c.lhs for d in deferred for c in d.conds}
    names = ", ".join(a.name for a in k.inputs if syms & set(a.symbols))
    return [*kept, replace(last, why=f"a NaN or inf in {names} makes an output non-finite; or {OVERFLOW}")]


def implied_outputs(statements: list[Statement]) -> list[Statement]:
    """The outputs' finiteness test without the outputs whose NaN or inf another tested output
    would carry (cldk's v, as p_next = p + dt v): by the rule of :func:`defer_finiteness`, the
    test still fails exactly when some output is not finite."""
    last = _outputs_test(statements)
    if last is None:
        return statements
    reach = _Reach(statements, [])
    kept = [c.lhs for c in last.conds]
    for o in list(kept):
        if any(other != o and reach.reaches(other, o) for other in kept):
            kept.remove(o)
    if len(kept) == len(last.conds):
        return statements
    return [*statements[:-1], replace(last, conds=tuple(finite(*kept)))]


def _outputs_test(statements: list[Statement]) -> Require | None:
    """The outputs' finiteness test, the last statement (:func:`_require_finite_outputs`), if any."""
    last = statements[-1] if statements else None
    return last if isinstance(last, Require) and OVERFLOW in last.why else None


def _joined(checks: list[Require]) -> str:
    return "; ".join(st.why for st in checks)


class _Reach:
    """Whether a non-finite value of a symbol makes an expression non-finite: through Add, Mul
    (a factor) and a positive power (a square root included), and the assignments read."""

    def __init__(self, statements: list[Statement], outputs: list[Any]):
        self.defs = {st.sym: st.expr for st in statements if isinstance(st, Let)}
        self.outputs = outputs
        self.memo: dict[tuple[Any, Any], bool] = {}

    def any_output(self, x: Any) -> bool:
        return any(self.reaches(e, x) for e in self.outputs)

    def reaches(self, e: Any, x: Any) -> bool:
        key = (e, x)
        if key not in self.memo:
            self.memo[key] = False  # an assignment never reads itself; a cycle proves nothing
            self.memo[key] = self._reaches(e, x)
        return bool(self.memo[key])

    def _reaches(self, e: Any, x: Any) -> bool:
        if e == x:
            return True
        if e.is_Symbol:
            return e in self.defs and self.reaches(self.defs[e], x)
        if e.is_Add or e.is_Mul:
            return any(self.reaches(a, x) for a in e.args)
        if e.is_Pow and e.exp.is_positive and (e.exp.is_Integer or e.exp == sp.Rational(1, 2)):
            return self.reaches(e.base, x)
        return False


def _numeric_constants(expr: Any) -> Any:
    """Evaluate constant subexpressions such as sqrt(3) once, at generation time."""
    return sp.sympify(expr).replace(
        lambda e: e.is_number and not e.is_Rational and not e.is_Float, lambda e: e.evalf(20)
    )


def _in_dependency_order(pairs: Pairs) -> list[Let]:
    """Order assignments so that each comes after those it reads, otherwise keeping order."""
    defined = {s for s, _ in pairs}
    done: set[sp.Symbol] = set()
    ordered: list[Let] = []
    pending = list(pairs)
    while pending:
        for i, (sym, expr) in enumerate(pending):
            if (expr.free_symbols & defined) <= done:
                ordered.append(Let(sym, expr))
                done.add(sym)
                del pending[i]
                break
        else:
            raise ValueError(f"cyclic assignments: {pending}")
    return ordered


def _drop_unused(statements: list[Statement], stores: list[Store]) -> list[Statement]:
    needed: set[sp.Basic] = set()
    for _, _, e in stores:
        needed |= e.free_symbols
    kept: list[Statement] = []
    for st in reversed(statements):
        if isinstance(st, Let):
            if st.sym not in needed:
                continue
            needed |= st.expr.free_symbols
        else:
            for c in printed_conditions(st):
                needed |= c.lhs.free_symbols | sp.sympify(c.rhs).free_symbols
        kept.append(st)
    return kept[::-1]
