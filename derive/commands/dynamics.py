"""python -m derive dynamics: size the drives of a program through the generated inverse dynamics."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .. import output
from ..conventions.errors import EXIT_FAILED, EXIT_OK, UsageError
from .common import geometry_option, out_option, positive, require_generated

NAME = "dynamics"


def parser(sub):
    p = sub.add_parser(
        NAME,
        help="size the drives: per actuator the peak and RMS effort, peak speed and power of a motion, "
        "into OUT/dynamics (a geometry with [dynamics])",
        description="Run a motion through OUT's generated inverse_dynamics and report, per actuator, the peak and "
        "RMS effort, the peak speed and the peak power (legs: N, mm/s, W; wrist: N m, deg/s, W); write "
        "OUT/dynamics/ whole: series.csv (every sample's state, rates, accelerations, efforts, actuator "
        "rates and powers), efforts.png, summary.json and manifest.json, with --map also "
        "map_gravity.png and map_accel.png.  The motion: --trajectory, --tool-path, or by default the "
        "paper's case study (printed on the paper's robot, else mapped into the workspace; the wrist "
        "held at its limits' middle) with exact rates and accelerations through the kinematics; "
        "sampled data are differentiated by a local cubic least-squares fit (docs/dynamics-sizing.md). "
        "Exit 0 done, 1 a set-point the kinematics or the kernels refuse, 2 bad input.",
    )
    geometry_option(p)
    out_option(
        p,
        "the geometry's generated output (default: generated for the default geometry, build/<geometry file stem> for "
        "any other); the results go to OUT/dynamics/, written only when new, empty or made by this "
        "command",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--trajectory",
        type=Path,
        default=None,
        metavar="FILE.csv",
        help="the state over time: CSV header t,x,y,z then theta1..thetan (s, mm, rad), t strictly increasing",
    )
    src.add_argument(
        "--tool-path",
        type=Path,
        default=None,
        metavar="FILE.csv",
        help="a five-axis tool path in the simulate --tool-path format, solved row by row by tool_ik",
    )
    p.add_argument(
        "--window",
        type=int,
        default=None,
        metavar="W",
        help="with --trajectory or --tool-path: samples in each local cubic fit that differentiates "
        "them (odd, >= 5; default 7)",
    )
    p.add_argument("--json", action="store_true", help="print the per-actuator summary as JSON")
    p.add_argument(
        "--map",
        action="store_true",
        help="also draw workspace maps of the gravity holding forces and of the largest leg force for "
        "accelerations of norm --accel",
    )
    p.add_argument(
        "--accel",
        type=float,
        default=None,
        metavar="A",
        help="with --map: the acceleration bound (m/s^2, any direction, at rest; default 10)",
    )
    return p


def run(args, geo) -> int:
    """Exit 0 done, 1 an impossible set-point, 2 bad input."""
    if geo.dynamics is None:
        raise UsageError(
            f"--geometry {args.geometry}: no [dynamics] section (the bodies' masses and inertias "
            "that sizing needs; docs/dynamics.md)"
        )
    from ..studies import drive_sizing as sizing
    from ..studies import motion as mo

    if args.accel is not None and not args.map:
        raise UsageError("--accel: only with --map")
    if args.window is not None and args.trajectory is None and args.tool_path is None:
        raise UsageError("--window: only with --trajectory or --tool-path (the case study's derivatives are exact)")
    window = mo.DEFAULT_WINDOW if args.window is None else args.window
    accel = positive(sizing.DEFAULT_ACCEL if args.accel is None else args.accel, "--accel", "m/s^2")
    require_generated(args.out, geo, args.geometry)
    folder = Path(args.out) / sizing.FOLDER
    protected = {"the geometry file": args.geometry}
    output.check_folder(folder, protected=protected)  # refused before any work
    from .. import runtime

    module = runtime.load_python(args.out, geo.name)
    if not hasattr(module, "inverse_dynamics"):
        raise UsageError(
            f"--out {args.out}: its kernels have no inverse_dynamics; run: make regenerate "
            f"GEOMETRY={args.geometry} OUT={args.out}"
        )
    try:
        if args.trajectory is not None:
            t, s = mo.read_trajectory(args.trajectory, len(geo.wrist or ()))
            motion = mo.sampled(t, s, str(args.trajectory), window)
        elif args.tool_path is not None:
            motion = mo.tool_path(Path(args.out), geo, module, args.tool_path, window)
        else:
            motion = mo.case_study(Path(args.out), geo, module)
        mo.progress(f"inverse_dynamics on {len(motion.t)} samples")
        result = sizing.efforts(module, motion)
        if args.map:
            mo.progress(f"the maps: {3 * sizing.MAP_N**2} poses")
        map_data = sizing.maps(module, geo, accel) if args.map else None
    except (mo.Impossible, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    doc = sizing.summary(result, geo)
    mo.progress("drawing the plots")
    files = sizing.tree(result, geo, doc, map_data)
    output.write_tree(files, folder, protected=protected)
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(json.dumps(doc, indent=2) if args.json else sizing.text(doc, result, folder, sorted(files)))
    return EXIT_OK
