"""python -m derive regenerate: derive the geometry and write the output folder whole."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from .. import output
from ..conventions.errors import EXIT_OK, UsageError
from .common import geometry_option, out_option, say_hand_edits

NAME = "regenerate"
PACKAGE = Path(__file__).resolve().parents[1]
STARTUP = "start-up (Python, imports, the geometry file)"


def parser(sub):
    p = sub.add_parser(
        NAME,
        help="derive and write OUT: c/, python/, casadi/, linuxcnc/, REPORT.md, manifest.json and figures/",
        description="Derive the model from the geometry and replace the output folder whole "
        "(written beside it, then swapped in by one atomic exchange; a failed run leaves "
        "it untouched).  The figures are drawn from the new kernels before the swap, so "
        "kernels and figures change together; figures that OUT already holds, drawn from "
        "exactly these kernels by this drawing code (their manifest.json says so and every "
        "file matches it), are carried over instead (make figures redraws them).",
    )
    geometry_option(p)
    out_option(p)
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="keep OUT/figures as it is (check then flags it stale if the kernels changed)",
    )
    p.add_argument(
        "--phases",
        type=Path,
        metavar="FILE",
        help="also write the CPU seconds of each phase of the run (JSON) to FILE (make bench tabulates them)",
    )
    return p


def our_json(data: bytes) -> bool:
    try:
        return json.loads(data).get("made_by") == output.MARKER
    except (ValueError, AttributeError):
        return False


def run(args, geo) -> int:
    from ..pipeline import generate, timed
    from ..studies import figures

    startup = time.process_time()
    protected = {"the geometry file": args.geometry, "the derive package": PACKAGE}
    output.check_folder(args.out, protected=protected)  # refuse before any work
    if args.phases is not None:
        if Path(os.path.abspath(args.phases)).is_relative_to(os.path.abspath(args.out)):
            raise UsageError(f"--phases {args.phases}: inside {args.out}, which regenerate replaces whole")
        output.check_file(args.phases, "--phases", our_json)
    edited = output.edited_by_hand(args.out, skip=(figures.FOLDER,) if args.no_figures else ())
    t0 = time.perf_counter()
    gen = generate(geo)
    phases = {STARTUP: startup, **gen.phases}
    files = dict(gen.files)
    t1 = time.perf_counter()
    module_text = gen.files[f"python/{geo.name}.py"]
    drawn = kept = None
    if not args.no_figures:  # drawn before the swap: kernels and figures change together or not at all
        with timed(phases, "figures"):
            kept = figures.up_to_date(args.out, geo, module_text)
            drawn = kept if kept is not None else figures.tree(geo, module_text, gen.numeric)
        files.update({f"{figures.FOLDER}/{rel}": data for rel, data in drawn.items()})
    t2 = time.perf_counter()
    say_hand_edits(args.out, edited)
    with timed(phases, "writing the folder"):
        output.write_tree(files, args.out, keep=(figures.FOLDER,) if args.no_figures else (), protected=protected)
    if drawn is None:
        said = " (figures kept as they were)"
    elif kept is not None:
        said = f", and carried its {len(kept) - 1} figures over (drawn from these kernels)"
    else:
        said = f", and {len(drawn) - 1} figures in {t2 - t1:.2f} s"
    print(f"wrote {len(gen.files)} files for geometry '{geo.name}' to {args.out}/ in {t1 - t0:.2f} s" + said)
    if args.phases is not None:
        record = {
            "made_by": output.MARKER,
            "figures": "kept" if drawn is None else "carried over" if kept is not None else "drawn",
            "cpu_s": {name: round(s, 3) for name, s in phases.items()},
            "total_cpu_s": round(time.process_time(), 3),
        }
        output.write_file(args.phases, json.dumps(record, indent=2) + "\n", "--phases", our_json)
    return EXIT_OK
