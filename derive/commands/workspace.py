"""python -m derive workspace: the whole-workspace sweep with OUT's kernels."""
from __future__ import annotations

import json

from ..errors import EXIT_OK, UsageError
from ..ranges import count
from .common import geometry_option, out_option, require_generated

NAME = "workspace"
# the sweep holds every pose's Jacobian at once: 4e6 poses are about 1 GB; the default is 893,101
MAX_PER_AXIS, MAX_POSES = 10_001, 4_000_000


def parser(sub):
    p = sub.add_parser(NAME, help="sweep the (r, alpha, beta) box: singularities, bounds, strokes, claims",
                       description="Evaluate OUT's vectorised Python kernels on a grid of the workspace box "
                                   "(bounds included) and check the paper's claims of Section 3 at every pose. "
                                   "A progress bar goes to stderr.")
    geometry_option(p)
    out_option(p)
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    for name, default, what in (("r", 61, "radii"), ("alpha", 121, "alpha values"), ("beta", 121, "beta values")):
        p.add_argument(f"--n-{name}", type=int, default=default, metavar="N",
                       help=f"grid {what}, including both bounds (default: {default}, at least 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args, geo) -> int:
    from .. import analysis, runtime

    for name in ("r", "alpha", "beta"):
        if getattr(args, f"n_{name}") < 2:
            raise UsageError(f"--n-{name}: at least 2 grid values (both bounds)")
        count(getattr(args, f"n_{name}"), f"--n-{name}", 2, MAX_PER_AXIS)
    count(args.n_r * args.n_alpha * args.n_beta, "--n-r * --n-alpha * --n-beta", 8, MAX_POSES)
    require_generated(args.out, geo, args.geometry)
    res = analysis.sweep(runtime.load_python(args.out, geo.name), geo, args.n_r, args.n_alpha, args.n_beta,
                         progress=not args.quiet)
    print(json.dumps(res, indent=2) if args.json else analysis.text(res))
    return EXIT_OK
