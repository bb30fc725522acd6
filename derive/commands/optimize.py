"""python -m derive optimize: choose the sides a, b (and optionally the radial range) for isotropy."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from .. import output
from ..conventions import ranges
from ..conventions.errors import UsageError
from ..geometry import from_dict
from .common import geometry_option, numbers

NAME = "optimize"
# as derive.optimize.problem.OBJECTIVES (repeated so that parsing imports no CasADi; a test keeps them equal)
OBJECTIVES = ("worst-inverse-condition", "mean-inverse-condition")
# grid points of one problem at most (one auxiliary variable and seven minors each): the validation
# grid's 1764 and some room; beyond it IPOPT's problem grows past minutes
MAX_GRID = 2000


def parser(sub):
    p = sub.add_parser(
        NAME,
        help="choose the sides a, b (and optionally the radial range) for isotropy",
        description="Maximise the inverse condition number of J over a grid of the workspace with "
        "IPOPT, seeded from the geometry, within leg-stroke limits and a minimum force "
        "ratio along the radial link; write the optimum as a geometry TOML (only when "
        "the solver succeeded, the optimality checks passed and the optimum is better "
        "than its seed).",
        epilog="Exit status: 0 solved and checked, 1 the solver or a check failed or no design beat "
        "the seed (no file written), 2 bad input.",
    )
    geometry_option(p, "the seed, an equilateral geometry TOML (default: the HP1)")
    p.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default=OBJECTIVES[0],
        help="the worst (default) or the mean of 1/kappa over the grid",
    )
    p.add_argument(
        "--stroke",
        metavar="QMIN,QMAX",
        help="leg length limits in mm (default: the seed's shortest and longest leg over the grid)",
    )
    p.add_argument(
        "--min-radial-force-ratio",
        type=float,
        metavar="PHI",
        help="lower bound on phi along the radial link (default: the seed's minimum over the grid)",
    )
    p.add_argument(
        "--free-radial-range",
        action="store_true",
        help="also choose r_min and r_max (keeping at least the seed's radial travel)",
    )
    p.add_argument(
        "--side-bounds",
        metavar="LO,HI",
        default="0.25,4",
        help="each design variable within these multiples of the seed (default: 0.25,4)",
    )
    p.add_argument(
        "--grid",
        metavar="NR,NA,NB",
        default="5,6,6",
        help="workspace grid: radii, alpha and beta values (default: 5,6,6; NA and NB even)",
    )
    p.add_argument("--name", help="name of the optimised geometry (default: the seed's name + '_opt')")
    p.add_argument("--toml", type=Path, metavar="FILE", help="where to write it (default: build/NAME.toml)")
    p.add_argument("--json", action="store_true", help="print the result as JSON instead of the text report")
    return p


def settings(args):
    """The typed settings of derive.optimize.problem from the options."""
    from ..optimize.problem import Settings

    stroke = None
    if args.stroke is not None:
        stroke = numbers(args.stroke, "--stroke", 2)
        if not 0 < stroke[0] < stroke[1]:
            raise UsageError(f"--stroke: need 0 < QMIN < QMAX (mm), got {args.stroke!r}")
        stroke = tuple(ranges.check(v, "length", "--stroke") for v in stroke)
    bounds = numbers(args.side_bounds, "--side-bounds", 2)
    if not 0 < bounds[0] <= 1 <= bounds[1]:
        raise UsageError(f"--side-bounds: need 0 < LO <= 1 <= HI (the seed must lie inside), got {args.side_bounds!r}")
    bounds = tuple(ranges.check(v, "side_bound", "--side-bounds") for v in bounds)
    grid = numbers(args.grid, "--grid", 3, int)
    if min(grid) < 2 or grid[1] % 2 or grid[2] % 2:
        raise UsageError(
            f"--grid: need NR, NA, NB >= 2 with NA and NB even (no point at alpha = beta = 0), got {args.grid!r}"
        )
    ranges.count(grid[0] * grid[1] * grid[2], "--grid: NR * NA * NB", 8, MAX_GRID)
    phi = args.min_radial_force_ratio
    if phi is not None and not (math.isfinite(phi) and phi > 0):
        raise UsageError(f"--min-radial-force-ratio: must be > 0, got {phi}")
    if phi is not None:
        ranges.check(phi, "ratio", "--min-radial-force-ratio")
    return Settings(
        objective=args.objective,
        stroke=stroke,
        min_radial_force_ratio=phi,
        free_radial_range=args.free_radial_range,
        grid=grid,
        side_bounds=bounds,
    )


def _given_by_points(geo) -> str:
    which = [k for k, side in (("[base]", geo.base_side), ("[platform]", geo.platform_side)) if side is None]
    return " and ".join(which)


def _mean_side(points) -> float:
    return sum(math.dist(points[i], points[j]) for i, j in ((0, 1), (0, 2), (1, 2))) / 3.0


def _our_toml(data: bytes) -> bool:
    from ..optimize.report import TOML_HEADER

    return data.startswith(TOML_HEADER.encode())


def run(args, seed) -> int:
    """0 solved and checked, 1 failed, 2 bad input."""
    if not seed.equilateral:
        raise UsageError(
            f"--geometry: {seed.source}: optimize varies the sides a, b of equilateral triangles, and "
            f"this geometry gives {_given_by_points(seed)} by 'points'; to optimise it, seed a copy "
            f"whose [base] and [platform] say side = {_mean_side(seed.base_points):.6g} and side = "
            f"{_mean_side(seed.platform_points):.6g} (its triangles' mean sides, mm) instead of "
            f"points, then carry the optimum's scale a/a0, b/b0 over to the points"
        )
    name = args.name or f"{seed.name}_opt"
    chosen = settings(args)
    path = args.toml or Path("build") / f"{name}.toml"
    output.check_file(path, "--toml", _our_toml)  # refuse before solving
    from ..optimize import report, solve
    from ..optimize.problem import Problem

    result = solve.solve(Problem(seed, chosen))
    written = None
    if result.passed:
        text = report.geometry_toml(result, seed, name)
        from_dict(tomllib.loads(text), str(path))  # the optimum is a valid geometry, or GeometryError
        output.write_file(path, text, "--toml", _our_toml)
        written = str(path)
    if args.json:
        print(json.dumps({**result.as_json(), "geometry_file": written}, indent=2))
    else:
        print(report.report(result))
        print(f"wrote {written}" if written else f"no geometry written: {result.verdict}")
    return 0 if written else 1
