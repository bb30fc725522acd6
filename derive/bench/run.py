"""The whole benchmark run: inputs, rivals, builds, timings, lower bounds, agreement, targets.

The whole machine: when ``--geometry`` has no ``[wrist]`` (the default geometry), the functions
asked for that its kernels lack (tool_ik, tool_pose, tool_jacobian) are timed on ``--machine``
(default: the shipped derive/geometries/tricept_hp1_wrist.toml, regenerated into the build folder in
the same run) with the same flags and harness, and kept under ``whole_machine`` in the results (the
page's section "The whole machine" and its rows of the targets table); with ``--geometry`` a wrist
geometry they are in the main tables.  ``--no-machine`` leaves the section out.  The dynamics
(inverse_dynamics, forward_dynamics; their rivals Lagrange's equations by CasADi's AD,
:mod:`derive.bench.lagrange`, and by SymForce) go the same way when ``--geometry`` has no
``[dynamics]`` and ``--machine`` has one.

Everything is measured in this one run on the same inputs; ratios are taken within a run,
pass by pass (the median of the per-pass ratios), so a machine shared with other work shifts
both sides of a ratio alike.  Each function's ratio is to its fastest rival: the rival variant
(generator and formulation) with the smallest median time at those flags.

Where it writes: the build folder ``--out`` (default build/bench) only, whole at the end (built
in a temporary folder beside it, then swapped in), and only when it is new, empty or made by
this generator (it carries a manifest.json of ours); with ``--docs DIR``, DIR/benchmarks.json and
DIR/benchmarks.md, each only when new or written by this command.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import bounds, formulations, harness, lagrange, objcount, python_side, report, rivals, wrenfold_rival
from . import pipeline_access as pa

DEFAULT_FUNCTIONS = (
    "ik_p",
    "jinv",
    "jacobian",
    "cldk_step_inverse",
    "cldk_step_transpose",
    "tool_ik",
    "tool_pose",
    "tool_jacobian",
    "inverse_dynamics",
    "forward_dynamics",
)
BATCH_FUNCTIONS = ("jinv", "ik_p")
# Ratio of ours (with its checks) to the fastest rival at -O2, upper bounds, from the issue.  The
# whole-machine kernels apply when the geometry's kernels have them.
TARGETS = {
    "cldk_step_inverse": 0.70,
    "cldk_step_transpose": 0.75,
    "jinv": 0.70,
    "ik_p": 0.90,
    "tool_ik": 0.8,
    "tool_pose": 0.8,
    "tool_jacobian": 0.8,
    "inverse_dynamics": 0.5,
}
TARGET_FLAGS = "-O2"
REGENERATE_LIMIT_S, CASE_STUDY_LIMIT_MS = 10.0, 20.0
NOT_RIVALS = ("ours", "ours_nochecks", "empty", "empty_casadi")


def _parser():
    ap = argparse.ArgumentParser(
        prog="python -m derive.bench",
        description=(
            "Time our generated C against every rival formulation (CasADi: the model's, our IR, automatic "
            "differentiation of the trig-free q(p); SymForce's and wrenfold's C++; SymPy cse+ccode; where every "
            "platform point has z = 0 also q(p) by the plane identity p . R b_i = 0) on the same random workspace "
            "inputs, with the lower bound of each kernel from a micro-benchmark of this CPU; batches of poses from "
            "Python, the paper's 4001-step case study through C, and make regenerate; check the targets."
        ),
    )
    ap.add_argument("--geometry", type=Path, default=pa.geometry.DEFAULT_GEOMETRY, metavar="FILE")
    ap.add_argument(
        "--generated",
        type=Path,
        default=pa.ROOT / "generated",
        metavar="DIR",
        help="the generated folder to time (default: generated)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=pa.ROOT / "build" / "bench",
        metavar="DIR",
        help="build folder; results.md and results.json are written there (default: build/bench; "
        "written only when new, empty or made by this generator)",
    )
    ap.add_argument(
        "--docs",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write DIR/benchmarks.json and DIR/benchmarks.md (the docs page) from this run (make bench: docs)",
    )
    ap.add_argument(
        "--functions",
        nargs="+",
        default=list(DEFAULT_FUNCTIONS),
        metavar="NAME",
        help="functions to time; those the geometry's kernels lack are skipped",
    )
    ap.add_argument("--points", type=int, default=1024, help="input poses in the C harness (default: 1024)")
    ap.add_argument("--passes", type=int, default=31, help="interleaved C timing passes (default: 31, at least 5)")
    ap.add_argument("--target-ms", type=float, default=2.0, help="length of one C timing (default: 2 ms)")
    ap.add_argument("--batch", type=int, default=10**6, help="poses per Python batch (default: 10^6)")
    ap.add_argument("--batch-passes", type=int, default=5, help="interleaved Python batch passes (default: 5)")
    ap.add_argument("--seed", type=int, default=20261213)
    ap.add_argument(
        "--machine",
        type=Path,
        default=DEFAULT_MACHINE,
        metavar="FILE",
        help="a geometry with a [wrist] (a rigid [tool] is not timed) on which the whole machine's "
        "functions (tool_ik, tool_pose, tool_jacobian) are timed when --geometry has none "
        "(default: derive/geometries/tricept_hp1_wrist.toml)",
    )
    ap.add_argument("--no-machine", dest="machine", action="store_const", const=None, help="no whole-machine section")
    ap.add_argument(
        "--c-only",
        action="store_true",
        help="only the C timings, bounds, op counts and agreement (no batches, case study or regenerate)",
    )
    ap.add_argument(
        "--render",
        type=Path,
        default=None,
        metavar="DIR",
        help="only render DIR/benchmarks.md again from DIR/benchmarks.json (after a change of the page's "
        "template); runs nothing",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run: --c-only, 5 passes of 0.3 ms, -O2 only (the numbers are not for reading)",
    )
    return ap


def main(argv=None) -> int:
    try:
        return _main(argv)
    except pa.UsageError as exc:  # e.g. an --out folder that is not ours
        print(f"error: {exc}", file=sys.stderr)
        return pa.EXIT_BAD_INPUT


def _main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.render is not None:
        results = json.loads((args.render / "benchmarks.json").read_text())
        pa.write_file(args.render / "benchmarks.md", report.render(results, "docs"), "--render", report.is_ours_page)
        print(f"rendered {args.render}/benchmarks.md from {args.render}/benchmarks.json")
        return 0
    if args.quick:
        args.c_only, args.passes, args.target_ms = True, 5, 0.3
    if args.passes < 5 or args.batch_passes < 1:
        print("error: --passes must be at least 5 and --batch-passes at least 1", file=sys.stderr)
        return 2
    if args.machine is not None and pa.geometry.load(args.machine).wrist is None:
        print(f"error: --machine {args.machine} has no [wrist]", file=sys.stderr)
        return 2
    out = pa.check_folder(args.out, "--out")  # refuse before any work
    docs = None
    if args.docs is not None:
        docs = (
            pa.check_file(args.docs / "benchmarks.json", "--docs", report.is_ours_json),
            pa.check_file(args.docs / "benchmarks.md", "--docs", report.is_ours_page),
        )
    t_start = time.perf_counter()
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.derive-tmp-", dir=out.parent))
    try:
        results = run(args, work)
        results["bench_seconds"] = time.perf_counter() - t_start
        blob = report.docs_json(results)
        (work / "results.json").write_text(blob)
        results = json.loads(blob)
        failure = None
        try:
            text = report.render(results, "build")
            (work / "results.md").write_text(text)
        except Exception as exc:  # keep the measurements (results.json) even so
            failure = exc
        files = pa.read_tree(work)
        files["manifest.json"] = (
            json.dumps(
                {
                    "made_by": pa.MARKER,
                    "generator": "derive.bench",
                    "files": {p: hashlib.sha256(b).hexdigest() for p, b in sorted(files.items())},
                },
                indent=2,
            )
            + "\n"
        )
        pa.write_tree(files, out, option="--out")
        if failure is not None:
            raise failure
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if docs is not None:
        pa.write_file(docs[0], report.docs_json(results), "--docs", report.is_ours_json)
        pa.write_file(docs[1], report.render(results, "docs"), "--docs", report.is_ours_page)
    print(text)
    print(
        f"(bench took {time.perf_counter() - t_start:.0f} s; written to {args.out}/results.md and results.json"
        + (f", {args.docs}/benchmarks.md and benchmarks.json" if docs else "")
        + ")"
    )
    return 0


def log(msg):
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


# The whole machine's inputs: wrist angles uniform within each axis's limits narrowed by this share
# of the range at each end, away from the wrist singularity (sin^2 of the angle between the first
# and last axes at least WRIST_MIN_S2); T = tool_pose(p, theta) by our generated Python; ref = the
# joints (q(p), theta) with the wrist angles moved by normal noise of WRIST_REF_NOISE rad.
WRIST_MARGIN, WRIST_MIN_S2, WRIST_REF_NOISE = 0.05, 0.05, 0.1
WRIST_INPUTS = {"margin": WRIST_MARGIN, "min_s2": WRIST_MIN_S2, "ref_noise_rad": WRIST_REF_NOISE}

# The dynamics' inputs (a geometry with [dynamics]): s = (p, theta) as above (theta only with a
# wrist), rates and accelerations normal with these standard deviations per component, tau =
# inverse_dynamics(s, s_dot, s_ddot) by our generated Python (efforts that move the machine so).
DYNAMICS_INPUTS = {"rate_mm_s": 200.0, "rate_rad_s": 1.0, "accel_mm_s2": 2000.0, "accel_rad_s2": 10.0}


def make_inputs(geo, py_module, n: int, seed: int, wrist: bool = False, dynamics: bool = False) -> dict:
    """Random poses inside the workspace with CLDK and statics inputs: q_d = q(p) + offset; with
    ``wrist``, also theta, the tool pose T and ref (see WRIST_INPUTS); with ``dynamics``, s, s_dot,
    s_ddot and tau (see DYNAMICS_INPUTS; tau then replaces the statics' leg forces)."""
    raw = pa.random_inputs(geo, n, seed, spill=0.0)
    q = py_module.ik_p(raw["p"])
    out = {
        "x": raw["x"],
        "p": raw["p"],
        "tau": raw["tau"],
        "qd": q + raw["qd_offset"],
        "qd_dot": raw["qd_dot"],
        "K": raw["K"],
        "dt": raw["dt"],
    }
    if wrist:
        out.update(wrist_inputs(geo, py_module, raw["p"], q, seed))
    if dynamics:
        out.update(dynamics_inputs(py_module, raw["p"], out.get("theta"), seed))
    return out


def dynamics_inputs(py_module, p, theta, seed: int) -> dict:
    rng = np.random.default_rng(seed + 131)
    n = 0 if theta is None else theta.shape[1]
    s = p if theta is None else np.concatenate([p, theta], axis=1)
    sizes = lambda lin, ang: np.array([lin] * 3 + [ang] * n)  # noqa: E731
    d = DYNAMICS_INPUTS
    s_dot = rng.normal(0.0, 1.0, s.shape) * sizes(d["rate_mm_s"], d["rate_rad_s"])
    s_ddot = rng.normal(0.0, 1.0, s.shape) * sizes(d["accel_mm_s2"], d["accel_rad_s2"])
    return {"s": s, "s_dot": s_dot, "s_ddot": s_ddot, "tau": py_module.inverse_dynamics(s, s_dot, s_ddot)}


def wrist_inputs(geo, py_module, p, q, seed: int) -> dict:
    import sympy as sp

    m = pa.Machine(geo)
    s2 = sp.lambdify(list(m.theta), m.wrist_singularity(), "numpy")
    lo = np.array([a.limits[0] for a in geo.wrist])
    hi = np.array([a.limits[1] for a in geo.wrist])
    lo, hi = lo + WRIST_MARGIN * (hi - lo), hi - WRIST_MARGIN * (hi - lo)
    rng = np.random.default_rng(seed + 99)
    theta = np.empty((p.shape[0], len(geo.wrist)))
    for i in range(p.shape[0]):
        while True:
            t = rng.uniform(lo, hi)
            if float(s2(*t)) >= WRIST_MIN_S2:
                break
        theta[i] = t
    T = py_module.tool_pose(p, theta)
    ref = np.concatenate([q, theta + rng.normal(0.0, WRIST_REF_NOISE, theta.shape)], axis=1)
    return {"theta": theta, "T": np.reshape(T, (p.shape[0], 12)), "ref": ref}


def wrenfold_rivals(tf: formulations.TrigFree, k, wr) -> list:
    """wrenfold's variants of ``k`` (see wrenfold_rival), refused with one line where it is missing."""
    try:
        return wrenfold_rival.rivals(tf, k, wr)
    except ImportError as exc:
        raise SystemExit(f"error: wrenfold is not installed (is the test extra installed? make venv): {exc}") from None


def symforce_spec(geometry_file: Path, ks: list) -> dict:
    return {
        "geometry": str(geometry_file),
        "functions": {
            k.name: {
                "inputs": [{"name": a.name, "size": a.size, "shape": list(a.shape)} for a in k.inputs],
                "outputs": [{"name": a.name, "size": a.size, "shape": list(a.shape)} for a in k.outputs],
            }
            for k in ks
            if k.name in formulations.FUNCTIONS + formulations.MACHINE_FUNCTIONS + ("tool_ik",)
            or (k.name in formulations.DYNAMICS_FUNCTIONS and ("symforce", k.name) not in formulations.NOT_BUILT)
        },
    }


def symforce_rivals(geometry_file: Path, ks: list, folder: Path) -> dict:
    """SymForce's generated C++ and its wrappers, made by a child process (see symforce_rival)."""
    folder.mkdir(parents=True, exist_ok=True)
    spec = folder / "spec.json"
    spec.write_text(json.dumps(symforce_spec(geometry_file, ks), indent=1))
    res = subprocess.run(
        [sys.executable, "-m", "derive.bench.symforce_rival", str(spec), str(folder)],
        capture_output=True,
        text=True,
        cwd=pa.ROOT,
    )
    if res.returncode != 0:
        raise SystemExit(
            f"error: SymForce's code generation failed (is the test extra installed? make venv):\n{res.stderr[-3000:]}"
        )
    return json.loads(res.stdout.strip().splitlines()[-1])


MACHINE_FUNCTIONS = ("tool_ik", "tool_pose", "tool_jacobian")
# timed on --machine too when --geometry has no [dynamics] and --machine has one
DYNAMICS_FUNCTIONS = lagrange.FUNCTIONS
DEFAULT_MACHINE = pa.ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml"
# what the whole-machine section keeps of its own run (the machine and the targets are the main run's)
MACHINE_KEYS = (
    "geometry",
    "functions",
    "variants",
    "timing",
    "ops",
    "lower_bound",
    "ir_ops",
    "object_ops",
    "generation_s",
    "agreement",
    "not_built",
    "rival_options",
    "wrist_inputs",
    "dynamics_inputs",
)


def run(args, work: Path) -> dict:
    """The run on ``--geometry``; when its kernels lack the whole machine's (no [wrist]) and
    ``--machine`` names a geometry with one, the whole-machine functions asked for are timed on that
    geometry too, generated into the build folder, and kept under ``whole_machine``."""
    results = measure(args, work, args.geometry, args.generated, args.functions, python=not args.c_only)
    wanted = [f for f in results["absent"] if f in MACHINE_FUNCTIONS]
    if args.machine is not None and pa.geometry.load(args.machine).dynamics is not None:
        wanted += [f for f in results["absent"] if f in DYNAMICS_FUNCTIONS]
    if args.machine is not None and wanted:
        log(f"the whole machine on {os.path.relpath(args.machine, pa.ROOT)}: generating its kernels")
        gen = work / "machine" / "generated"
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "derive",
                "regenerate",
                "--geometry",
                str(args.machine),
                "--out",
                str(gen),
                "--no-figures",
            ],
            capture_output=True,
            text=True,
            cwd=pa.ROOT,
        )
        if res.returncode != 0:
            raise SystemExit(f"error: regenerating {args.machine} failed:\n{res.stderr[-3000:]}")
        m = measure(args, work / "machine", args.machine, gen, wanted, python=False)
        results["whole_machine"] = {key: m[key] for key in MACHINE_KEYS}
    return results


def measure(args, work: Path, geometry_file: Path, generated: Path, functions: list, python: bool) -> dict:
    """Everything ``make bench`` records for ``functions`` on one geometry: generation times, the C
    timings at each flag set, op counts and lower bounds, agreement between generators, and (with
    ``python``) the Python batches, the case study and make regenerate."""
    geo = pa.geometry.load(geometry_file)
    prefix = geo.name
    deriv = pa.model.derive(geo)
    all_kernels, ks, absent = _kernels_to_time(geo, deriv, functions)
    _require_generated_from(generated, geo, geometry_file)
    py_module = pa.import_python(generated / "python" / f"{prefix}.py")

    log("generating the rivals (CasADi: model, our IR, AD; wrenfold; SymPy; SymForce in a child process)")
    reference = {k.name: k for k in pa.build_kernels(deriv, structured=False)}
    tf = formulations.trig_free(deriv)
    wr = formulations.wrist(geo) if geo.wrist is not None else None
    gen_time, ir_ops, lowered, options, made = _generate(ks, prefix, reference, tf, wr, geo)
    not_built = {
        f"{tool}/{k.name}": formulations.NOT_BUILT[(tool, k.name)]
        for k in ks
        for tool in ("symforce", "wrenfold", "sympy")
        if (tool, k.name) in formulations.NOT_BUILT
    }
    nochecks, nochecks_s = rivals.ours_nochecks_source(ks, prefix, harness.environment())
    for fn, s in nochecks_s.items():
        gen_time[f"ours_nochecks/{fn}"] = s
    sf = symforce_rivals(geometry_file, ks, work / "src" / "symforce")
    for fn, variants in sf["functions"].items():
        for v in variants:
            gen_time[f"{v['variant']}/{fn}"] = v["seconds"]

    dyn = any(k.name in DYNAMICS_FUNCTIONS for k in ks)
    inputs = make_inputs(geo, py_module, args.points, args.seed, wrist=wr is not None, dynamics=dyn)
    src = harness.write_sources(work / "src", prefix, generated / "c", ks, made, nochecks, sf, inputs)
    builds, shared = _compile(args, src)
    timing, ops = _time_c(args, builds, src, work)

    log("op counts from the objects; lower bounds; agreement between generators")
    obj_ops, lower_bound = _object_ops_and_bounds(builds, src, ks, prefix, ops, lowered)
    lib = harness.BatchLibrary(shared.executable, ks)
    agreement = _agreement(lib, src, ks, inputs, args.points)

    batches, case, regen = {}, {}, None
    if python:
        batches, case, regen = python_runs(args, geo, prefix, all_kernels, reference, ks, py_module, lib, work, tf)
    return {
        "made_by": pa.MARKER,
        "command": "python -m derive.bench " + " ".join(sys.argv[1:]),
        "machine": host_info(sf["version"]),
        "geometry": os.path.relpath(geometry_file, pa.ROOT),
        "points": args.points,
        "passes": args.passes,
        "target_ms": args.target_ms,
        "batch": args.batch,
        "batch_passes": args.batch_passes,
        "c_only": args.c_only,
        "quick": args.quick,
        "functions": [k.name for k in ks],
        "absent": absent,
        "variants": {k.name: [{"key": v.key, "conv": v.conv} for v in src.variants[k.name]] for k in ks},
        "targets": {fn: lim for fn, lim in TARGETS.items()},
        "target_flags": TARGET_FLAGS,
        "timing": timing,
        "ops": ops,
        "lower_bound": lower_bound,
        "ir_ops": ir_ops,
        "object_ops": obj_ops,
        "generation_s": gen_time,
        "agreement": agreement,
        "not_built": not_built,
        "rival_options": options,
        "wrist_inputs": WRIST_INPUTS if wr is not None else None,
        "dynamics_inputs": DYNAMICS_INPUTS if dyn else None,
        "batches": batches,
        "case_study": case,
        # into an empty folder (the figures drawn), and over its own output (carried over)
        "regenerate_s": regenerate_runs(regen[0]) if regen else {"cpu": float("nan"), "wall": float("nan"), "all": []},
        **({"regenerate_over_s": regenerate_runs(regen[1])} if regen else {}),
        "limits": {"regenerate_s": REGENERATE_LIMIT_S, "case_study_ms": CASE_STUDY_LIMIT_MS},
    }


def _object_symbol(obj: Path, symbol: str) -> str:
    """C symbols are as named; SymForce's extern "C" wrappers too (they inline SymForce's template)."""
    return symbol


def _kernels_to_time(geo, deriv, functions: list) -> tuple[dict, list, list]:
    """(every kernel of the geometry by name, the kernels of ``functions`` it has, the names it has
    not); a rigid [tool]'s tool kernels have no wrist inputs to time, so they count as absent."""
    all_kernels = {k.name: k for k in pa.build_kernels(deriv)}
    if geo.wrist is None:  # a rigid [tool]: its tool kernels have no wrist inputs to time here
        all_kernels = {n: k for n, k in all_kernels.items() if n not in MACHINE_FUNCTIONS}
    absent = [f for f in functions if f not in all_kernels]
    if absent:
        log(f"skipping functions the kernels of {geo.name} do not have: {', '.join(absent)}")
    return all_kernels, [all_kernels[f] for f in functions if f in all_kernels], absent


def _require_generated_from(generated: Path, geo, geometry_file: Path) -> None:
    """Refuse to time kernels generated from another geometry: the rivals are built from this one."""
    manifest = json.loads((generated / "manifest.json").read_text())
    if manifest["geometry"]["sha256"] != geo.sha256:
        raise SystemExit(
            f"error: {generated}/ was generated from another geometry than {geometry_file} (run make regenerate first)"
        )


def _generate(ks: list, prefix: str, reference: dict, tf, wr, geo) -> tuple[dict, dict, dict, dict, dict]:
    """Our generation and every rival's, kernel by kernel: (generation seconds, our IR's op counts,
    our kernels lowered without their checks (for the critical path), the rivals' options, the rivals
    made for each kernel)."""
    gen_time, ir_ops, lowered, options, made = {}, {}, {}, {}, {}
    for k in ks:
        t0 = time.perf_counter()
        low = pa.lower(k)
        pa.c_view(low, prefix)
        gen_time[f"ours/{k.name}"] = time.perf_counter() - t0
        ir_ops[k.name] = dict(low.ops)
        lowered[k.name] = pa.lower(rivals.stripped(k))
        made[k.name] = _rivals_of(k, reference, tf, wr, geo)
        for rv in made[k.name]:
            gen_time[f"{rv.variant}/{k.name}"] = rv.seconds
            if rv.options:
                options[f"{rv.variant}/{k.name}"] = rv.options
    return gen_time, ir_ops, lowered, options, made


def _rivals_of(k, reference: dict, tf, wr, geo) -> list:
    """One kernel's rivals in process: CasADi from the model and from our IR, CasADi's AD where the
    trig-free model has the function, CasADi's AD of the Lagrangian for the dynamics, wrenfold,
    SymPy (on the plane identity too where it holds); SymForce runs in a child process, elsewhere.
    The dynamics has one derivation, ours (the model's formulation does not carry it): CasADi and
    SymPy start from our IR's expressions there."""
    dynamics = k.name in DYNAMICS_FUNCTIONS
    made = [rivals.casadi_rival(k, "casadi_ir")]
    if not dynamics:
        made.insert(0, rivals.casadi_rival(reference[k.name], "casadi"))
    if k.name in formulations.FUNCTIONS or (wr is not None and k.name in formulations.MACHINE_FUNCTIONS):
        made += rivals.casadi_ad_rivals(tf, k, wr)
    made += wrenfold_rivals(tf, k, wr)
    made += lagrange.rivals(geo, k, tf)
    if tf.in_plane and k.name in formulations.FUNCTIONS:
        made.append(rivals.sympy_plane_rival(tf, k))
    if ("sympy", k.name) not in formulations.NOT_BUILT:
        # tool_ik, substituted: its selections defeat SymPy, so cse over its steps
        sympy_rival = rivals.sympy_steps_rival if k.name == "tool_ik" else rivals.sympy_rival
        made.append(sympy_rival(k if dynamics else reference[k.name]))
    return made


def _compile(args, src) -> tuple[dict, object]:
    """The timing executable at each flag set (-O2 only with --quick) and the shared -O2 library the
    agreement and the Python batches call."""
    flag_sets = ["-O2"] if args.quick else list(harness.FLAG_SETS)
    log(f"compiling ({', '.join(flag_sets)}, shared -O2)")
    builds = {flags: harness.build(src, flags) for flags in flag_sets}
    return builds, harness.build(src, "-O2", shared=True)


def _time_c(args, builds: dict, src, work: Path) -> tuple[dict, dict]:
    """Per flag set, the summarised interleaved timings of every variant and the operation
    micro-benchmark the lower bounds are priced with."""
    timing, ops = {}, {}
    for flags, b in builds.items():
        n_var = sum(len(v) for v in src.variants.values())
        log(f"timing C at {flags}: {args.passes} interleaved passes of {n_var} timings; the operation micro-benchmark")
        timing[flags] = summarise(harness.run_timing(b, src.inputs, args.passes, args.target_ms))
        ops[flags] = bounds.run_ops(work / "ops", flags, 5 if args.quick else 11)
    return timing, ops


def _object_ops_and_bounds(builds: dict, src, ks: list, prefix: str, ops: dict, lowered: dict) -> tuple[dict, dict]:
    """Per flag set, the operations counted in each variant's object code, and our kernels' lower
    bounds (from our kernel without checks, and the critical path of its lowered IR)."""
    obj_ops, lower_bound = {}, {}
    for flags, b in builds.items():
        obj_ops[flags], lower_bound[flags] = {}, {}
        for k in ks:
            for v in src.variants[k.name]:
                if v.unit is None:
                    continue
                symbol = f"{prefix}_{k.name}" if v.key == "ours" else f"{v.key}_{k.name}"
                obj = harness.object_of(b, src, v, k.name)
                obj_ops[flags][f"{v.key}/{k.name}"] = dict(objcount.count(obj, _object_symbol(obj, symbol)))
            lower_bound[flags][k.name] = {
                **bounds.bound(obj_ops[flags][f"ours_nochecks/{k.name}"], ops[flags]),
                "critical_path_ns": bounds.critical_path(lowered[k.name], ops[flags]),
            }
    return obj_ops, lower_bound


def _agreement(lib, src, ks: list, inputs: dict, points: int) -> dict:
    """The largest difference of each rival from our kernel over the workspace inputs (every one of
    which our kernel must accept)."""
    agreement = {}
    for k in ks:
        args_k = {a.name: inputs[a.name].reshape(points, -1) for a in k.inputs}
        ref, status = lib("ours", k.name, args_k)
        assert np.all(status <= 1), f"{k.name}: our kernel refused a workspace input"
        for v in src.variants[k.name]:
            if v.unit is not None and v.key != "ours":
                agreement[f"{v.key}/{k.name}"] = max_difference(ref, lib(v.key, k.name, args_k)[0])
    return agreement


def python_runs(args, geo, prefix, all_kernels, reference, ks, py_module, lib, work, tf):
    """Batches of poses from Python, the case study through C, and make regenerate."""
    batches = {}
    big = make_inputs(geo, py_module, args.batch, args.seed + 1) if args.batch else None
    for fn in BATCH_FUNCTIONS if args.batch else ():
        if fn not in all_kernels or fn not in [k.name for k in ks]:
            continue
        k = all_kernels[fn]
        log(f"Python batches of {args.batch} {fn}: {args.batch_passes} interleaved passes")
        methods = python_side.batch_methods(
            k, reference[fn], py_module, lib, python_side.batch_inputs(k, big, args.batch), tf
        )
        med, all_times, outs = python_side.time_batches(methods, args.batch_passes)
        ref = outs["ours (C via ctypes)"]
        batches[fn] = {
            m: {"seconds": med[m], "all": all_times[m], "max_difference": max_difference(ref, outs[m])} for m in methods
        }
    del big

    log("the 4001-step case study through C (ctypes, one call per step)")
    case = {}
    case_lib = pa.build_c(args.generated / "c" / f"{prefix}.c", "double", work / "src")
    for law in ("inverse", "transpose"):
        if f"cldk_step_{law}" in all_kernels:
            runs = [python_side.case_study(case_lib, prefix, law) for _ in range(5)]
            case[law] = {
                "ms": statistics.median(r[0] for r in runs) * 1e3,
                "wall_ms": statistics.median(r[1] for r in runs) * 1e3,
                "all_ms": [r[0] * 1e3 for r in runs],
                "final_error_mm": runs[0][2],
                "worst_status": runs[0][3],
            }

    log("make regenerate (python -m derive regenerate into the build folder): 3 runs into an empty folder")
    out = work / "regenerated"
    cold = []
    for _ in range(3):  # the figures drawn
        shutil.rmtree(out, ignore_errors=True)
        cold.append(time_regenerate(args.geometry, out, work / "phases-drawn.json"))
    log("make regenerate: 3 runs over its own output (the figures carried over)")
    warm = [time_regenerate(args.geometry, out, work / "phases-carried.json") for _ in range(3)]
    return batches, case, (cold, warm)


def summarise(raw: dict) -> dict:
    """Per function: median ns per variant, every pass, the fastest rival (by median), and each
    variant's ratio to it as the median of the per-pass ratios."""
    by = {}
    for b in raw["benches"]:
        by.setdefault(b["function"], {})[b["variant"]] = b["ns"]
    out = {}
    for fn, v in by.items():
        ns = {name: statistics.median(t) for name, t in v.items()}
        rivals_ = [name for name in v if name not in NOT_RIVALS]
        fastest = min(rivals_, key=lambda name: ns[name])
        out[fn] = {
            "ns": ns,
            "fastest": fastest,
            "ratio": {name: statistics.median(a / c for a, c in zip(t, v[fastest])) for name, t in v.items()},
            "passes": v,
        }
    return out


def max_difference(ref: list, other: list) -> float:
    """Largest |ref - other| over the outputs, relative to each output vector's max-norm."""
    worst = 0.0
    for r, o in zip(ref, other):
        r, o = np.reshape(r, (r.shape[0], -1)), np.reshape(o, (r.shape[0], -1))
        scale = np.max(np.abs(r), axis=1, keepdims=True)
        worst = max(worst, float(np.max(np.abs(r - o) / scale)))
    return worst


def time_regenerate(geometry_file: Path, out: Path, phases: Path) -> tuple[float, float, dict]:
    """(CPU seconds, wall seconds, the CPU seconds of each phase as ``--phases`` writes them) of
    `make regenerate GEOMETRY=... OUT=... PHASES=...`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(
        ["make", "-s", "regenerate", f"GEOMETRY={geometry_file}", f"OUT={out}", f"PHASES={phases}"],
        check=True,
        capture_output=True,
        cwd=pa.ROOT,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    record = json.loads(phases.read_text(encoding="utf-8"))
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, wall, record


def regenerate_runs(runs: list) -> dict:
    """The median CPU and wall seconds of ``time_regenerate`` runs, every run, and the phases of the
    run whose CPU seconds are the median."""
    cpu = statistics.median(r[0] for r in runs)
    middle = min(runs, key=lambda r: abs(r[0] - cpu))
    return {
        "cpu": cpu,
        "wall": statistics.median(r[1] for r in runs),
        "all": [r[:2] for r in runs],
        "figures": middle[2]["figures"],
        "phases": middle[2]["cpu_s"],
    }


def host_info(symforce_version: str) -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    first = lambda cmd: subprocess.run(cmd, capture_output=True, text=True).stdout.splitlines()[0]  # noqa: E731
    import casadi
    import sympy

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": os.getloadavg(),
        "gcc": first(["gcc", "--version"]),
        "gxx": first(["g++", "--version"]),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "casadi": casadi.__version__,
        "sympy": sympy.__version__,
        "symforce": symforce_version,
        "wrenfold": wrenfold_rival.version(),
        "eigen": _eigen_version(),
        "kernel": platform.release(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }


def _eigen_version() -> str:
    try:
        text = (harness.EIGEN_INCLUDE / "Eigen" / "src" / "Core" / "util" / "Macros.h").read_text()
    except OSError:
        return "unknown"
    v = {}
    for key in ("WORLD", "MAJOR", "MINOR"):
        for line in text.splitlines():
            if line.startswith(f"#define EIGEN_{key}_VERSION"):
                v[key] = line.split()[-1]
    return ".".join(v.get(k, "?") for k in ("WORLD", "MAJOR", "MINOR"))
