"""python -m derive check: the paper beside the derivation, the identities, every kernel against
the model in mpmath, the start-up direct kinematics, and the output folder's freshness."""

from __future__ import annotations

import json
from pathlib import Path

from .. import output
from ..conventions.errors import EXIT_FAILED, EXIT_OK, UsageError
from ..conventions.ranges import count
from ..output import manifest_of
from .common import geometry_option, out_option

NAME = "check"
MIN_POINTS = 1000
MAX_POINTS = 1_000_000  # the mpmath reference takes about a millisecond a point


def parser(sub):
    p = sub.add_parser(
        NAME,
        help="compare the paper with the derivation, check identities, kernels, freshness",
        description="Paper discrepancies are reported and never fail; a failed identity, a kernel "
        "out of tolerance or a stale output folder exits 1.  Each line is printed as "
        "soon as it is known.",
    )
    geometry_option(p)
    out_option(p)
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")
    p.add_argument(
        "--points",
        type=int,
        default=MIN_POINTS,
        metavar="N",
        help=f"random workspace points for the kernel check (default: {MIN_POINTS}, at least {MIN_POINTS})",
    )
    return p


def our_json(data: bytes) -> bool:
    try:
        return json.loads(data).get("made_by") == output.MARKER
    except (ValueError, AttributeError):
        return False


def paper_section(geo, findings) -> list[str]:
    """The printed entries that are not consistent, and on a robot other than the paper's the
    sentence that they concern the printed paper, not this robot."""
    from ..paper import equations as paper

    lines = ["Paper (printed beside derived):"]
    for f in findings:
        if f.status != "consistent":
            entry = f"({', '.join(map(str, f.entry))})" if f.entry else ""
            lines.append(f"  eq. ({f.equation}) {entry}: {f.status}: printed {f.printed!s} | derived {f.derived}")
    n_ok = sum(f.status == "consistent" for f in findings)
    lines.append(f"  {n_ok} of {len(findings)} entries consistent (discrepancies are the paper's and do not fail)")
    if not paper.is_paper_geometry(geo):
        lines.append(
            f"  These concern the printed paper, not '{geo.name}': they are found on the paper's equilateral "
            "layout with symbolic sides a, b (its robot, the Comau Tricept HP1), whatever the geometry; "
            f"they are not faults of '{geo.name}', whose kernels are checked below."
        )
    return lines


def _say(line: str) -> None:
    print(line, flush=True)


def _identity_line(i) -> str:
    return f"  {'pass' if i.passed else 'FAIL'}  {i.name}  [{i.method}{'; ' + i.detail if i.detail else ''}]"


def run(args, geo) -> int:
    from ..pipeline import generate

    _check_arguments(args)
    gen = generate(geo)
    _say("\n".join(paper_section(geo, gen.findings)))
    identities = _identities(gen, geo)
    fresh = _freshness(args, geo, gen)
    kernels = _kernel_results(args, gen)
    identities += _dk_newton(args, geo)
    if geo.tool is not None and geo.wrist is None:
        identities += _rigid_tool_point(args, geo)
    tool_numbers = None
    if geo.wrist is not None:
        tool_results, tool_numbers = _whole_machine(args, geo, gen)
        identities += tool_results
    if geo.dynamics is not None and kernels:
        dynamics = _dynamics(args, gen, geo)
        kernels = kernels + dynamics if dynamics is not None else []  # [] fails the check

    ok = all(i.passed for i in identities) and fresh and kernels and all(k.passed for k in kernels)
    if args.json:
        _write_json(args, gen, identities, kernels, fresh, tool_numbers)
    _say("check: " + ("passed" if ok else "FAILED"))
    return EXIT_OK if ok else EXIT_FAILED


def _check_arguments(args) -> None:
    """Refuse a bad request before the derivation's minute is spent on it."""
    if args.points < MIN_POINTS:
        raise UsageError(f"--points: at least {MIN_POINTS} points are checked")
    count(args.points, "--points", MIN_POINTS, MAX_POINTS)
    if not args.out.is_dir() or manifest_of(args.out) is None:
        raise UsageError(
            f"--out {args.out}: no generated output here to check; "
            f"run: make regenerate GEOMETRY={args.geometry} OUT={args.out}"
        )
    if args.json is not None:
        output.check_file(args.json, "--json", our_json)


def _identities(gen, geo) -> list:
    """The derivation's own identities, those of the structure the kernels use, then the numeric
    and CasADi ones, each printed as found."""
    from ..verification import identities as numeric
    from ..verification.structure import structure_identities

    _say("Identities:")
    identities = list(gen.identities)
    for batch in (
        gen.identities,
        structure_identities(gen.derivation),
        numeric.numeric_identities(gen.derivation.numeric, geo),
        numeric.casadi_identities(gen.derivation.numeric, geo),
    ):
        if batch is not gen.identities:
            identities += batch
        for i in batch:
            _say(_identity_line(i))
    return identities


def _freshness(args, geo, gen) -> bool:
    """Whether --out equals a fresh regeneration and its figures were drawn from these kernels."""
    from ..studies import drive_sizing as sizing  # OUT/dynamics/ is the dynamics command's, not regenerate's
    from ..studies import figures

    stale = output.differences(gen.files, args.out, skip=(figures.FOLDER, sizing.FOLDER))
    _say(f"Freshness: {args.out}/ {'equals' if not stale else 'DIFFERS FROM'} a fresh regeneration")
    if stale:
        _say(f"  stale, missing or extra: {', '.join(stale)} (run: make regenerate)")
    figure_problems = figures.stale(args.out, geo, gen.files[f"python/{geo.name}.py"])
    _say(
        f"Figures: {args.out}/{figures.FOLDER}/ "
        + (
            "drawn from these kernels"
            if not figure_problems
            else f"STALE: {'; '.join(figure_problems)} (run: make figures)"
        )
    )
    return not stale and not figure_problems


def _kernel_results(args, gen) -> list:
    """The kernels of --out against the model in mpmath; none (a failure) when they cannot be built
    or loaded."""
    from .. import verification

    _say(f"Kernels against the model in mpmath ({args.points} random points):")
    kernels = []
    try:
        for r in verification.results(
            args.out, gen.derivation, gen.kernels, n=args.points, languages=("c", "python", "casadi")
        ):
            kernels.append(r)
            _say("  " + verification.report_line(r))
    except (OSError, RuntimeError) as exc:
        _say(f"  FAIL  could not build or load the kernels: {exc}")
        kernels = []
    return kernels


def _built_identities(title: str, name: str, verify, args, geo) -> list:
    """One section of identities computed by generated code (``verify(out, geo)``); a build or
    load failure is itself a failed identity."""
    from ..paper.check import Identity

    _say(title)
    try:
        results = verify(args.out, geo)
    except (OSError, RuntimeError, AttributeError) as exc:
        results = [Identity(f"{name} builds and runs", False, "gcc + ctypes", str(exc))]
    for i in results:
        _say(_identity_line(i))
    return results


def _dk_newton(args, geo) -> list:
    """The start-up direct kinematics' checks."""
    from ..verification import dk_newton

    return _built_identities("Start-up direct kinematics (dk_newton):", "dk_newton", dk_newton.verify, args, geo)


def _rigid_tool_point(args, geo) -> list:
    """A rigid tool's point solve (p_of_tool_point) against the machine's mpmath tool_pose."""
    from ..verification import tool_point

    return _built_identities(
        "A rigid tool's point solve (p_of_tool_point):", "p_of_tool_point", tool_point.verify, args, geo
    )


def _dynamics(args, gen, geo) -> list | None:
    """The dynamics kernels against the second formulation; None (the failure said) when they
    cannot be built or loaded."""
    from .. import verification
    from ..verification import dynamics

    _say(f"The dynamics against the second formulation (d'Alembert in mpmath, {dynamics.POINTS} random states):")
    results = []
    try:
        for r in dynamics.results(args.out, geo, gen.kernels):
            results.append(r)
            _say("  " + verification.report_line(r))
    except (OSError, RuntimeError) as exc:
        _say(f"  FAIL  could not build or load the dynamics kernels: {exc}")
        return None
    return results


def _whole_machine(args, geo, gen) -> tuple[list, dict | None]:
    """The tool kernels' checks (a geometry with a [wrist]) and the numbers --json keeps of them."""
    from ..paper.check import Identity
    from ..verification import tool

    _say("The whole machine (round trips, Jacobian against differences, the wrist singularity):")
    tool_numbers = None
    try:
        tool_results, tool_numbers = tool.verify(args.out, geo, gen.kernels)
    except (OSError, RuntimeError, AttributeError) as exc:
        tool_results = [Identity("the tool kernels build and run", False, "gcc + ctypes", str(exc))]
    for i in tool_results:
        _say(_identity_line(i))
    return tool_results, tool_numbers


def _write_json(args, gen, identities, kernels, fresh, tool_numbers) -> None:
    # the saved CasADi functions are reported under their own key: "kernels" keeps C and Python only
    exports = [k for k in kernels if k.language == "casadi"]
    kernels = [k for k in kernels if k.language != "casadi"]
    result = {
        "made_by": output.MARKER,
        "paper": [f.as_json() for f in gen.findings],
        "identities": [i.as_json() for i in identities],
        "kernels": [k.as_json() for k in kernels],
        "casadi": [k.as_json() for k in exports],
        "fresh": fresh,
    }
    if tool_numbers is not None:
        result["tool"] = tool_numbers
    output.write_file(args.json, json.dumps(result, indent=2) + "\n", "--json", our_json)
