"""python -m derive regenerate: derive the geometry and write the output folder whole."""
from __future__ import annotations

import time
from pathlib import Path

from .. import output
from ..errors import EXIT_OK
from .common import geometry_option, out_option, say_hand_edits

NAME = "regenerate"
PACKAGE = Path(__file__).resolve().parents[1]


def parser(sub):
    p = sub.add_parser(NAME, help="derive and write OUT: c/, python/, casadi/, linuxcnc/, REPORT.md, "
                                  "manifest.json and figures/",
                       description="Derive the model from the geometry and replace the output folder whole "
                                   "(written beside it, then swapped in by one atomic exchange; a failed run leaves "
                                   "it untouched).  The figures are drawn from the new kernels before the swap, so "
                                   "kernels and figures change together.")
    geometry_option(p)
    out_option(p)
    p.add_argument("--no-figures", action="store_true", help="keep OUT/figures as it is (check then flags it stale "
                                                             "if the kernels changed)")
    return p


def run(args, geo) -> int:
    from .. import figures
    from ..pipeline import generate

    protected = {"the geometry file": args.geometry, "the derive package": PACKAGE}
    output.check_folder(args.out, protected=protected)     # refuse before any work
    edited = output.edited_by_hand(args.out, skip=(figures.FOLDER,) if args.no_figures else ())
    t0 = time.perf_counter()
    gen = generate(geo)
    files = dict(gen.files)
    t1 = time.perf_counter()
    if not args.no_figures:   # drawn before the swap: kernels and figures change together or not at all
        drawn = figures.tree(geo, gen.files[f"python/{geo.name}.py"])
        files.update({f"{figures.FOLDER}/{rel}": data for rel, data in drawn.items()})
    t2 = time.perf_counter()
    say_hand_edits(args.out, edited)
    output.write_tree(files, args.out, keep=(figures.FOLDER,) if args.no_figures else (), protected=protected)
    print(f"wrote {len(gen.files)} files for geometry '{geo.name}' to {args.out}/ in {t1 - t0:.2f} s"
          + (" (figures kept as they were)" if args.no_figures
             else f", and {len(drawn) - 1} figures in {t2 - t1:.2f} s"))
    return EXIT_OK
