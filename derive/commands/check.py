"""python -m derive check: the paper beside the derivation, the identities, every kernel against
the model in mpmath, the start-up direct kinematics, and the output folder's freshness."""
from __future__ import annotations

import json
from pathlib import Path

from .. import output
from ..errors import EXIT_FAILED, EXIT_OK, UsageError
from ..output import manifest_of
from ..ranges import count
from .common import geometry_option, out_option

NAME = "check"
MIN_POINTS = 1000
MAX_POINTS = 1_000_000          # the mpmath reference takes about a millisecond a point


def parser(sub):
    p = sub.add_parser(NAME, help="compare the paper with the derivation, check identities, kernels, freshness",
                       description="Paper discrepancies are reported and never fail; a failed identity, a kernel "
                                   "out of tolerance or a stale output folder exits 1.  Each line is printed as "
                                   "soon as it is known.")
    geometry_option(p)
    out_option(p)
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")
    p.add_argument("--points", type=int, default=MIN_POINTS, metavar="N",
                   help=f"random workspace points for the kernel check (default: {MIN_POINTS}, at least {MIN_POINTS})")
    return p


def our_json(data: bytes) -> bool:
    try:
        return json.loads(data).get("made_by") == output.MARKER
    except (ValueError, AttributeError):
        return False


def paper_section(geo, findings) -> list[str]:
    """The printed entries that are not consistent, and on a robot other than the paper's the
    sentence that they concern the printed paper, not this robot."""
    from .. import paper

    lines = ["Paper (printed beside derived):"]
    for f in findings:
        if f.status != "consistent":
            entry = f"({', '.join(map(str, f.entry))})" if f.entry else ""
            lines.append(f"  eq. ({f.equation}) {entry}: {f.status}: printed {f.printed!s} | derived {f.derived}")
    n_ok = sum(f.status == "consistent" for f in findings)
    lines.append(f"  {n_ok} of {len(findings)} entries consistent (discrepancies are the paper's and do not fail)")
    if not paper.is_paper_geometry(geo):
        lines.append(f"  These concern the printed paper, not '{geo.name}': they are found on the paper's equilateral "
                     "layout with symbolic sides a, b (its robot, the Comau Tricept HP1), whatever the geometry; "
                     f"they are not faults of '{geo.name}', whose kernels are checked below.")
    return lines


def _say(line: str) -> None:
    print(line, flush=True)


def _identity_line(i) -> str:
    return f"  {'pass' if i.passed else 'FAIL'}  {i.name}  [{i.method}{'; ' + i.detail if i.detail else ''}]"


def run(args, geo) -> int:
    from .. import figures, verification
    from ..paper_check import Identity
    from ..pipeline import generate
    from ..verification import dk_newton
    from ..verification import identities as numeric

    if args.points < MIN_POINTS:
        raise UsageError(f"--points: at least {MIN_POINTS} points are checked")
    count(args.points, "--points", MIN_POINTS, MAX_POINTS)
    if not args.out.is_dir() or manifest_of(args.out) is None:
        raise UsageError(f"--out {args.out}: no generated output here to check; "
                         f"run: make regenerate GEOMETRY={args.geometry} OUT={args.out}")
    if args.json is not None:
        output.check_file(args.json, "--json", our_json)
    gen = generate(geo)
    _say("\n".join(paper_section(geo, gen.findings)))

    _say("Identities:")
    identities = list(gen.identities)
    for batch in (gen.identities, numeric.numeric_identities(gen.derivation.numeric, geo),
                  numeric.casadi_identities(gen.derivation.numeric, geo)):
        if batch is not gen.identities:
            identities += batch
        for i in batch:
            _say(_identity_line(i))

    stale = output.differences(gen.files, args.out, skip=(figures.FOLDER,))
    _say(f"Freshness: {args.out}/ {'equals' if not stale else 'DIFFERS FROM'} a fresh regeneration")
    if stale:
        _say(f"  stale, missing or extra: {', '.join(stale)} (run: make regenerate)")
    figure_problems = figures.stale(args.out, geo, gen.files[f"python/{geo.name}.py"])
    _say(f"Figures: {args.out}/{figures.FOLDER}/ " + ("drawn from these kernels" if not figure_problems else
         f"STALE: {'; '.join(figure_problems)} (run: make figures)"))
    fresh = not stale and not figure_problems

    _say(f"Kernels against the model in mpmath ({args.points} random points):")
    kernels = []
    try:
        for r in verification.results(args.out, gen.derivation, gen.kernels, n=args.points,
                                      languages=("c", "python", "casadi")):
            kernels.append(r)
            _say("  " + verification.report_line(r))
    except (OSError, RuntimeError) as exc:
        _say(f"  FAIL  could not build or load the kernels: {exc}")
        kernels = []

    _say("Start-up direct kinematics (dk_newton):")
    try:
        dk_results = dk_newton.verify(args.out, geo)
    except (OSError, RuntimeError, AttributeError) as exc:
        dk_results = [Identity("dk_newton builds and runs", False, "gcc + ctypes", str(exc))]
    for i in dk_results:
        _say(_identity_line(i))
    identities += dk_results
    tool_numbers = None
    if geo.wrist is not None:
        from ..verification import tool
        _say("The whole machine (round trips, Jacobian against differences, the wrist singularity):")
        try:
            tool_results, tool_numbers = tool.verify(args.out, geo, gen.kernels)
        except (OSError, RuntimeError, AttributeError) as exc:
            tool_results = [Identity("the tool kernels build and run", False, "gcc + ctypes", str(exc))]
        for i in tool_results:
            _say(_identity_line(i))
        identities += tool_results

    if geo.dynamics is not None:
        from ..verification import dynamics
        _say(f"The dynamics against the second formulation (d'Alembert in mpmath, {dynamics.POINTS} random states):")
        try:
            for r in dynamics.results(args.out, geo, gen.kernels):
                kernels.append(r)
                _say("  " + verification.report_line(r))
        except (OSError, RuntimeError) as exc:
            _say(f"  FAIL  could not build or load the dynamics kernels: {exc}")
            kernels = []
    ok = all(i.passed for i in identities) and fresh and kernels and all(k.passed for k in kernels)
    # the saved CasADi functions are reported under their own key: "kernels" keeps C and Python only
    exports = [k for k in kernels if k.language == "casadi"]
    kernels = [k for k in kernels if k.language != "casadi"]
    if args.json:
        result = {"made_by": output.MARKER, "paper": [f.as_json() for f in gen.findings],
                  "identities": [i.as_json() for i in identities], "kernels": [k.as_json() for k in kernels],
                  "casadi": [k.as_json() for k in exports], "fresh": fresh}
        if tool_numbers is not None:
            result["tool"] = tool_numbers
        output.write_file(args.json, json.dumps(result, indent=2) + "\n", "--json", our_json)
    _say("check: " + ("passed" if ok else "FAILED"))
    return EXIT_OK if ok else EXIT_FAILED
