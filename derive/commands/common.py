"""What the commands share: the geometry and output options, the default output folder, the
check that an output folder holds this generator's output, the note on hand-edited files it
replaces, and number lists."""
from __future__ import annotations

import math
import sys
from pathlib import Path

from ..errors import UsageError
from ..geometry import DEFAULT_GEOMETRY
from ..output import manifest_of

DEFAULT_OUT = Path("generated")
OUT_HELP = ("output folder (default: generated for the default geometry, build/STEM for any other, STEM the "
            "geometry file's name without .toml; written only when new, empty or made by this generator)")


def default_out(geometry_file: Path) -> Path:
    """generated/ for the default geometry, build/<file stem>/ for any other: the file's stem, not
    its ``name``, so that a calibrated copy (which keeps the name the firmware's API uses) and two
    geometries of one name never share a folder."""
    same = Path(geometry_file).resolve() == DEFAULT_GEOMETRY.resolve()
    return DEFAULT_OUT if same else Path("build") / Path(geometry_file).stem


def geometry_option(p, help_text: str | None = None) -> None:
    help_text = help_text or f"geometry TOML (default: {DEFAULT_GEOMETRY.relative_to(DEFAULT_GEOMETRY.parents[2])})"
    p.add_argument("--geometry", type=Path, default=DEFAULT_GEOMETRY, metavar="FILE", help=help_text)


def out_option(p, help_text: str = OUT_HELP) -> None:
    """--out DIR; left None here, the command line fills in :func:`default_out`."""
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help=help_text)


def require_generated(out: Path, geo, geometry_file: Path) -> None:
    """UsageError unless ``out`` holds this generator's output for ``geo`` (checked in
    milliseconds, before any derivation)."""
    hint = f"run: make regenerate GEOMETRY={geometry_file} OUT={out}"
    man = manifest_of(out)
    if man is None:
        raise UsageError(f"--out {out}: no generated output here (no manifest.json of this generator); {hint}")
    if man.get("geometry", {}).get("sha256") != geo.sha256:
        raise UsageError(f"--out {out}: generated from another geometry than {geometry_file} "
                         f"('{man.get('geometry', {}).get('name')}'); {hint}")


def say_hand_edits(folder: Path, edited: list[str]) -> None:
    """One line on stderr for each file of ``folder`` (:func:`derive.output.edited_by_hand`) that
    the command is about to replace."""
    for rel in edited:
        print(f"note: {Path(folder) / rel} was edited by hand (its SHA-256 is not the one its manifest.json "
              f"records); replaced by the generated file", file=sys.stderr)


def numbers(text: str, option: str, count: int, kind=float, what: str = "numbers") -> tuple:
    """``count`` comma-separated finite numbers, or UsageError naming ``option``."""
    try:
        values = tuple(kind(v) for v in str(text).split(","))
    except ValueError:
        raise UsageError(f"{option}: expected {count} comma-separated {what}, got {text!r}") from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise UsageError(f"{option}: expected {count} comma-separated finite {what}, got {text!r}")
    return values


def positive(value: float, option: str, unit: str = "") -> float:
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{option}: must be > 0{' ' + unit if unit else ''}, got {value}")
    return value
