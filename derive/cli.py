"""Command line: python -m derive {regenerate,check,figures,table1,workspace} [options]."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .geometry import DEFAULT_GEOMETRY, GeometryError, load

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

    p = sub.add_parser("regenerate", help="derive and write OUT/{c,python}, REPORT.md and manifest.json, "
                                          "then redraw OUT/figures",
                       description="Derive the model from the geometry and replace the output folder whole "
                                   "(written elsewhere, then swapped in; a failed run leaves it untouched). "
                                   "OUT/figures belongs to 'figures': it is kept, then redrawn from the new kernels.")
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
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        geo = load(args.geometry)
    except GeometryError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.command == "regenerate":
        return _regenerate(geo, args.out, not args.no_figures)
    if args.command == "check":
        return _check(geo, args)
    kernel_file = args.out / "python" / f"{geo.name}.py"
    if not kernel_file.is_file():
        print(f"error: --out: {kernel_file} not found (run: python -m derive regenerate)", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.command == "figures":
        return _figures(geo, args.out)
    if args.command == "table1":
        return _table1(kernel_file, args)
    return _workspace(geo, kernel_file, args)


def _regenerate(geo, out: Path, figures: bool = True) -> int:
    from .emit import write_tree
    from .figures import FOLDER
    from .pipeline import generate

    t0 = time.perf_counter()
    gen = generate(geo)
    write_tree(gen.files, out, keep=(FOLDER,))
    print(f"wrote {len(gen.files)} files for geometry '{geo.name}' to {out}/ in {time.perf_counter() - t0:.2f} s")
    return _figures(geo, out) if figures else EXIT_OK


def _figures(geo, out: Path) -> int:
    from . import figures

    t0 = time.perf_counter()
    names = figures.write(out, geo)
    print(f"drew {len(names) - 1} figures into {out}/{figures.FOLDER}/ in {time.perf_counter() - t0:.2f} s")
    return EXIT_OK


def _table1(kernel_file: Path, args) -> int:
    from . import table1
    from .verify import import_python

    rows = table1.compute(import_python(kernel_file))
    print(json.dumps(rows, indent=2) if args.json else table1.text(rows))
    return EXIT_OK


def _workspace(geo, kernel_file: Path, args) -> int:
    from . import analysis
    from .verify import import_python

    for name in ("r", "alpha", "beta"):
        if getattr(args, f"n_{name}") < 2:
            print(f"error: --n-{name}: at least 2 grid values (both bounds)", file=sys.stderr)
            return EXIT_BAD_INPUT
    res = analysis.sweep(import_python(kernel_file), geo, args.n_r, args.n_alpha, args.n_beta,
                         progress=not args.quiet)
    print(json.dumps(res, indent=2) if args.json else analysis.text(res))
    return EXIT_OK


def _check(geo, args) -> int:
    from . import check, figures, verify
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
    figure_problems = figures.stale(args.out, geo, gen.files[f"python/{geo.name}.py"])
    print(f"Figures: {args.out}/{figures.FOLDER}/ " + ("drawn from these kernels" if not figure_problems else
          f"STALE: {'; '.join(figure_problems)} (run: make figures)"))
    fresh = fresh and not figure_problems

    print(f"Kernels against the model in mpmath ({args.points} random points):")
    try:
        kernels = verify.verify(args.out, gen.derivation, gen.kernels, n=args.points)
    except (OSError, RuntimeError) as exc:
        print(f"  FAIL  could not build or load the kernels: {exc}")
        kernels = []
    for line in verify.main_report(kernels).splitlines():
        print("  " + line)
    ok = all(i.passed for i in identities) and fresh and kernels and all(k.passed for k in kernels)
    if args.json:
        result = {"paper": [f.as_json() for f in findings], "identities": [i.as_json() for i in identities],
                  "kernels": [k.as_json() for k in kernels], "fresh": fresh}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    print("check: " + ("passed" if ok else "FAILED"))
    return EXIT_OK if ok else EXIT_FAILED
