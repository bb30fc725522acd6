"""python -m derive calibrate: identify a built machine's geometry from measurements (--data),
make synthetic data (--simulate), or propose well-conditioned poses (--suggest)."""
from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

from .. import ranges
from ..calibration import DEFAULT_SEED, MIN_POSES, SIMULATE_FILES, file_sha256, shown
from ..errors import EXIT_FAILED, EXIT_OK, UsageError
from .common import geometry_option

NAME = "calibrate"
MAX_SIMULATED = 1_000_000       # synthetic poses of one --simulate (a CSV of about 100 MB)


def _target(text):
    """--target X,Y,Z (mm, frame 3), each coordinate within the ranges' coordinate range."""
    from ..calibration import data as D

    target = D.parse_target(text)
    for v in target:
        ranges.check(v, "coordinate", "--target")
    return target


def parser(sub):
    p = sub.add_parser(
        NAME, help="calibrate the geometry from tracker measurements; simulate data; suggest poses",
        description="Identify the base and platform points and the encoder offsets (21 parameters) from "
                    "measured target positions and encoder readings, and write a calibrated geometry file "
                    "(--data); or make synthetic data from a perturbed geometry (--simulate); or propose "
                    "well-conditioned poses (--suggest).",
        epilog=f"Exit status: 0 done; 1 the data identify fewer parameter combinations than the target can on this "
               f"geometry (one line; nothing is written unless --allow-partial); 2 bad input or bad data (one line "
               f"names the problem; nothing is written).  The data need at least {MIN_POSES} distinct poses.")
    geometry_option(p)
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--data", type=Path, metavar="FILE.csv",
                      help="measurements: header q1,q2,q3,x,y,z (encoder readings, target position in frame 0; mm)")
    mode.add_argument("--simulate", type=int, metavar="N", help="write N synthetic poses to --out DIR")
    mode.add_argument("--suggest", type=int, metavar="N", help="print N well-conditioned poses as CSV x,y,z,q1,q2,q3")
    p.add_argument("--out", dest="out_path", type=Path, metavar="PATH",
                   help="--data: the calibrated geometry TOML; --simulate: the folder")
    p.add_argument("--target", metavar="X,Y,Z", help="the target point in frame 3 (mm; default: the origin O_3)")
    p.add_argument("--json", type=Path, metavar="PATH", help="--data: also write the result as JSON")
    p.add_argument("--report", type=Path, metavar="PATH.md", help="--data: also write the Markdown report")
    p.add_argument("--allow-partial", action="store_true",
                   help="--data: write a calibration even when the data identify fewer combinations than the target "
                        "can (the others stay nominal; the report lists them)")
    p.add_argument("--truth", type=Path, metavar="FILE",
                   help="--data: a known geometry (the --simulate truth) to report the errors against")
    p.add_argument("--perturb", type=float, metavar="SIGMA_MM",
                   help="--simulate: standard deviation of the error added to each parameter (mm)")
    p.add_argument("--noise", type=float, metavar="SIGMA_MM",
                   help="--simulate: standard deviation of the tracker noise per coordinate (mm)")
    p.add_argument("--seed", type=int, metavar="K", help=f"--simulate: random seed (default {DEFAULT_SEED})")
    return p


def run(args, geo) -> int:
    if args.data is not None:
        _refuse(args, "--data", ("perturb", "noise", "seed"))
        return _calibrate(args, geo)
    if args.simulate is not None:
        _refuse(args, "--simulate", ("json", "report", "truth", "allow_partial"))
        return _simulate(args, geo)
    _refuse(args, "--suggest", ("out_path", "json", "report", "truth", "perturb", "noise", "seed", "allow_partial"))
    return _suggest(args, geo)


def _refuse(args, mode: str, names) -> None:
    for name in names:
        if getattr(args, name) not in (None, False):
            opt = "--out" if name == "out_path" else f"--{name.replace('_', '-')}"
            raise UsageError(f"{opt}: not an option of calibrate {mode}")


def _calibrate(args, geo) -> int:
    from .. import output
    from ..calibration import data as D
    from ..calibration import report as rep
    from ..calibration import run as calibration_run
    from ..geometry import load

    if args.out_path is None:
        raise UsageError("--out: required with --data (the calibrated geometry file to write)")
    outputs = [("--out", args.out_path, rep.ours_toml), ("--json", args.json, rep.ours_json),
               ("--report", args.report, rep.ours_report)]
    seen = {}
    inputs_paths = {Path(args.geometry).resolve(): "--geometry", Path(args.data).resolve(): "--data"}
    if args.truth is not None:
        inputs_paths[Path(args.truth).resolve()] = "--truth"
    for opt, path, ours in outputs:          # refuse before any work
        if path is None:
            continue
        real = Path(path).resolve()
        if real in inputs_paths:
            raise UsageError(f"{opt} {path}: is the {inputs_paths[real]} file (an input is never overwritten)")
        if real in seen:
            raise UsageError(f"{opt} {path}: the same file as {seen[real]}")
        seen[real] = opt
        output.check_file(path, opt, ours)
    target = _target(args.target)
    data = D.read_csv(args.data, target)
    truth = load(args.truth) if args.truth is not None else None
    try:
        res = calibration_run.calibrate(geo, data, truth, allow_partial=args.allow_partial)
    except calibration_run.NotIdentified as exc:
        print(f"error: --data {args.data}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    toml_text = rep.calibrated_toml(geo, res, args.geometry, args.data)
    inputs = {"geometry": shown(args.geometry), "geometry_sha256": geo.sha256, "data": shown(args.data),
              "data_sha256": file_sha256(args.data), "target": [float(v) for v in target]}
    if args.truth is not None:
        inputs["truth"] = shown(args.truth)
    files = {"toml": shown(args.out_path), "json": None if args.json is None else shown(args.json),
             "report": None if args.report is None else shown(args.report)}
    texts = [(args.out_path, toml_text, "--out", rep.ours_toml)]
    if args.json is not None:
        texts.append((args.json, rep.as_json(res, inputs, files), "--json", rep.ours_json))
    if args.report is not None:
        texts.append((args.report, rep.markdown(res, inputs), "--report", rep.ours_report))
    for path, content, opt, ours in texts:
        output.write_file(path, content, opt, ours)
    print(rep.text(res))
    print("wrote " + ", ".join(str(t[0]) for t in texts))
    return EXIT_OK


def _nonnegative(value, option: str) -> float:
    if value is None:
        raise UsageError(f"{option}: required with --simulate (mm)")
    if not (math.isfinite(value) and value >= 0):
        raise UsageError(f"{option}: must be a finite number >= 0 (mm), got {value}")
    return ranges.check(value, "noise", option)


def _simulate(args, geo) -> int:
    import numpy as np

    from .. import output
    from ..calibration import data as D
    from ..calibration import measurement as ms
    from ..calibration import report as rep

    if args.out_path is None:
        raise UsageError("--out: required with --simulate (the folder to write)")
    n = args.simulate
    if n < 1:
        raise UsageError(f"--simulate: at least 1 pose, got {n}")
    ranges.count(n, "--simulate", 1, MAX_SIMULATED)
    perturb = _nonnegative(args.perturb, "--perturb")
    noise = _nonnegative(args.noise, "--noise")
    seed = DEFAULT_SEED if args.seed is None else args.seed
    if seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {seed}")
    ranges.count(seed, "--seed", 0, 2**63 - 1)
    protected = {"the geometry file": args.geometry, "the derive package": Path(__file__).resolve().parents[1]}
    output.check_folder(args.out_path, protected=protected)       # refuse before any work
    target = _target(args.target)
    rng = np.random.default_rng(seed)
    model = ms.Model(geo)
    theta = D.perturbed_theta(geo, perturb, rng)
    truth = rep.truth_toml(geo, theta, perturb, seed)
    q, m, _ = D.synthesise(model, theta, n, noise, target, rng)
    files = {"truth.toml": truth, "measured.csv": D.to_csv(q, m)}
    manifest = {"made_by": output.MARKER, "command": "calibrate --simulate",
                "nominal": shown(args.geometry), "nominal_sha256": geo.sha256, "poses": n, "perturb_mm": perturb,
                "noise_mm": noise, "seed": seed, "target": [float(v) for v in target],
                "files": {k: hashlib.sha256(output.as_bytes(v)).hexdigest() for k, v in files.items()}}
    files[output.MANIFEST] = json.dumps(manifest, indent=2) + "\n"
    output.write_tree(files, args.out_path, protected=protected)
    print(f"wrote {n} synthetic poses (perturbation {perturb:g} mm, noise {noise:g} mm, seed {seed}) to "
          f"{args.out_path}/: {', '.join(SIMULATE_FILES)}")
    return EXIT_OK


def _suggest(args, geo) -> int:
    import numpy as np

    from ..calibration import design
    from ..calibration import measurement as ms
    from ..calibration import run as calibration_run
    from ..calibration import solve as sv

    n = args.suggest
    count = int(np.prod(design.GRID))
    if not MIN_POSES <= n <= count:
        raise UsageError(f"--suggest: between {MIN_POSES} (the fewest distinct poses calibrate accepts) and {count} "
                         f"(the candidate grid) poses, got {n}")
    target = _target(args.target)
    model = ms.Model(geo)
    P, info = design.suggest(model, n, target)
    q = model.readings(P, ms.theta_of(geo))
    idn = sv.identify(design.blocks(model, P, target))
    print("x,y,z,q1,q2,q3")
    for pi, qi in zip(P, q):
        print(",".join(f"{v:.6f}" for v in (*pi, *qi)))
    print(f"suggest: {n} poses from a {'x'.join(map(str, design.GRID))} grid of the workspace (inset "
          f"{design.INSET:.0%}); condition number {idn.condition_all:.4g} over all 21, "
          f"{idn.k} of the {calibration_run.identifiable(model, target)} combinations this target can identify "
          f"above the threshold {sv.TAU:g}", file=sys.stderr)
    return EXIT_OK
