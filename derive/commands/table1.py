"""python -m derive table1: Table I recomputed from OUT's kernels."""

from __future__ import annotations

import json

from ..conventions.errors import EXIT_OK
from .common import geometry_option, out_option, require_generated

NAME = "table1"


def parser(sub):
    p = sub.add_parser(
        NAME,
        help="recompute Table I (transformation ratios) beside the printed values",
        description="Every cell of Table I from OUT's generated kernels, with the difference, a "
        "verdict and, where a printed value disagrees beyond its rounding, the "
        "alternatives tested and those that reproduce it.  The printed values belong to "
        "the paper's robot: on another geometry the table's configurations are taken at "
        "the same places relative to its workspace and nothing is compared (printed "
        "values null).",
    )
    geometry_option(p)
    out_option(p)
    p.add_argument(
        "--json",
        action="store_true",
        help="print JSON: a list of {p, u, nu, phi, printed_nu, printed_phi, status, x, cells}",
    )
    return p


def run(args, geo) -> int:
    from .. import runtime
    from ..paper import table1

    require_generated(args.out, geo, args.geometry)
    rows = table1.compute(runtime.load_python(args.out, geo.name), geo)
    print(json.dumps(rows, indent=2) if args.json else table1.text(rows, geo))
    return EXIT_OK
