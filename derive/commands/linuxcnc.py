"""python -m derive linuxcnc: rewrite OUT/linuxcnc alone (regenerate writes it with the rest)."""

from __future__ import annotations

import time

from .. import output
from ..conventions.errors import EXIT_OK
from .common import geometry_option, out_option, require_generated, say_hand_edits

NAME = "linuxcnc"


def parser(sub):
    p = sub.add_parser(
        NAME,
        help="rewrite OUT/linuxcnc: the LinuxCNC kinematics module and simulation configuration",
        description="Write OUT/linuxcnc/ from the geometry's kernels: the kinematics module NAMEkins.c "
        "for halcompile (with the generated C beside it), NAME.ini, NAME.hal, the tool "
        "table, the parameter file and a README (docs/linuxcnc.md).  OUT must hold this "
        "geometry's generated output (make regenerate writes linuxcnc/ with it).",
    )
    geometry_option(p)
    out_option(p)
    return p


def run(args, geo) -> int:
    from ..backends.linuxcnc import FOLDER
    from ..envelope import whole
    from ..pipeline import generate

    whole.precheck(geo)  # a geometry it cannot configure: exit 2, naming the key
    require_generated(args.out, geo, args.geometry)
    output.check_folder(args.out / FOLDER)  # refuse before any work
    edited = output.edited_by_hand(args.out / FOLDER)
    t0 = time.perf_counter()
    files = generate(geo, only=(FOLDER,)).files
    say_hand_edits(args.out / FOLDER, edited)
    output.write_tree({k.removeprefix(FOLDER + "/"): v for k, v in files.items()}, args.out / FOLDER)
    print(
        f"wrote {len(files)} files for geometry '{geo.name}' to {args.out / FOLDER}/ "
        f"in {time.perf_counter() - t0:.2f} s"
    )
    return EXIT_OK
