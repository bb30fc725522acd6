"""The benchmark's page: results.json rendered by templates/bench/benchmarks.md.j2.

The same rendering gives build/bench/results.md and docs/benchmarks.md (from docs/benchmarks.json,
the results file of the run that wrote it); every number on the page comes from that file.
"""
from __future__ import annotations

import json

from . import harness
from . import pipeline_access as pa

PAGE_HEADER = "<!-- Written by `make bench` (python -m derive.bench) from {source}; do not edit by hand. -->"
DOCS_SOURCE, BUILD_SOURCE = "docs/benchmarks.json", "results.json"

# The table's columns: a function's variant goes in the first column whose keys name it.
COLUMNS = (
    ("ours", "ours", ("ours",)),
    ("ours_nochecks", "ours, no checks", ("ours_nochecks",)),
    ("casadi", "CasADi, model", ("casadi",)),
    ("casadi_ir", "CasADi, our IR", ("casadi_ir",)),
    ("casadi_ad", "CasADi AD (solve)", ("casadi_ad", "casadi_ad_solve")),
    ("casadi_ad_adj", "CasADi AD (adjugate)", ("casadi_ad_adj",)),
    ("symforce", "SymForce (inv)", ("symforce", "symforce_inv")),
    ("symforce_adj", "SymForce (adjugate)", ("symforce_adj",)),
    ("sympy", "SymPy, model", ("sympy",)),
)
TITLES = {
    "ours": "ours", "ours_nochecks": "ours, no checks", "casadi": "CasADi, model", "casadi_ir": "CasADi, our IR",
    "casadi_ad": "CasADi AD", "casadi_ad_solve": "CasADi AD, solve", "casadi_ad_adj": "CasADi AD, adjugate",
    "symforce": "SymForce", "symforce_inv": "SymForce, inv", "symforce_adj": "SymForce, adjugate",
    "sympy": "SymPy cse+ccode, model", "empty": "empty (ours)", "empty_casadi": "empty (CasADi)",
}


def is_ours_page(data: bytes) -> bool:
    return data.startswith(b"<!-- Written by `make bench`")


def is_ours_json(data: bytes) -> bool:
    try:
        return json.loads(data).get("made_by") == pa.MARKER
    except (ValueError, AttributeError):
        return False


def docs_json(results: dict) -> str:
    return json.dumps(results, indent=1) + "\n"


def _cell(fn_timing: dict, keys: tuple, fmt: str = "{ns:.1f}") -> str:
    for k in keys:
        if k in fn_timing["ns"]:
            return fmt.format(ns=fn_timing["ns"][k], ratio=fn_timing["ratio"][k])
    return ""


def render(results: dict, where: str) -> str:
    """The page (``where``: "docs" for docs/benchmarks.md, "build" for results.md)."""
    env = harness.environment()
    env.tests["startingwith"] = lambda s, prefix: str(s).startswith(prefix)
    env.filters["f1"] = lambda x: f"{x:.1f}"
    env.filters["f2"] = lambda x: f"{x:.2f}"
    env.filters["f3"] = lambda x: f"{x:.3f}"
    env.filters["e1"] = lambda x: f"{x:.1e}"
    env.filters["ms"] = lambda x: f"{x * 1e3:.0f}"
    env.filters["title"] = lambda k: TITLES.get(k, k)
    env.filters["met"] = lambda ok: "met" if ok else "**MISSED**"
    header = PAGE_HEADER.format(source=DOCS_SOURCE if where == "docs" else BUILD_SOURCE)
    return env.get_template("benchmarks.md.j2").render(
        r=results, header=header, columns=COLUMNS, cell=_cell, rivals_of=_rivals_of)


def _rivals_of(fn_timing: dict) -> list:
    return [k for k in fn_timing["ns"] if k not in ("ours", "ours_nochecks", "empty", "empty_casadi")]
