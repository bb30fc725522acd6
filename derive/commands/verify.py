"""python -m derive verify: run a G-code program in the headless simulation of the geometry's
LinuxCNC configuration and report what the machine would do (derive/headless/verify.py)."""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

from .. import output
from ..conventions.errors import EXIT_FAILED, EXIT_OK, UsageError
from .common import geometry_option

NAME = "verify"
FOLDER = "verify"
COMMITTED = Path(__file__).resolve().parents[2] / "generated"  # the repository's committed output


def parser(sub):
    p = sub.add_parser(
        NAME,
        help="run a G-code program in the headless LinuxCNC simulation and report joint ranges, speeds, "
        "singularities and where LinuxCNC would stop",
        description="Run PROGRAM.ngc in the headless simulation of the geometry's generated LinuxCNC configuration "
        "(LinuxCNC's interpreter, planner and the generated module decide), in a private world: a "
        "LinuxCNC running on the machine is not touched, the system's module folder not written.  "
        "Every servo cycle is sampled; the report gives per joint the range used, the peak velocity "
        "and acceleration against the configuration's limits and the line of the peak, the closest "
        "approach to each singularity, every line at which LinuxCNC stops with its message, and a feed "
        "scale that keeps every joint within its velocity limit.  OUT/verify/ gets report.json, "
        "run.json (cycles, seconds) and joints.png (positions and velocities with their limits).  "
        "OUT holding this geometry's generated output is reused; a new or empty OUT is generated "
        "first (as regenerate, without figures).  Needs root and LinuxCNC 2.9 (docs/linuxcnc.md).",
        epilog="Exit status: 0 the program runs clean, 1 a problem found, 2 bad input (no such file, a program "
        "LinuxCNC's interpreter rejects, a geometry LinuxCNC cannot be configured for, an OUT of another "
        "geometry) or a machine without LinuxCNC.",
    )
    geometry_option(p)
    p.add_argument("program", metavar="PROGRAM.ngc", type=Path, help="the G-code program")
    p.add_argument(
        "--out",
        dest="verify_out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output folder with the generated configuration (default build/<geometry file stem>; generated first when "
        "new or empty, written only when made by this generator); the report goes to DIR/verify/",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    return p


def _configuration(out: Path, geo, geometry_file: Path) -> Path:
    """OUT/linuxcnc of this geometry: reused when OUT holds it, else generated (OUT new or empty,
    or OUT ours of this geometry without linuxcnc/)."""
    from ..backends.linuxcnc import FOLDER as LCNC
    from ..envelope import whole
    from ..pipeline import generate

    whole.precheck(geo)
    man = output.manifest_of(out)
    ini = out / LCNC / f"{geo.name}.ini"
    if man is not None and man.get("geometry", {}).get("sha256") != geo.sha256:
        raise UsageError(
            f"--out {out}: generated from another geometry than {geometry_file} "
            f"('{man.get('geometry', {}).get('name')}'); choose another folder"
        )
    if man is not None and ini.is_file() and output.manifest_of(out / LCNC) is not None:
        return out / LCNC
    t0 = time.perf_counter()
    if man is None:
        output.check_folder(out)  # new or empty, else refused
        output.write_tree(generate(geo).files, out)
    else:
        output.check_folder(out / LCNC)
        files = generate(geo, only=(LCNC,)).files
        output.write_tree({k.removeprefix(LCNC + "/"): v for k, v in files.items()}, out / LCNC)
    print(f"generated '{geo.name}' into {out}/ in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out / LCNC


def _manifest(files: dict[str, bytes]) -> bytes:
    data = {
        "made_by": output.MARKER,
        "command": "verify",
        "files": {k: hashlib.sha256(v).hexdigest() for k, v in sorted(files.items())},
    }
    return (json.dumps(data, indent=2, sort_keys=True) + "\n").encode()


def run(args, geo) -> int:
    from .. import runtime
    from ..headless import verify, world

    t0 = time.perf_counter()
    program = args.program
    if not program.is_file():
        raise UsageError(f"{program}: no such G-code file")
    out = args.verify_out if args.verify_out is not None else Path("build") / Path(args.geometry).stem
    if out.resolve() == COMMITTED.resolve():
        raise UsageError(
            f"--out {out}: the repository's generated/ holds exactly what make regenerate writes; choose another folder"
        )
    reason = world.missing()
    if reason:
        raise UsageError(f"verify needs a LinuxCNC world: {reason}")
    folder = _configuration(out, geo, args.geometry)
    output.check_folder(out / FOLDER)  # refuse before the run
    rejected = verify.interpreter_error(folder, geo.name, program.resolve())
    if rejected:
        raise UsageError(f"{program}: LinuxCNC's interpreter rejects it: {rejected}")
    joints = verify.joints_of(verify.read_ini(folder / f"{geo.name}.ini"))
    try:
        data = verify.record(folder, geo.name, program.resolve())
    except verify.VerifyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    report = verify.analyse(data, joints, geo, runtime.load_python(out, geo.name), program.name)
    files = {
        "report.json": (json.dumps(report, indent=2) + "\n").encode(),
        "joints.png": verify.figure_png(data, joints, f"{program.name} on '{geo.name}' (LinuxCNC, headless)"),
    }
    files["run.json"] = (
        json.dumps(
            {
                "cycles": report["cycles"],
                "program_seconds": round(data["seconds"], 3),
                "run_seconds": round(data["run_seconds"], 3),
                "cycles_per_second": round(report["cycles"] / data["run_seconds"], 1),
                # the whole command: configuration, interpreter, build, run, report, plot
                "command_seconds": round(time.perf_counter() - t0, 3),
            },
            indent=2,
        )
        + "\n"
    ).encode()
    files["manifest.json"] = _manifest(files)
    output.write_tree(files, out / FOLDER)
    if args.json:
        print(json.dumps(report))
    else:
        print(verify.text(report, data["run_seconds"]))
        print(
            f"wrote {out / FOLDER}/report.json and joints.png; {report['cycles'] / data['run_seconds']:.0f} servo "
            f"cycles per second of the whole run"
        )
    return EXIT_OK if report["ok"] else EXIT_FAILED
