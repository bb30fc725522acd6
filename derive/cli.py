"""Command line: python -m derive {regenerate,check} [options]."""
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

    p = sub.add_parser("regenerate", help="derive and write OUT/{c,python}, REPORT.md and manifest.json",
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
