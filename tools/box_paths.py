"""The box paths' proof (derive/envelope/box_proof.py) for every shipped geometry
(derive/geometries/) and every test geometry (tests/geometries/): which C kernels take the box
path, and why the others keep their full path.  ``python tools/box_paths.py`` prints the table;
``--write`` puts it into docs/firmware.md between its markers; a geometry's own REPORT.md and
manifest.json carry the same result with each proof's reason.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "firmware.md"
BEGIN, END = "<!-- box paths: begin (tools/box_paths.py --write) -->", "<!-- box paths: end -->"


def geometry_files() -> list[Path]:
    shipped = sorted((ROOT / "derive" / "geometries").glob("*.toml"))
    return shipped + sorted((ROOT / "tests" / "geometries").glob("*.toml"))


def proofs(path: Path) -> dict[str, tuple[str, int]]:
    """Each kernel's verdict and sub-boxes evaluated, as the pipeline proves them for this geometry."""
    from derive import kernels
    from derive.envelope import box_proof
    from derive.geometry import load
    from derive.lowering import lower
    from derive.model import parallel as model

    geo = load(path)
    out = {}
    for k in kernels.build(model.derive(geo)):
        result = box_proof.prove(geo, lower(k))
        out[k.name] = (result.verdict, result.boxes)
    return out


def row(path: Path) -> str:
    result = proofs(path)
    box = [f"`{n}`" for n, (v, _) in result.items() if v == "proven"]
    other = [f"`{n}` ({v}, {b} sub-boxes)" for n, (v, b) in result.items() if v in ("undecided", "refuted")]
    return f"| `{path.relative_to(ROOT)}` | {', '.join(box) or '-'} | {', '.join(other) or '-'} |"


def table() -> str:
    rows = [
        "| geometry | box path (every check of p proven in the box) | full path: proof not complete |",
        "| --- | --- | --- |",
    ]
    rows += [row(p) for p in geometry_files()]
    return "\n".join(rows) + "\n"


def page_with_table(text: str, body: str) -> str:
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{body}{END}{tail}"


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    if sys.argv[1:] == ["--write"]:
        PAGE.write_text(page_with_table(PAGE.read_text(), table()))
    elif sys.argv[1:] == ["--check"]:
        current = PAGE.read_text()
        if page_with_table(current, table()) != current:
            sys.exit("docs/firmware.md's box paths are stale: python tools/box_paths.py --write")
    else:
        sys.stdout.write(table())
