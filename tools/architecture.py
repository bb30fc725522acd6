"""The package's stages and the dependencies allowed between them: the one table that
tests/test_architecture.py holds the code to and docs/architecture.md is drawn from.

A unit is a module at derive/'s top or a subpackage (all its modules).  ``python tools/architecture.py``
prints the page's table; ``--write`` puts it into docs/architecture.md between its markers.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "architecture.md"
BEGIN, END = "<!-- dependency table: begin (tools/architecture.py --write) -->", "<!-- dependency table: end -->"

# (unit, what it is, the units it may import), bottom of the pipeline first.  "derive" is the
# package's __init__ (the version string).
UNITS: list[tuple[str, str, set[str]]] = [
    ("derive", "the package: its version", set()),
    ("conventions", "statuses, exit statuses and the error type, tolerances, the ranges of every input", set()),
    (
        "inertial",
        "the geometry file's [dynamics] section: the bodies' inertial data, gravity, friction",
        {"conventions"},
    ),
    ("geometry", "the geometry file, validated, and its plain-number API", {"conventions", "inertial"}),
    ("output", "where every command writes, and nothing else", {"conventions"}),
    ("model", "the SymPy derivation of the parallel structure and its zero test", {"geometry"}),
    (
        "machine",
        "the wrist and tool: model, closed-form inverse kinematics, references",
        {"conventions", "geometry", "model"},
    ),
    (
        "dynamics",
        "the SymPy derivation of the whole machine's dynamics and its second formulation",
        {"conventions", "geometry", "machine", "model"},
    ),
    (
        "kernels",
        "the kernels' IR, their builders, references and the registry",
        {"conventions", "dynamics", "geometry", "machine", "model"},
    ),
    ("lowering", "one CSE per kernel, temporaries placed, operations counted", {"conventions", "kernels"}),
    ("autodiff", "the kernels as differentiable CasADi functions", {"kernels", "lowering", "model"}),
    ("paper", "the printed equations, their check against the model, Table I", {"model"}),
    (
        "envelope",
        "the machine's joint ranges, home pose and axis box for a controller, from its kernels; "
        "the proof of the checks that pass in the workspace box",
        {"conventions", "geometry", "kernels", "lowering"},
    ),
    (
        "backends",
        "one printer and template folder per output (c, python, casadi, report, linuxcnc)",
        {
            "autodiff",
            "conventions",
            "derive",
            "envelope",
            "geometry",
            "kernels",
            "lowering",
            "model",
            "output",
            "paper",
        },
    ),
    (
        "pipeline",
        "every stage for one geometry, and the manifest",
        {"backends", "derive", "envelope", "geometry", "kernels", "lowering", "model", "output", "paper", "runtime"},
    ),
    ("runtime", "builds and loads generated C and Python", {"backends", "conventions"}),
    (
        "headless",
        "LinuxCNC run headless in a private world (its own namespaces, /tmp and module folder)",
        {"conventions", "envelope", "studies"},
    ),
    (
        "verification",
        "every generated function against the model in mpmath",
        {
            "autodiff",
            "backends",
            "conventions",
            "dynamics",
            "geometry",
            "kernels",
            "machine",
            "model",
            "paper",
            "runtime",
        },
    ),
    (
        "studies",
        "manipulability, figures, simulation, tool paths, every-solution direct kinematics",
        {"conventions", "envelope", "geometry", "kernels", "model", "output", "paper", "runtime"},
    ),
    ("optimize", "the design optimisation by IPOPT", {"autodiff", "geometry"}),
    (
        "calibration",
        "identification of a built machine from measured poses",
        {"autodiff", "conventions", "geometry", "model", "output"},
    ),
    (
        "bench",
        "make bench: our kernels against every rival formulation",
        {
            "autodiff",
            "backends",
            "conventions",
            "geometry",
            "kernels",
            "lowering",
            "machine",
            "model",
            "output",
            "runtime",
            "verification",
        },
    ),
    (
        "commands",
        "the command line: one module per command",
        {
            "backends",
            "calibration",
            "conventions",
            "envelope",
            "geometry",
            "headless",
            "optimize",
            "output",
            "paper",
            "pipeline",
            "runtime",
            "studies",
            "verification",
        },
    ),
    ("__main__", "python -m derive", {"commands"}),
]
ALLOWED = {name: deps for name, _, deps in UNITS}


def unit_of(module: str) -> str:
    """The unit of a dotted module name of the package (derive.x.y -> x; derive -> derive)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "derive"


def table() -> str:
    """The page's table: each unit, what it is, what it may import."""
    rows = ["| unit | what | may import |", "| --- | --- | --- |"]
    for name, what, deps in UNITS:
        shown = (
            f"`{name}`"
            if name in ("derive", "__main__")
            else f"`{name}/`"
            if (ROOT / "derive" / name).is_dir()
            else f"`{name}.py`"
        )
        rows.append(f"| {shown} | {what} | {', '.join(sorted(deps)) or '-'} |")
    return "\n".join(rows) + "\n"


def page_with_table(text: str) -> str:
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{table()}{END}{tail}"


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        PAGE.write_text(page_with_table(PAGE.read_text()))
    else:
        sys.stdout.write(table())
