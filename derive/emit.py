"""From kernels to files: common-subexpression elimination, printing, templates, output folder.

Each kernel body (its assignments and outputs) goes through SymPy's CSE once; each temporary
is placed between the checks where it is first read, and assignments nobody reads are dropped.  The lowered program is
printed by :mod:`derive.printers` into the Jinja templates under ``templates/``.  The output
folder is written elsewhere and swapped in whole.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import jinja2
import sympy as sp

from . import __version__, dk_newton
from .kernels import INVALID, STATUSES, Kernel, Let, Require, Workspace, finite
from .printers import CPrinter, PythonPrinter, count_ops

ROOT = Path(__file__).resolve().parent.parent
TEMPLATES = ROOT / "templates"
C_OPS = ("add", "mul", "div", "sqrt", "sin", "cos", "atan2")


@dataclass
class Lowered:
    """A kernel after CSE: statements in order, then stores (arg name, index, expr)."""

    kernel: Kernel
    statements: list
    stores: list

    @property
    def ops(self) -> Counter:
        total = Counter()
        for st in self.statements:
            if isinstance(st, Let):
                total += count_ops(st.expr)
            elif isinstance(st, (Require, Workspace)):
                for c in st.conds:
                    total += count_ops(c.lhs) + count_ops(c.rhs)
        for _, _, e in self.stores:
            total += count_ops(e)
        return total


def lower(k: Kernel) -> Lowered:
    """One CSE over the whole kernel (assignments and outputs), then each new temporary is
    placed in the run of assignments, between two checks, where it is first read: what the
    runs share is computed once, and an early return still skips what only later runs need."""
    fresh = sp.numbered_symbols("t", real=True)
    lets = [st for st in k.body if isinstance(st, Let)]
    finals = [e for arg in k.outputs for e in arg.symbols]
    run_of, run = [], 0                       # run index of each Let; checks separate the runs
    for st in k.body:
        if isinstance(st, Let):
            run_of.append(run)
        else:
            run += 1
    last = run
    exprs = [_numeric_constants(lt.expr) for lt in lets] + [_numeric_constants(e) for e in finals]
    reps, reduced = sp.cse(exprs, symbols=fresh, order="canonical")
    temps = {sym for sym, _ in reps}
    first = {}

    def read_in(expr, where):
        for s in expr.free_symbols & temps:
            first[s] = min(first.get(s, where), where)

    for e, where in zip(reduced, run_of + [last] * len(finals)):
        read_in(e, where)
    for sym, e in reversed(reps):             # a temporary is read only by later ones
        if sym in first:
            read_in(e, first[sym])
    runs = [[] for _ in range(last + 1)]
    for sym, e in reps:
        if sym in first:
            runs[first[sym]].append((sym, e))
    for lt, e, where in zip(lets, reduced, run_of):
        runs[where].append((lt.sym, e))
    out, run = [], 0
    for st in k.body:
        if not isinstance(st, Let):
            out.extend(_in_dependency_order(runs[run]))
            out.append(st)
            run += 1
    out.extend(_in_dependency_order(runs[last]))
    outs = _require_finite_outputs(k, reduced[len(lets):], out)
    stores, i = [], 0
    for arg in k.outputs:
        for j in range(arg.size):
            stores.append((arg.name, j, outs[i]))
            i += 1
    return Lowered(k, _drop_unused(out, stores), stores)


def _require_finite_outputs(k: Kernel, reduced, out) -> list:
    """Name every computed output and end the call with INVALID_INPUT, outputs untouched, unless
    all are finite: finite inputs far outside any machine (a gain of 1e300, p of 1e-160 mm) can
    overflow, and a caller must never receive inf or NaN with OK or OUTSIDE_WORKSPACE."""
    named, checked = [], []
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
        out.append(Require(tuple(finite(*checked)), INVALID,
                           "the inputs are finite but so large (or small) that a result overflows"))
    return named


def _numeric_constants(expr):
    """Evaluate constant subexpressions such as sqrt(3) once, at generation time."""
    return sp.sympify(expr).replace(
        lambda e: e.is_number and not e.is_Rational and not e.is_Float, lambda e: e.evalf(20))


def _in_dependency_order(pairs):
    """Order assignments so that each comes after those it reads, otherwise keeping order."""
    defined = {s for s, _ in pairs}
    done, ordered, pending = set(), [], list(pairs)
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


def _drop_unused(statements, stores):
    needed = set()
    for _, _, e in stores:
        needed |= e.free_symbols
    kept = []
    for st in reversed(statements):
        if isinstance(st, Let):
            if st.sym not in needed:
                continue
            needed |= st.expr.free_symbols
        else:
            for c in st.conds:
                needed |= c.lhs.free_symbols | sp.sympify(c.rhs).free_symbols
        kept.append(st)
    return kept[::-1]


# --- rendering ----------------------------------------------------------------------------

def environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATES)),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


def _cond_text(c, pr, finite_fn: str) -> str:
    if c.op == "finite":
        return f"{finite_fn}({pr.doprint(c.lhs)})"
    operand = getattr(pr, "operand", pr.doprint)      # C: an operation in parentheses
    return f"{operand(c.lhs)} {c.op} {operand(c.rhs)}"


def _conds_text(conds, pr, finite_fn: str) -> list[str]:
    """The conditions of one check; several finiteness tests become one where the printer can
    (``all_finite``), at the place of the first."""
    finite = [c.lhs for c in conds if c.op == "finite"]
    group = getattr(pr, "all_finite", None)
    if group is None or len(finite) < 2:
        return [_cond_text(c, pr, finite_fn) for c in conds]
    parts, placed = [], False
    for c in conds:
        if c.op != "finite":
            parts.append(_cond_text(c, pr, finite_fn))
        elif not placed:
            parts.append(group(finite))
            placed = True
    return parts


def _view(low: Lowered, pr, finite_fn: str, joiner: str, wrap: str):
    """What a template needs of one lowered kernel, printed for one backend.  ``wrap`` puts each
    condition of a check in parentheses: "always" (numpy's & binds tighter than comparisons) or
    "joined" (C, where only conditions joined by && need them, for MISRA C rule 12.1)."""
    stmts = []
    for st in low.statements:
        if isinstance(st, Let):
            stmts.append({"kind": "let", "name": st.sym.name, "expr": pr.doprint(st.expr)})
        else:
            parts = _conds_text(st.conds, pr, finite_fn)
            if wrap == "always" or (wrap == "joined" and len(parts) > 1):
                parts = [f"({p})" for p in parts]
            stmts.append({
                "kind": "require" if isinstance(st, Require) else "workspace",
                "cond": joiner.join(parts),
                "status": getattr(st, "status", ""),
                "why": getattr(st, "why", ""),
            })
    k = low.kernel
    used = set()
    for st in low.statements:
        used |= {x.name for x in (st.expr.free_symbols if isinstance(st, Let) else
                                  set().union(*(c.lhs.free_symbols | sp.sympify(c.rhs).free_symbols for c in st.conds)))}
    for _, _, e in low.stores:
        used |= {x.name for x in e.free_symbols}
    shaped = {a.name: bool(a.shape) for a in k.outputs}
    stores = [{"arg": a, "index": j, "array": shaped[a], "expr": pr.doprint(e)} for a, j, e in low.stores]
    return {
        "name": k.name, "summary": k.summary, "equation": k.equation,
        "inputs": k.inputs, "outputs": k.outputs, "statements": stmts, "stores": stores, "used": used,
        "ops": {op: low.ops.get(op, 0) for op in C_OPS},
    }


def banner_context(geo) -> dict:
    """What every template's banner and header needs."""
    return {
        "name": geo.name, "NAME": geo.name.upper(), "version": __version__, "geometry": geo,
        "geometry_hash": geo.sha256, "geometry_file": Path(geo.source).name if geo.source else "(inline)",
        "statuses": STATUSES, "ops_columns": C_OPS,
        "geometry_py": repr(geo.canonical()),
        "dk": dk_newton.template_context(geo, geo.name.upper()),
    }


def ops_table(lowered: list[Lowered]) -> list[dict]:
    return [{"name": lw.kernel.name, "ops": {op: lw.ops.get(op, 0) for op in C_OPS}} for lw in lowered]


def render(geo, lowered: list[Lowered], report_md: str, binary: dict[str, bytes] | None = None) -> dict[str, str | bytes]:
    """All generated files as {relative path: text}, plus the ``binary`` ones as bytes."""
    env = environment()
    name = geo.name
    cpr = CPrinter(name)
    common = banner_context(geo)
    c_views = [_view(low, cpr, "isfinite", " && ", "joined") for low in lowered]
    py_views = [_view(low, PythonPrinter(), "np.isfinite", " & ", "always") for low in lowered]
    files = {
        f"c/{name}.h": env.get_template("c/header.h.j2").render(kernels=c_views, **common),
        f"c/{name}.c": env.get_template("c/source.c.j2").render(kernels=c_views, **common),
        "c/CMakeLists.txt": env.get_template("c/CMakeLists.txt.j2").render(kernels=c_views, **common),
        f"python/{name}.py": env.get_template("python/module.py.j2").render(kernels=py_views, **common),
        "REPORT.md": report_md,
        **(binary or {}),
    }
    manifest = {
        "generator": f"derive {__version__}",
        "geometry": {"name": name, "sha256": geo.sha256, "file": common["geometry_file"]},
        "functions": {v["name"]: v["ops"] for v in c_views},
        "files": {p: hashlib.sha256(as_bytes(t)).hexdigest() for p, t in sorted(files.items())},
    }
    files["manifest.json"] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
    return files


def as_bytes(content: str | bytes) -> bytes:
    """A generated file's bytes on disk (text is UTF-8 with LF line ends)."""
    return content if isinstance(content, bytes) else content.encode("utf-8")


def write_tree(files: dict[str, str | bytes], out: Path, keep: tuple = ()) -> None:
    """Write ``files`` to a fresh folder beside ``out`` and swap it in; on failure, leave ``out``.
    The subfolders named in ``keep`` (owned by another command) are carried over from ``out``."""
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=out.parent))
    old = None
    try:
        for rel, text in files.items():
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(as_bytes(text))
        for sub in keep:
            if (out / sub).is_dir() and not (tmp / sub).exists():
                shutil.copytree(out / sub, tmp / sub)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.rmdir(old)
            os.rename(out, old)
        os.rename(tmp, out)
    except BaseException:
        if old is not None and old.exists() and not out.exists():
            os.rename(old, out)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def read_tree(folder: Path, skip: tuple = ()) -> dict[str, bytes]:
    """Every file under ``folder`` by relative path, except in the top-level subfolders ``skip``."""
    folder = Path(folder)
    if not folder.is_dir():
        return {}
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if p.is_file() and "__pycache__" not in p.parts and rel.parts[0] not in skip:
            out[rel.as_posix()] = p.read_bytes()
    return out
