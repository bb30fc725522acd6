"""python -m derive figures: redraw OUT/figures from OUT's kernels."""
from __future__ import annotations

import time

from .. import output
from ..errors import EXIT_OK
from .common import geometry_option, out_option, require_generated, say_hand_edits

NAME = "figures"


def parser(sub):
    p = sub.add_parser(NAME, help="draw the paper's Figs. 2, 5, 6 and workspace maps into OUT/figures",
                       description="Draw the figures (PNG, matplotlib Agg) from OUT's generated Python kernels at "
                                   "the geometry's own slices and poses, and replace OUT/figures whole; its "
                                   "manifest.json names the kernels used and records each figure's radii and poses.")
    geometry_option(p)
    out_option(p)
    return p


def run(args, geo) -> int:
    from .. import figures

    require_generated(args.out, geo, args.geometry)
    output.check_folder(args.out / figures.FOLDER)          # refuse before any work
    say_hand_edits(args.out / figures.FOLDER, output.edited_by_hand(args.out / figures.FOLDER))
    t0 = time.perf_counter()
    names = figures.write(args.out, geo)
    print(f"drew {len(names) - 1} figures into {args.out}/{figures.FOLDER}/ in {time.perf_counter() - t0:.2f} s")
    return EXIT_OK
