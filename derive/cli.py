"""Command line: python -m derive {regenerate,check,figures,table1,workspace,simulate,dk,optimize,calibrate,linuxcnc}."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import output
from .errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, UsageError
from .geometry import DEFAULT_GEOMETRY, load
from .output import manifest_of

# as derive.design.OBJECTIVES (repeated here so that parsing imports no CasADi; a test keeps them equal)
OBJECTIVES = ("worst-inverse-condition", "mean-inverse-condition")

DEFAULT_OUT = Path("generated")
OUT_HELP = ("output folder (default: generated for the default geometry, build/NAME for any other; "
            "written only when new, empty or made by this generator)")
# options whose value is a comma list of numbers: '--q -5,1,2' must not be read as an option
NUMBER_LISTS = ("--q", "--p0", "--stroke", "--side-bounds", "--grid", "--target")


def default_out(geometry_file: Path, geo) -> Path:
    """generated/ for the default geometry, build/<name>/ for any other."""
    same = Path(geometry_file).resolve() == DEFAULT_GEOMETRY.resolve()
    return DEFAULT_OUT if same else Path("build") / geo.name


def _joined_number_lists(argv: list[str]) -> list[str]:
    """'--q', '-5,1500,1500' -> '--q=-5,1500,1500' (argparse takes a leading '-' for an option)."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in NUMBER_LISTS and i + 1 < len(argv) and argv[i + 1][:1] == "-" and argv[i + 1][1:2] in ".0123456789":
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m derive",
        description="Derive the Tricept kinematics from a geometry file, check them against the paper, "
                    "and generate verified C and Python kernels.",
        epilog="Exit status: 0 success, 1 a check failed, 2 bad input (the message names the key).")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def geometry_opts(p, out=True):
        p.add_argument("--geometry", type=Path, default=DEFAULT_GEOMETRY, metavar="FILE",
                       help=f"geometry TOML (default: {DEFAULT_GEOMETRY.relative_to(DEFAULT_GEOMETRY.parents[2])})")
        if out:
            p.add_argument("--out", type=Path, default=None, metavar="DIR", help=OUT_HELP)

    p = sub.add_parser("regenerate", help="derive and write OUT/{c,python,casadi}, REPORT.md and manifest.json, "
                                          "then redraw OUT/figures",
                       description="Derive the model from the geometry and replace the output folder whole "
                                   "(written elsewhere, then swapped in; a failed run leaves it untouched). "
                                   "The figures are drawn from the new kernels before the swap, so kernels and "
                                   "figures change together.")
    geometry_opts(p)
    p.add_argument("--no-figures", action="store_true", help="keep OUT/figures as it is (check then flags it stale "
                                                             "if the kernels changed)")

    p = sub.add_parser("figures", help="draw the paper's Figs. 2, 5, 6 and workspace maps into OUT/figures",
                       description="Draw the figures (PNG, matplotlib Agg) from OUT's generated Python kernels "
                                   "and replace OUT/figures whole; manifest.json there names the kernels used.")
    geometry_opts(p)

    p = sub.add_parser("table1", help="recompute Table I (transformation ratios) beside the printed values",
                       description="Every cell of Table I from OUT's generated kernels, with the difference, a "
                                   "verdict and, where a printed value disagrees beyond its rounding, the "
                                   "alternatives tested and those that reproduce it.")
    geometry_opts(p)
    p.add_argument("--json", action="store_true", help="print JSON: a list of {p, u, nu, phi, printed_nu, "
                                                       "printed_phi, status, x, cells}")

    p = sub.add_parser("workspace", help="sweep the (r, alpha, beta) box: singularities, bounds, strokes, claims",
                       description="Evaluate OUT's vectorised Python kernels on a grid of the workspace box "
                                   "(bounds included) and check the paper's claims of Section 3 at every pose. "
                                   "A progress bar goes to stderr.")
    geometry_opts(p)
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    for name, default, what in (("r", 61, "radii"), ("alpha", 121, "alpha values"), ("beta", 121, "beta values")):
        p.add_argument(f"--n-{name}", type=int, default=default, metavar="N",
                       help=f"grid {what}, including both bounds (default: {default}, at least 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("check", help="compare the paper with the derivation, check identities, kernels, freshness",
                       description="Paper discrepancies are reported and never fail; a failed identity, a kernel "
                                   "out of tolerance or a stale output folder exits 1.")
    geometry_opts(p)
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")
    p.add_argument("--points", type=int, default=1000, metavar="N",
                   help="random workspace points for the kernel check (default: 1000, at least 1000)")
    _direct_kinematics_parsers(sub, geometry_opts)

    p = sub.add_parser("optimize", help="choose the sides a, b (and optionally the radial range) for isotropy",
                       description="Maximise the inverse condition number of J over a grid of the workspace with "
                                   "IPOPT, seeded from the geometry, within leg-stroke limits and a minimum force "
                                   "ratio along the radial link; write the optimum as a geometry TOML (only when "
                                   "the solver succeeded and the optimality checks passed).",
                       epilog="Exit status: 0 solved and checked, 1 the solver or a check failed (no file written), "
                              "2 bad input.")
    p.add_argument("--geometry", type=Path, default=DEFAULT_GEOMETRY, metavar="FILE",
                   help="the seed, an equilateral geometry TOML (default: the HP1)")
    p.add_argument("--objective", choices=OBJECTIVES, default=OBJECTIVES[0],
                   help="the worst (default) or the mean of 1/kappa over the grid")
    p.add_argument("--stroke", metavar="QMIN,QMAX", help="leg length limits in mm "
                   "(default: the seed's shortest and longest leg over the grid)")
    p.add_argument("--min-radial-force-ratio", type=float, metavar="PHI",
                   help="lower bound on phi along the radial link (default: the seed's minimum over the grid)")
    p.add_argument("--free-radial-range", action="store_true",
                   help="also choose r_min and r_max (keeping at least the seed's radial travel)")
    p.add_argument("--side-bounds", metavar="LO,HI", default="0.25,4",
                   help="each design variable within these multiples of the seed (default: 0.25,4)")
    p.add_argument("--grid", metavar="NR,NA,NB", default="5,6,6",
                   help="workspace grid: radii, alpha and beta values (default: 5,6,6; NA and NB even)")
    p.add_argument("--name", help="name of the optimised geometry (default: the seed's name + '_opt')")
    p.add_argument("--toml", type=Path, metavar="FILE", help="where to write it (default: build/NAME.toml)")
    p.add_argument("--json", action="store_true", help="print the result as JSON instead of the text report")
    from . import calibration
    calibration.add_parser(sub, geometry_opts)

    p = sub.add_parser("linuxcnc", help="write a LinuxCNC kinematics module and simulation configuration",
                       description="Read the generated C and Python kernels and write OUT/linuxcnc/: the "
                                   "kinematics module NAMEkins.c for halcompile, NAME.ini, NAME.hal, the tool "
                                   "table, the parameter file and a README (see derive/linuxcnc.py).")
    geometry_opts(p)
    return ap


def _direct_kinematics_parsers(sub, geometry_opts):
    """`simulate` (the CLDK algorithm over a trajectory) and `dk` (every direct-kinematics solution)."""
    p = sub.add_parser(
        "simulate", help="run the CLDK algorithm (eq. (20) or (22)) over a joint trajectory on the generated kernels",
        description="Run the closed-loop direct kinematics of Section 4 on the generated kernels.  By default the "
                    "paper's case study as printed: q_d(t) the cubics for 0 <= t <= 2 s, then [891, 838, 1337] mm; "
                    "p0 = [0, 0, 1479.6] mm; K = 500 I; explicit Euler at dt = 1 ms to t = 4 s.  Warnings go to "
                    "stderr.  Exit 0 when every step ran, 1 when a step failed (singular or invalid), 2 bad input.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    geometry_opts(p)
    p.add_argument("--law", choices=("inverse", "transpose"), default="inverse",
                   help="inverse: eq. (20), v = J (qd_dot + K e); transpose: eq. (22), v = J^-T K e")
    p.add_argument("--backend", choices=("c", "python"), default="c",
                   help="c: the generated C through ctypes, built into build/ on first use; python: the generated module")
    p.add_argument("--gain", type=float, default=500.0, help="K = GAIN * I (1/s)")
    p.add_argument("--dt", type=float, default=1e-3, help="Euler step (s)")
    p.add_argument("--t-end", type=float, default=None,
                   help="last sample time (s); default 4 for the case study, the log's length for --trajectory")
    p.add_argument("--p0", default=None, metavar="X,Y,Z|dk",
                   help="initial pose estimate in mm, or 'dk' to solve it from q_d(0) with dk_newton "
                        "(default: the printed [0,0,1479.6])")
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
                        "reports joint speeds, the wrist singularity distance and limit margins (see derive/toolpath.py)")
    p.add_argument("--machine-plot", type=Path, default=None, metavar="FILE.png",
                   help="with --tool-path: draw the machine in 3-D at the path's first row, with the path")

    p = sub.add_parser(
        "dk", help="every real direct-kinematics solution for given leg lengths (complete, by elimination)",
        description="Every real solution (r of either sign, alpha and beta over the whole circle, both branches of "
                    "the universal joint) of q(x) = Q, found by eliminating r and beta from the derived equations "
                    "down to one polynomial in tan(alpha'/2), isolating all its real roots exactly, and polishing "
                    "each candidate with Newton.  Exit 0 on success, 2 bad input.")
    geometry_opts(p, out=False)
    p.add_argument("--q", required=True, metavar="Q1,Q2,Q3", help="leg lengths (mm), each > 0")
    p.add_argument("--json", action="store_true",
                   help='print {"count": n, "solutions": [{"p", "x", "in_workspace", "residual"}]}')


def main(argv=None) -> int:
    args = _parser().parse_args(_joined_number_lists(list(sys.argv[1:] if argv is None else argv)))
    try:
        geo = load(args.geometry)
        if getattr(args, "out", False) is None:
            args.out = default_out(args.geometry, geo)
        return _dispatch(args, geo)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def require_generated(out: Path, geo, geometry_file: Path) -> None:
    """UsageError unless ``out`` holds this generator's output for ``geo`` (checked in
    milliseconds, before any derivation)."""
    hint = f"run: make regenerate GEOMETRY={geometry_file} OUT={out}"
    man = manifest_of(out)
    if man is None:
        raise UsageError(f"--out {out}: no generated output here (no manifest.json of this generator); {hint}")
    if man.get("geometry", {}).get("sha256") != geo.sha256:
        raise UsageError(f"--out {out}: generated from another geometry than {geometry_file} "
                         f"('{man.get('geometry', {}).get('name')}'); {hint}")


def _dispatch(args, geo) -> int:
    if args.command == "regenerate":
        return _regenerate(geo, args.out, not args.no_figures, args.geometry)
    if args.command == "check":
        return _check(geo, args)
    if args.command == "optimize":
        from .design import run
        return run(geo, args)
    if args.command == "dk":
        from . import allsolutions
        return allsolutions.main(args, geo)
    if args.command == "simulate" and args.tool_path is not None:
        from . import toolpath
        return toolpath.main(args, geo)
    if args.command == "simulate":
        from . import simulate
        return simulate.main(args, geo)
    if args.command == "calibrate":
        from . import calibration
        return calibration.main(args, geo)
    if args.command == "linuxcnc":
        return _linuxcnc(geo, args)
    require_generated(args.out, geo, args.geometry)
    kernel_file = args.out / "python" / f"{geo.name}.py"
    if args.command == "figures":
        return _figures(geo, args.out)
    if args.command == "table1":
        return _table1(kernel_file, args)
    return _workspace(geo, kernel_file, args)


def _linuxcnc(geo, args) -> int:
    from .backends.linuxcnc import FOLDER
    from .pipeline import generate

    require_generated(args.out, geo, args.geometry)
    output.check_folder(args.out / FOLDER)          # refuse before any work
    t0 = time.perf_counter()
    files = generate(geo, only=(FOLDER,)).files
    output.write_tree({k.removeprefix(FOLDER + "/"): v for k, v in files.items()}, args.out / FOLDER)
    print(f"wrote {len(files)} files for geometry '{geo.name}' to {args.out / FOLDER}/ in {time.perf_counter() - t0:.2f} s")
    return EXIT_OK


def _regenerate(geo, out: Path, figures: bool = True, geometry_file: Path = DEFAULT_GEOMETRY) -> int:
    from .figures import FOLDER
    from .pipeline import generate

    protected = {"the geometry file": geometry_file, "the derive package": Path(__file__).parent}
    output.check_folder(out, protected=protected)     # refuse before any work
    t0 = time.perf_counter()
    gen = generate(geo)
    files = dict(gen.files)
    t1 = time.perf_counter()
    if figures:   # drawn before the swap, so that kernels and figures change together or not at all
        from . import figures as figs
        drawn = figs.tree(geo, gen.files[f"python/{geo.name}.py"])
        files.update({f"{FOLDER}/{rel}": data for rel, data in drawn.items()})
    t2 = time.perf_counter()
    output.write_tree(files, out, keep=() if figures else (FOLDER,), protected=protected)
    print(f"wrote {len(gen.files)} files for geometry '{geo.name}' to {out}/ in {t1 - t0:.2f} s"
          + (f", and {len(drawn) - 1} figures in {t2 - t1:.2f} s" if figures else " (figures kept as they were)"))
    return EXIT_OK


def _figures(geo, out: Path) -> int:
    from . import figures

    t0 = time.perf_counter()
    names = figures.write(out, geo)
    print(f"drew {len(names) - 1} figures into {out}/{figures.FOLDER}/ in {time.perf_counter() - t0:.2f} s")
    return EXIT_OK


def _table1(kernel_file: Path, args) -> int:
    from . import table1
    from .runtime import import_python

    rows = table1.compute(import_python(kernel_file))
    print(json.dumps(rows, indent=2) if args.json else table1.text(rows))
    return EXIT_OK


def _workspace(geo, kernel_file: Path, args) -> int:
    from . import analysis
    from .runtime import import_python

    for name in ("r", "alpha", "beta"):
        if getattr(args, f"n_{name}") < 2:
            print(f"error: --n-{name}: at least 2 grid values (both bounds)", file=sys.stderr)
            return EXIT_BAD_INPUT
    res = analysis.sweep(import_python(kernel_file), geo, args.n_r, args.n_alpha, args.n_beta,
                         progress=not args.quiet)
    print(json.dumps(res, indent=2) if args.json else analysis.text(res))
    return EXIT_OK


def _check_dk_newton(out, geo) -> list:
    from .paper_check import Identity
    from .verification import dk_newton

    print("Start-up direct kinematics (dk_newton):")
    try:
        results = dk_newton.verify(out, geo)
    except (OSError, RuntimeError, AttributeError) as exc:
        results = [Identity("dk_newton builds and runs", False, "gcc + ctypes", str(exc))]
    for i in results:
        print(f"  {'pass' if i.passed else 'FAIL'}  {i.name}  [{i.method}{'; ' + i.detail if i.detail else ''}]")
    return results


def _check_tool(out, geo, kernels) -> tuple[list, dict]:
    from .paper_check import Identity
    from .verification import tool

    print("The whole machine (round trips, Jacobian against differences, the wrist singularity):")
    try:
        results, numbers = tool.verify(out, geo, kernels)
    except (OSError, RuntimeError, AttributeError) as exc:
        results, numbers = [Identity("the tool kernels build and run", False, "gcc + ctypes", str(exc))], {}
    for i in results:
        print(f"  {'pass' if i.passed else 'FAIL'}  {i.name}  [{i.method}{'; ' + i.detail if i.detail else ''}]")
    return results, numbers


def _our_json(data: bytes) -> bool:
    try:
        return json.loads(data).get("made_by") == output.MARKER
    except (ValueError, AttributeError):
        return False


def _check(geo, args) -> int:
    from . import figures, verification
    from .pipeline import generate
    from .verification import identities as numeric

    if args.points < 1000:
        print("error: --points: at least 1000 points are checked", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.out.is_dir() or manifest_of(args.out) is None:
        raise UsageError(f"--out {args.out}: no generated output here to check; "
                         f"run: make regenerate GEOMETRY={args.geometry} OUT={args.out}")
    if args.json is not None:
        output.check_file(args.json, "--json", _our_json)
    gen = generate(geo)
    findings = gen.findings
    print("Paper (printed beside derived):")
    for f in findings:
        if f.status != "consistent":
            entry = f"({', '.join(map(str, f.entry))})" if f.entry else ""
            print(f"  eq. ({f.equation}) {entry}: {f.status}: printed {f.printed!s} | derived {f.derived}")
    n_ok = sum(f.status == "consistent" for f in findings)
    print(f"  {n_ok} of {len(findings)} entries consistent (discrepancies are the paper's and do not fail)")

    identities = gen.identities + numeric.numeric_identities(gen.derivation.numeric, geo) + \
        numeric.casadi_identities(gen.derivation.numeric, geo)
    print("Identities:")
    for i in identities:
        print(f"  {'pass' if i.passed else 'FAIL'}  {i.name}  [{i.method}{'; ' + i.detail if i.detail else ''}]")

    stale = output.differences(gen.files, args.out, skip=(figures.FOLDER,))
    fresh = not stale
    print(f"Freshness: {args.out}/ {'equals' if fresh else 'DIFFERS FROM'} a fresh regeneration")
    if stale:
        print(f"  stale, missing or extra: {', '.join(stale)} (run: make regenerate)")
    figure_problems = figures.stale(args.out, geo, gen.files[f"python/{geo.name}.py"])
    print(f"Figures: {args.out}/{figures.FOLDER}/ " + ("drawn from these kernels" if not figure_problems else
          f"STALE: {'; '.join(figure_problems)} (run: make figures)"))
    fresh = fresh and not figure_problems

    print(f"Kernels against the model in mpmath ({args.points} random points):")
    try:
        kernels = verification.verify(args.out, gen.derivation, gen.kernels, n=args.points,
                                languages=("c", "python", "casadi"))
    except (OSError, RuntimeError) as exc:
        print(f"  FAIL  could not build or load the kernels: {exc}")
        kernels = []
    for line in verification.main_report(kernels).splitlines():
        print("  " + line)
    dk_results = _check_dk_newton(args.out, geo)
    tool_results, tool_numbers = _check_tool(args.out, geo, gen.kernels) if geo.wrist is not None else ([], None)
    identities = identities + dk_results + tool_results
    ok = all(i.passed for i in identities) and fresh and kernels and all(k.passed for k in kernels)
    # the saved CasADi functions are reported under their own key: "kernels" keeps C and Python only
    exports = [k for k in kernels if k.language == "casadi"]
    kernels = [k for k in kernels if k.language != "casadi"]
    if args.json:
        result = {"made_by": output.MARKER, "paper": [f.as_json() for f in findings],
                  "identities": [i.as_json() for i in identities], "kernels": [k.as_json() for k in kernels],
                  "casadi": [k.as_json() for k in exports], "fresh": fresh}
        if tool_numbers is not None:
            result["tool"] = tool_numbers
        output.write_file(args.json, json.dumps(result, indent=2) + "\n", "--json", _our_json)
    print("check: " + ("passed" if ok else "FAILED"))
    return EXIT_OK if ok else EXIT_FAILED
