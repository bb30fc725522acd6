"""python -m derive simulate: the CLDK algorithm of Section 4 over a joint trajectory."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .. import output, ranges
from ..errors import UsageError
from .common import geometry_option, numbers, out_option, positive, require_generated

NAME = "simulate"


def parser(sub):
    p = sub.add_parser(
        NAME, help="run the CLDK algorithm (eq. (20) or (22)) over a joint trajectory on the generated kernels",
        description="Run the closed-loop direct kinematics of Section 4 on the generated kernels.  By default, on "
                    "the paper's robot (a = 600, b = 173 mm, workspace (1)), the case study as printed: q_d(t) the "
                    "cubics for 0 <= t <= 2 s, then [891, 838, 1337] mm; p0 = [0, 0, 1479.6] mm; K = 500 I; "
                    "explicit Euler at dt = 1 ms to t = 4 s.  On any other robot, the case study mapped into its "
                    "workspace: the printed start pose and the pose where the cubics end taken at the same place "
                    "relative to the workspace box (r, alpha, beta mapped affinely from the paper's ranges), q_d "
                    "the rest-to-rest cubic between their leg lengths for 0 <= t <= 2 s, then held, p0 the mapped "
                    "start pose (q_d(0) = q(p0)); same gain, step and duration.  Warnings go to "
                    "stderr.  Exit 0 when every step ran, 1 when a step failed (singular or invalid), 2 bad input.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    geometry_option(p)
    out_option(p)
    p.add_argument("--law", choices=("inverse", "transpose"), default="inverse",
                   help="inverse: eq. (20), v = J (qd_dot + K e); transpose: eq. (22), v = J^-T K e")
    p.add_argument("--backend", choices=("c", "python"), default="c",
                   help="c: the generated C through ctypes, built into the user's cache on first use; python: the "
                        "generated module")
    p.add_argument("--gain", type=float, default=500.0, help="K = GAIN * I (1/s)")
    p.add_argument("--dt", type=float, default=1e-3, help="Euler step (s)")
    p.add_argument("--t-end", type=float, default=None,
                   help="last sample time (s); default 4 for the case study, the log's length for --trajectory")
    p.add_argument("--p0", default=None, metavar="X,Y,Z|dk",
                   help="initial pose estimate in mm, or 'dk' to solve it from q_d(0) with dk_newton "
                        "(default: the printed [0,0,1479.6] on the paper's robot; on another robot the mapped case "
                        "study's start pose, or dk with --trajectory)")
    p.add_argument("--trajectory", type=Path, default=None, metavar="FILE.csv",
                   help="replay a logged joint trajectory: CSV header t,q1,q2,q3[,qd1,qd2,qd3] (s, mm, mm/s), "
                        "resampled at k*dt from its first sample by linear interpolation; velocities differentiated "
                        "(np.gradient) when absent")
    p.add_argument("--csv", type=Path, default=None, metavar="FILE",
                   help="write t,x,y,z,vx,vy,vz,e1,e2,e3,e_norm: row k is t_k = k dt, p_k, and the v_k, e_k of the "
                        "step from p_k")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE.png",
                   help="draw position, velocity and tracking-error norm against time (the paper's Figs. 9, 10)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--tool-path", type=Path, default=None, metavar="FILE.csv",
                   help="instead, replay a five-axis tool path through tool_ik (a geometry with a [wrist]): CSV "
                        "header t,x,y,z then r00..r22 (the tool's rotation, row-major) or ax,ay,az (the tool axis); "
                        "reports joint speeds, the wrist singularity distance and limit margins (docs/machine.md)")
    p.add_argument("--machine-plot", type=Path, default=None, metavar="FILE.png",
                   help="with --tool-path: draw the machine in 3-D at the path's first row, with the path")
    return p


def parse_p0(text: str):
    """--p0: 'dk' or three numbers x,y,z (mm)."""
    if text.strip().lower() == "dk":
        return "dk"
    p0 = numbers(text, "--p0", 3, what="numbers x,y,z in mm (or 'dk')")
    return np.array([ranges.check(v, "coordinate", "--p0") for v in p0])


def run(args, geo) -> int:
    """Exit 0 when every step ran, 1 when a step failed, 2 bad input."""
    if args.tool_path is not None:
        from .. import toolpath
        return toolpath.main(args, geo)
    if args.machine_plot is not None:
        raise UsageError("--machine-plot: only with --tool-path")
    from .. import paper, runtime
    from .. import simulate as sim

    name = geo.name
    generated = Path(args.out)
    ours = paper.is_paper_geometry(geo)
    require_generated(generated, geo, args.geometry)
    try:
        if args.csv:
            output.check_file(args.csv, "--csv", sim._our_csv)      # refuse before running
        if args.plot:
            output.check_file(args.plot, "--plot", sim._our_png)
        module = runtime.load_python(generated, name)
        if args.trajectory is not None:
            traj = sim.load_trajectory(args.trajectory, args.dt, args.t_end)
            default_p0 = sim.CASE_P0 if ours else "dk"
        elif ours:
            traj = sim.case_study(sim.sample_times(args.dt, sim.CASE_T_END if args.t_end is None else args.t_end))
            default_p0 = sim.CASE_P0
        else:
            traj, default_p0, _ = sim.mapped_case_study(
                module, geo, sim.sample_times(args.dt, sim.CASE_T_END if args.t_end is None else args.t_end))
        positive(args.gain, "--gain", "(1/s)")
        ranges.check(args.gain, "gain", "--gain")
        p0 = default_p0 if args.p0 is None else parse_p0(args.p0)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    problem = sim.impossible(traj, geo)
    if problem is not None:                  # stop before the first impossible set-point: one line
        print(f"error: {problem}", file=sys.stderr)
        return 1
    try:
        c = runtime.load_c(generated, name) if args.backend == "c" else None
    except (OSError, RuntimeError) as exc:
        print(f"error: cannot build or load the C backend ({exc}); --backend python needs no compiler",
              file=sys.stderr)
        return 1
    iters = None
    if isinstance(p0, str):
        try:
            p0, iters = sim.solve_p0(traj, args.backend, module, c)
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    run = sim.simulate(traj, p0, args.gain, args.law, args.backend, generated, name, module=module, c=c)
    run.warnings = sim.diagnose(run, module)
    for w in run.warnings:
        print(f"warning: {w}", file=sys.stderr)
    s = sim.summary(run)
    s["p0"] = [float(v) for v in p0]
    s["p0_dk_newton_iterations"] = iters
    if args.csv:
        sim.write_csv(run, args.csv)
    if args.plot:
        sim.plot(run, args.plot)
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        print(f"CLDK eq. ({'20' if run.law == 'inverse' else '22'}), {traj.source}, K = {run.gain:g} I, "
              f"dt = {run.dt:g} s, {run.rows} steps, {args.backend} backend")
        how = "as given" if iters is None else f"from dk_newton on q_d(0), {iters} iterations"
        if iters is None and args.p0 is None and args.trajectory is None and not ours:
            how = "the mapped case study's start pose, q(p0) = q_d(0)"
        print(f"  {'p0':22s} {sim._vec(p0, 10)} mm ({how})")
        for key in ("p_at_2s", "p_at_4s", "p_final"):
            if key in s:
                print(f"  {key:22s} {sim._vec(s[key])} mm")
        if run.rows:
            print(f"  {'max |e|':22s} {s['e_max']:.6g} mm at t = {s['t_e_max']:.6g} s")
            print(f"  {'final |e|':22s} {s['e_final']:.6g} mm")
            for key in ("t_first_below_1um", "t_settled_below_1um"):
                print(f"  {key:22s} {'never' if s[key] is None else f'{s[key]:.6g} s'}")
    return 0 if run.complete else 1

