"""Command line: python -m derive {regenerate,check,optimize} [options]."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .geometry import DEFAULT_GEOMETRY, GeometryError, load

# as derive.design.OBJECTIVES (repeated here so that parsing imports no CasADi; a test keeps them equal)
OBJECTIVES = ("worst-inverse-condition", "mean-inverse-condition")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
DEFAULT_OUT = Path("generated")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m derive",
        description="Derive the Tricept kinematics from a geometry file, check them against the paper, "
                    "and generate verified C and Python kernels.",
        epilog="Exit status: 0 success, 1 a check failed, 2 bad input (the message names the key).")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def geometry_opts(p):
        p.add_argument("--geometry", type=Path, default=DEFAULT_GEOMETRY, metavar="FILE",
                       help=f"geometry TOML (default: {DEFAULT_GEOMETRY.relative_to(DEFAULT_GEOMETRY.parents[2])})")
        p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                       help="output folder (default: generated)")

    p = sub.add_parser("regenerate", help="derive and write OUT/{c,python,casadi}, REPORT.md and manifest.json",
                       description="Derive the model from the geometry and replace the output folder whole "
                                   "(written elsewhere, then swapped in; a failed run leaves it untouched).")
    geometry_opts(p)

    p = sub.add_parser("check", help="compare the paper with the derivation, check identities, kernels, freshness",
                       description="Paper discrepancies are reported and never fail; a failed identity, a kernel "
                                   "out of tolerance or a stale output folder exits 1.")
    geometry_opts(p)
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")
    p.add_argument("--points", type=int, default=1000, metavar="N",
                   help="random workspace points for the kernel check (default: 1000, at least 1000)")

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
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        geo = load(args.geometry)
    except GeometryError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.command == "regenerate":
        return _regenerate(geo, args.out)
    if args.command == "optimize":
        from .design import run
        return run(geo, args)
    return _check(geo, args)


def _regenerate(geo, out: Path) -> int:
    from .emit import write_tree
    from .pipeline import generate

    t0 = time.perf_counter()
    gen = generate(geo)
    write_tree(gen.files, out)
    print(f"wrote {len(gen.files)} files for geometry '{geo.name}' to {out}/ in {time.perf_counter() - t0:.2f} s")
    return EXIT_OK


def _check(geo, args) -> int:
    from . import check, verify
    from .pipeline import generate

    if args.points < 1000:
        print("error: --points: at least 1000 points are checked", file=sys.stderr)
        return EXIT_BAD_INPUT
    gen = generate(geo)
    findings = gen.findings
    print("Paper (printed beside derived):")
    for f in findings:
        if f.status != "consistent":
            entry = f"({', '.join(map(str, f.entry))})" if f.entry else ""
            print(f"  eq. ({f.equation}) {entry}: {f.status}: printed {f.printed!s} | derived {f.derived}")
    n_ok = sum(f.status == "consistent" for f in findings)
    print(f"  {n_ok} of {len(findings)} entries consistent (discrepancies are the paper's and do not fail)")

    identities = gen.identities + check.numeric_identities(gen.derivation.numeric, geo) + \
        check.casadi_identities(gen.derivation.numeric, geo)
    print("Identities:")
    for i in identities:
        print(f"  {'pass' if i.passed else 'FAIL'}  {i.name}  [{i.method}{'; ' + i.detail if i.detail else ''}]")

    stale = check.freshness(gen.files, args.out)
    fresh = not stale
    print(f"Freshness: {args.out}/ {'equals' if fresh else 'DIFFERS FROM'} a fresh regeneration")
    if stale:
        print(f"  stale, missing or extra: {', '.join(stale)} (run: make regenerate)")

    print(f"Kernels against the model in mpmath ({args.points} random points):")
    try:
        kernels = verify.verify(args.out, gen.derivation, gen.kernels, n=args.points,
                                languages=("c", "python", "casadi"))
    except (OSError, RuntimeError) as exc:
        print(f"  FAIL  could not build or load the kernels: {exc}")
        kernels = []
    for line in verify.main_report(kernels).splitlines():
        print("  " + line)
    ok = all(i.passed for i in identities) and fresh and kernels and all(k.passed for k in kernels)
    # the saved CasADi functions are reported under their own key: "kernels" keeps C and Python only
    exports = [k for k in kernels if k.language == "casadi"]
    kernels = [k for k in kernels if k.language != "casadi"]
    if args.json:
        result = {"paper": [f.as_json() for f in findings], "identities": [i.as_json() for i in identities],
                  "kernels": [k.as_json() for k in kernels], "casadi": [k.as_json() for k in exports],
                  "fresh": fresh}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    print("check: " + ("passed" if ok else "FAILED"))
    return EXIT_OK if ok else EXIT_FAILED
