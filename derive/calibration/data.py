"""Measured data: the CSV file, the target option, and synthetic data for `--simulate`.

``measured.csv``: a header naming the columns q1, q2, q3, x, y, z (in any order, nothing else),
then one pose per line: the three encoder readings (mm) and the measured position (mm, frame 0)
of the target.  Blank lines are skipped.  Each problem raises :class:`derive.conventions.errors.UsageError`
with one line naming the file, the line and the column.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..conventions.errors import UsageError
from . import digits
from . import measurement as ms

COLUMNS = ("q1", "q2", "q3", "x", "y", "z")


def parse_target(text: str | None) -> np.ndarray:
    """--target X,Y,Z (mm, frame 3); None is the origin O_3."""
    if text is None:
        return np.zeros(3)
    parts = text.split(",")
    if len(parts) != 3:
        raise UsageError(f"--target: expected three comma-separated numbers X,Y,Z (mm, frame 3), got {text!r}")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        raise UsageError(f"--target: not a number in {text!r} (expected X,Y,Z in mm, frame 3)") from None
    if not all(math.isfinite(v) for v in values):
        raise UsageError(f"--target: must be finite, got {text!r}")
    return np.array(values)


def read_csv(path: Path, target: np.ndarray) -> ms.Data:
    """measured.csv as the poses' readings and measured positions (see the module's docstring)."""
    src = f"--data {path}"
    rows = _nonblank_rows(path, src)
    line, header = rows[0]
    names = [h.strip() for h in header]
    order = _column_order(names, line, src)
    values, lines = [], []
    for n, row in rows[1:]:
        if len(row) != len(names):
            raise UsageError(f"{src}: line {n}: expected {len(names)} values, got {len(row)}")
        values.append(_pose_values(row, order, f"{src}: line {n}"))
        lines.append(n)
    if not values:
        raise UsageError(f"{src}: no poses (only the header)")
    arr = np.array(values)
    return ms.Data(arr[:, :3], arr[:, 3:], np.asarray(target, dtype=float), str(path), np.array(lines))


def _nonblank_rows(path: Path, src: str) -> list:
    """(line number, row) of each nonblank line; an unreadable, non-UTF-8 or empty file refused."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise UsageError(f"{src}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise UsageError(f"{src}: not UTF-8 text") from None
    rows = [(n, row) for n, row in enumerate(csv.reader(io.StringIO(text)), start=1) if any(c.strip() for c in row)]
    if not rows:
        raise UsageError(f"{src}: empty (expected the header {','.join(COLUMNS)})")
    return rows


def _column_order(names: list, line: int, src: str) -> list:
    """The index in a row of each of COLUMNS; a header with a repeated, missing or unknown column
    refused."""
    dup = sorted({h for h in names if names.count(h) > 1})
    if dup:
        raise UsageError(f"{src}: line {line}: column {', '.join(dup)} appears twice")
    missing = [c for c in COLUMNS if c not in names]
    if missing:
        raise UsageError(
            f"{src}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
            f"(the header must name {','.join(COLUMNS)})"
        )
    extra = [h for h in names if h not in COLUMNS]
    if extra:
        raise UsageError(f"{src}: line {line}: unknown column {extra[0]!r} (allowed: {','.join(COLUMNS)})")
    return [names.index(c) for c in COLUMNS]


def _pose_values(row: list, order: list, where: str) -> list:
    """One pose's q1, q2, q3, x, y, z, each a finite number (``where`` names the file and line)."""
    vals = []
    for col, j in zip(COLUMNS, order):
        cell = row[j].strip()
        try:
            v = float(cell)
        except ValueError:
            raise UsageError(f"{where}, column {col}: not a number: {cell!r}") from None
        if not math.isfinite(v):
            raise UsageError(f"{where}, column {col}: not finite: {cell!r}")
        vals.append(v)
    return vals


def to_csv(q: np.ndarray, m: np.ndarray) -> str:
    out = [",".join(COLUMNS)]
    out += [",".join(f"{v:.6f}" for v in (*qi, *mi)) for qi, mi in zip(q, m)]
    return "\n".join(out) + "\n"


# --- synthetic data -----------------------------------------------------------------------------


def random_poses(geo, n: int, rng: np.random.Generator) -> np.ndarray:
    """n poses p (mm) uniform in the (r, alpha, beta) box of the workspace."""
    r = rng.uniform(*geo.r_range, n)
    al = rng.uniform(*geo.alpha_range, n)
    be = rng.uniform(*geo.beta_range, n)
    return np.stack([r * np.sin(al) * np.cos(be), r * np.sin(be), r * np.cos(al) * np.cos(be)], axis=1)


def perturbed_theta(geo, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """The nominal 21 parameters plus independent N(0, sigma^2) errors (mm) on each, to the digits
    of a written geometry (so that the truth file is the machine that made the data)."""
    return digits.lengths(ms.theta_of(geo) + rng.normal(0.0, sigma, ms.N_PARAMS))


def synthesise(
    model: ms.MeasurementModel, theta_true: np.ndarray, n: int, noise: float, target, rng: np.random.Generator
):
    """(q, m, p): exact readings of the machine theta_true at n random poses p, and the target's
    positions with N(0, noise^2) added to each coordinate."""
    P = random_poses(model.geo, n, rng)
    ev = model.evaluate(P, theta_true, target)
    return ev["reading"], ev["m"] + rng.normal(0.0, noise, (n, 3)), P
