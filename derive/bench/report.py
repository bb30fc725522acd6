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

TITLES = {
    "ours": "ours",
    "ours_nochecks": "ours, no checks",
    "casadi": "CasADi, model",
    "casadi_ir": "CasADi, our IR",
    "sympy": "SymPy cse+ccode, model",
    "empty": "empty (ours)",
    "empty_casadi": "empty (CasADi)",
    "sympy_pl": "SymPy cse+ccode, trig-free, p . R b_i = 0",
    "casadi_lag": "CasADi AD, Lagrange's equations, R expanded",
    "casadi_lag_sc": "CasADi AD, Lagrange's equations, R from sin/cos",
    "symforce_lag": "SymForce, Lagrange's equations, R expanded",
    "symforce_lag_sc": "SymForce, Lagrange's equations, R from sin/cos",
}
WAYS = {"solve": "J by solve", "inv": "J by inv()", "adj": "J by adjugate"}
TOOLS = (("casadi_ad", "CasADi AD"), ("symforce", "SymForce"), ("wrenfold", "wrenfold"))
PLANE = "p . R b_i = 0"


def title(key: str) -> str:
    """A variant's name on the page: casadi_ad_sc_adj -> CasADi AD, R from sin/cos, J by adjugate;
    ``_pl``: q(p) by the plane identity."""
    if key in TITLES:
        return TITLES[key]
    if key == "symforce_ir":
        return "SymForce, our IR (selections as symforce.logic blends)"
    if key == "symforce_rot3":
        return "SymForce, product of exponentials, sf.Rot3.from_angle_axis"
    prefix, tool = next((p, t) for p, t in TOOLS if key == p or key.startswith(p + "_"))
    rest = key[len(prefix) :].split("_")[1:]
    if rest[:1] == ["poe"]:
        tool = ("CasADi" if tool == "CasADi AD" else tool) + ", product of exponentials"
        rest = rest[1:]
    words = [tool, "R from sin/cos" if rest[:1] == ["sc"] else "R expanded"]
    rest = rest[1:] if rest[:1] == ["sc"] else rest
    if rest[:1] == ["pl"]:
        words.append(PLANE)
        rest = rest[1:]
    if rest:
        words.append(WAYS[rest[0]])
    return ", ".join(words)


def is_ours_page(data: bytes) -> bool:
    return data.startswith(b"<!-- Written by `make bench`")


def is_ours_json(data: bytes) -> bool:
    try:
        return json.loads(data).get("made_by") == pa.MARKER
    except (ValueError, AttributeError):
        return False


def docs_json(results: dict) -> str:
    return json.dumps(results, indent=1) + "\n"


def render(results: dict, where: str) -> str:
    """The page (``where``: "docs" for docs/benchmarks.md, "build" for results.md)."""
    env = harness.environment()
    env.tests["startingwith"] = lambda s, prefix: str(s).startswith(prefix)
    env.filters["f1"] = lambda x: f"{x:.1f}"
    env.filters["f2"] = lambda x: f"{x:.2f}"
    env.filters["f3"] = lambda x: f"{x:.3f}"
    env.filters["e1"] = lambda x: f"{x:.1e}"
    env.filters["ms"] = lambda x: f"{x * 1e3:.0f}"
    env.filters["title"] = title
    env.filters["met"] = lambda ok: "met" if ok else "**MISSED**"
    header = PAGE_HEADER.format(source=DOCS_SOURCE if where == "docs" else BUILD_SOURCE)
    machine = results.get("whole_machine", {})
    return env.get_template("benchmarks.md.j2").render(
        r=results,
        header=header,
        has_wrenfold=any(k.startswith("wrenfold") for k in _keys(results)),
        has_plane=any(is_plane(k) for k in _keys(results)),
        machine_has_plane=any(is_plane(k) for k in _keys(machine)),
        options=options_kept(results),
        machine_has_wrenfold=any(k.startswith("wrenfold") for k in _keys(machine)),
        machine_options=options_kept(machine),
    )


def is_plane(key: str) -> bool:
    """A variant whose q(p) is by the plane identity."""
    return "pl" in key.split("_")


def _keys(results: dict) -> set:
    return {v["key"] for vs in results.get("variants", {}).values() for v in vs}


def options_kept(results: dict) -> list:
    """[(wrenfold's options, "`fn` (variant; variant), ...")] of a run's rivals, grouped by the options kept."""
    groups = {}
    for name, o in results.get("rival_options", {}).items():
        key, fn = name.split("/")
        passes = o["factorization_passes"]
        label = (
            f"{passes} factorisation pass{'' if passes == 1 else 'es'}, "
            + ("binary" if o["binarize_operations"] else "n-ary")
            + " operations"
        )
        groups.setdefault(label, {}).setdefault(fn, []).append(title(key).split(", ", 1)[1])
    return [
        (label, ", ".join(f"`{fn}` ({'; '.join(ts)})" for fn, ts in fns.items()))
        for label, fns in sorted(groups.items())
    ]
