"""The whole benchmark run: inputs, rivals, builds, timings, agreement, targets, table.

Everything is measured in this one run on the same inputs; ratios are taken within a run,
pass by pass (the median of the per-pass ratios), so a machine shared with other work shifts
both sides of a ratio alike.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .. import geometry, kernels, lowering, model, runtime, verification
from ..backends.c import CPrinter
from ..backends.common import kernel_view
from . import harness, objcount, python_side, rivals

DEFAULT_FUNCTIONS = ("ik_p", "jinv", "jacobian", "cldk_step_inverse", "cldk_step_transpose")
BATCH_FUNCTIONS = ("jinv", "ik_p")
GENERATORS = ("ours", "casadi", "casadi_ir", "sympy")
# Ratio to CasADi at -O2 (upper bounds), from the issue.
TARGETS = {"cldk_step_inverse": 0.7, "cldk_step_transpose": 0.75, "jinv": 0.8, "ik_p": 1.0}
REGENERATE_LIMIT_S, CASE_STUDY_LIMIT_MS = 10.0, 20.0


def _parser():
    ap = argparse.ArgumentParser(prog="python -m derive.bench", description=(
        "Time our generated C against CasADi's generated C and SymPy's cse+ccode on the same random workspace "
        "inputs, batches of poses from Python, the paper's 4001-step case study through C, and make regenerate; "
        "print a markdown table and check the targets."))
    ap.add_argument("--geometry", type=Path, default=geometry.DEFAULT_GEOMETRY, metavar="FILE")
    ap.add_argument("--generated", type=Path, default=Path("generated"), metavar="DIR",
                    help="the generated folder to time (default: generated)")
    ap.add_argument("--out", type=Path, default=Path("build") / "bench", metavar="DIR",
                    help="build folder; results.md and results.json are written there (default: build/bench)")
    ap.add_argument("--functions", nargs="+", default=list(DEFAULT_FUNCTIONS), metavar="NAME")
    ap.add_argument("--points", type=int, default=1024, help="input poses in the C harness (default: 1024)")
    ap.add_argument("--passes", type=int, default=31, help="interleaved C timing passes (default: 31, at least 5)")
    ap.add_argument("--target-ms", type=float, default=2.0, help="length of one C timing (default: 2 ms)")
    ap.add_argument("--batch", type=int, default=10**6, help="poses per Python batch (default: 10^6)")
    ap.add_argument("--batch-passes", type=int, default=5, help="interleaved Python batch passes (default: 5)")
    ap.add_argument("--seed", type=int, default=20261213)
    ap.add_argument("--c-only", action="store_true",
                    help="only the C timings, op counts and agreement (no batches, case study or regenerate)")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.passes < 5 or args.batch_passes < 1:
        print("error: --passes must be at least 5", file=sys.stderr)
        return 2
    t_start = time.perf_counter()
    results = run(args)
    text = table(results)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.md").write_text(text)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(text)
    print(f"(bench took {time.perf_counter() - t_start:.0f} s; written to {args.out}/results.md and results.json)")
    return 0


def log(msg):
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def make_inputs(geo, py_module, n: int, seed: int) -> dict:
    """Random poses inside the workspace with CLDK and statics inputs: q_d = q(p) + offset."""
    raw = verification.random_inputs(geo, n, seed, spill=0.0)
    q = py_module.ik_p(raw["p"])
    return {"x": raw["x"], "p": raw["p"], "tau": raw["tau"], "qd": q + raw["qd_offset"], "qd_dot": raw["qd_dot"],
            "K": raw["K"], "dt": raw["dt"]}


def run(args) -> dict:
    geo = geometry.load(args.geometry)
    prefix = geo.name
    deriv = model.derive(geo)
    all_kernels = {k.name: k for k in kernels.build(deriv)}
    missing = [f for f in args.functions if f not in all_kernels]
    if missing:
        log(f"skipping functions this generator does not have: {', '.join(missing)}")
    ks = [all_kernels[f] for f in args.functions if f in all_kernels]
    manifest = json.loads((args.generated / "manifest.json").read_text())
    if manifest["geometry"]["sha256"] != geo.sha256:
        raise SystemExit(f"error: {args.generated}/ was generated from another geometry than {args.geometry} "
                         "(run make regenerate first)")
    py_module = runtime.load_python(args.generated, prefix)

    log("generating the rivals")
    # CasADi and SymPy get the model's formulation (J^-1 = J_A^-1 T_A entry by entry, trig-free);
    # casadi_ir gets exactly our kernels' expressions, to separate formulation from code generation
    reference = {k.name: k for k in kernels.build(deriv, structured=False)}
    gen_time, ir_ops, casadi_sizes = {}, {}, {}
    rival_src = {"casadi": {}, "casadi_ir": {}, "sympy": {}}
    printer = CPrinter(prefix)
    for k in ks:
        t0 = time.perf_counter()
        low = lowering.lower(k)
        kernel_view(low, printer)
        gen_time[("ours", k.name)] = time.perf_counter() - t0
        ir_ops[k.name] = dict(low.ops)
        made = {"sympy": rivals.sympy_rival(reference[k.name])}
        made["casadi"], casadi_sizes[("casadi", k.name)] = rivals.casadi_rival(reference[k.name])
        made["casadi_ir"], casadi_sizes[("casadi_ir", k.name)] = rivals.casadi_rival(k, "casadi_ir")
        for gen, rv in made.items():
            rival_src[gen][k.name] = rv
            gen_time[(gen, k.name)] = rv.seconds

    inputs = make_inputs(geo, py_module, args.points, args.seed)
    src = harness.write_sources(args.out / "src", prefix, args.generated / "c", ks, rival_src, casadi_sizes, inputs)
    log("compiling (-O2, -O3 -march=native, shared -O2)")
    builds = {flags: harness.build(src, flags) for flags in harness.FLAG_SETS}
    shared = harness.build(src, "-O2", shared=True)

    timing = {}
    for flags, b in builds.items():
        log(f"timing C at {flags}: {args.passes} interleaved passes of {len(ks) * len(harness.VARIANTS)} timings")
        timing[flags] = summarise(harness.run_timing(b, src.inputs, args.passes, args.target_ms))

    log("op counts from the -O2 objects; agreement between generators")
    obj_ops = {}
    for k in ks:
        for gen in GENERATORS:
            symbol = f"{prefix}_{k.name}" if gen == "ours" else f"{gen}_{k.name}"
            obj = next(o for o in builds["-O2"].objects[gen] if len(builds["-O2"].objects[gen]) == 1 or o.stem == symbol)
            obj_ops[(gen, k.name)] = dict(objcount.count(obj, symbol))
    lib = harness.BatchLibrary(shared.executable, ks)
    agreement = {}
    for k in ks:
        args_k = {a.name: inputs[a.name].reshape(args.points, -1) for a in k.inputs}
        ref, status = lib("ours", k.name, args_k)
        assert np.all(status <= 1), f"{k.name}: our kernel refused a workspace input"
        for gen in GENERATORS[1:]:
            agreement[(gen, k.name)] = max_difference(ref, lib(gen, k.name, args_k)[0])

    batches, case, regen = {}, {}, [(float("nan"), float("nan"))]
    if not args.c_only:
        batches, case, regen = python_runs(args, geo, prefix, all_kernels, reference, ks, py_module, lib, src)
    return {
        "machine": machine(), "geometry": str(args.geometry), "points": args.points, "passes": args.passes,
        "batch": args.batch, "batch_passes": args.batch_passes, "functions": [k.name for k in ks],
        "timing": timing, "ir_ops": ir_ops,
        "object_ops": {f"{g}/{f}": v for (g, f), v in obj_ops.items()},
        "generation_s": {f"{g}/{f}": v for (g, f), v in gen_time.items()},
        "agreement": {f"{g}/{f}": v for (g, f), v in agreement.items()},
        "batches": batches, "case_study": case,
        "regenerate_s": {"cpu": statistics.median(r[0] for r in regen), "wall": statistics.median(r[1] for r in regen),
                         "all": regen},
    }


def python_runs(args, geo, prefix, all_kernels, reference, ks, py_module, lib, src):
    """Batches of poses from Python, the case study through C, and make regenerate."""
    batches = {}
    big = make_inputs(geo, py_module, args.batch, args.seed + 1) if args.batch else None
    for fn in BATCH_FUNCTIONS if args.batch else ():
        if fn not in all_kernels or fn not in [k.name for k in ks]:
            continue
        k = all_kernels[fn]
        log(f"Python batches of {args.batch} {fn}: {args.batch_passes} interleaved passes")
        methods = python_side.batch_methods(k, reference[fn], py_module, lib,
                                            python_side.batch_inputs(k, big, args.batch))
        med, all_times, outs = python_side.time_batches(methods, args.batch_passes)
        ref = outs["ours (C via ctypes)"]
        batches[fn] = {m: {"seconds": med[m], "all": all_times[m], "max_difference": max_difference(ref, outs[m])}
                       for m in methods}
    del big

    log("the 4001-step case study through C (ctypes, one call per step)")
    case = {}
    case_lib = runtime.compile_library(args.generated / "c" / f"{prefix}.c", "double", src.folder)
    for law in ("inverse", "transpose"):
        if f"cldk_step_{law}" in all_kernels:
            runs = [python_side.case_study(case_lib, prefix, law) for _ in range(5)]
            case[law] = {"ms": statistics.median(r[0] for r in runs) * 1e3,
                         "wall_ms": statistics.median(r[1] for r in runs) * 1e3,
                         "all_ms": [r[0] * 1e3 for r in runs], "final_error_mm": runs[0][2], "worst_status": runs[0][3]}

    log("make regenerate (python -m derive regenerate into the build folder), 3 runs")
    regen = [time_regenerate(args.geometry, args.out / "regenerated") for _ in range(3)]
    return batches, case, regen


def summarise(raw: dict) -> dict:
    """Median ns per call per variant; ratios to CasADi as medians of per-pass ratios."""
    by = {}
    for b in raw["benches"]:
        by.setdefault(b["function"], {})[b["variant"]] = b["ns"]
    out = {}
    for fn, v in by.items():
        cas = v["casadi"]
        out[fn] = {
            "ns": {name: statistics.median(ns) for name, ns in v.items()},
            "spread": {name: (min(ns), max(ns)) for name, ns in v.items()},
            "ratio": {name: statistics.median(a / c for a, c in zip(ns, cas)) for name, ns in v.items()},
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


def time_regenerate(geometry_file: Path, out: Path) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of `make regenerate GEOMETRY=... OUT=...`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(["make", "-s", "regenerate", f"GEOMETRY={geometry_file}", f"OUT={out}"],
                   check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, wall


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    import casadi
    import sympy
    return {"cpu": cpu, "cores": os.cpu_count(), "load_average": os.getloadavg(), "gcc": gcc,
            "python": platform.python_version(), "numpy": np.__version__, "casadi": casadi.__version__,
            "sympy": sympy.__version__, "kernel": platform.release(),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}


# --- the table --------------------------------------------------------------------------------

def _fmt(x, digits=1):
    return f"{x:.{digits}f}"


GENERATOR_TITLES = {"ours": "ours", "casadi": "CasADi", "casadi_ir": "CasADi on our IR", "sympy": "SymPy cse+ccode"}


def _met(ok: bool) -> str:
    return "met" if ok else "MISSED"


def table(res: dict) -> str:
    m = res["machine"]
    lines = [f"### Benchmark results ({m['date']})", "",
             f"Machine: {m['cpu']}, {m['cores']} cores (KVM guest, shared: load average at the start "
             f"{', '.join(f'{x:.2f}' for x in m['load_average'])}); {m['gcc']}; Python {m['python']}, numpy "
             f"{m['numpy']}, CasADi {m['casadi']}, SymPy {m['sympy']}.", "",
             f"C: {res['points']} random workspace poses, {res['passes']} interleaved passes, median of the thread's "
             "CPU time per call; a ratio is the median of the per-pass ratios to CasADi. CasADi and SymPy are given "
             "the model's J^-1 = J_A^-1 T_A rewritten trig-free (what a user would write); *CasADi on our IR* is "
             "given exactly our kernels' expressions. `floor`: an empty kernel with the same signature (ours / "
             "CasADi's calling convention).", ""]
    for flags, t in res["timing"].items():
        lines += [f"#### C at `{flags}`: ns per call (ratio to CasADi)", "",
                  "| function | ours | CasADi | CasADi on our IR | SymPy cse+ccode | floor | target |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | --- |"]
        for fn, v in t.items():
            ns, ra = v["ns"], v["ratio"]
            target = ""
            if flags == "-O2" and fn in TARGETS:
                target = f"<= {TARGETS[fn]}: {_met(ra['ours'] <= TARGETS[fn])}"
            cells = " | ".join(f"{ns[g]:.1f} ({ra[g]:.2f})" for g in GENERATORS)
            lines.append(f"| `{fn}` | {cells} | {ns['empty']:.1f} / {ns['empty_casadi']:.1f} | {target} |")
        lines.append("")
    lines += ["#### Operations, generation time, agreement", "",
              "Object-file counts are instructions in the `-O2` object (add = add/sub, an fma counts as both; "
              "`libm` = calls left, e.g. sqrt's errno fallback, pow). Ours include the status checks, which the "
              "rivals do not have. IR: our counts before the compiler (manifest.json). Max difference: largest "
              "|ours - other| over the outputs, relative to the output's max-norm, on the C harness inputs.", "",
              "| function | generator | add | mul | div | sqrt | libm calls | IR add/mul/div/sqrt | generation (ms) "
              "| max difference to ours |",
              "| --- | --- | ---: | ---: | ---: | ---: | --- | --- | ---: | ---: |"]
    for fn in res["functions"]:
        for gen in GENERATORS:
            o = res["object_ops"][f"{gen}/{fn}"]
            calls = ", ".join(f"{k[5:]} {v}" for k, v in sorted(o.items()) if k.startswith("call:"))
            ir = res["ir_ops"][fn] if gen == "ours" else None
            irs = f"{ir.get('add', 0)}/{ir.get('mul', 0)}/{ir.get('div', 0)}/{ir.get('sqrt', 0)}" if ir else ""
            diff = "" if gen == "ours" else f"{res['agreement'][f'{gen}/{fn}']:.1e}"
            lines.append(f"| `{fn}` | {GENERATOR_TITLES[gen]} | {o.get('add', 0)} | {o.get('mul', 0)} | "
                         f"{o.get('div', 0)} | {o.get('sqrt', 0)} | {o.get('libm', 0)}{' (' + calls + ')' if calls else ''}"
                         f" | {irs} | {res['generation_s'][f'{gen}/{fn}'] * 1e3:.0f} | {diff} |")
    lines.append("")
    if res["batches"]:
        lines += [f"#### Python batches of {res['batch']} poses ({res['batch_passes']} interleaved passes, median CPU "
                  "time)", "",
                  "| function | method | ms per batch | ns per pose | vs Function.map | max difference to ours (C) |",
                  "| --- | --- | ---: | ---: | ---: | ---: |"]
        for fn, methods in res["batches"].items():
            ref = methods["CasADi Function.map"]["seconds"]
            for meth, v in methods.items():
                lines.append(f"| `{fn}` | {meth} | {v['seconds'] * 1e3:.0f} | {v['seconds'] / res['batch'] * 1e9:.0f} | "
                             f"{v['seconds'] / ref:.2f} | {v['max_difference']:.1e} |")
        lines.append("")
    lines += ["#### Targets", "", "| measure | target | measured | |", "| --- | --- | ---: | --- |"]
    t2 = res["timing"].get("-O2", {})
    for fn, lim in TARGETS.items():
        if fn in t2:
            r, r_ir = t2[fn]["ratio"]["ours"], t2[fn]["ratio"]["ours"] / t2[fn]["ratio"]["casadi_ir"]
            lines.append(f"| `{fn}` at -O2, ratio to CasADi (to CasADi on our IR: {r_ir:.2f}) | <= {lim} | {r:.2f} | "
                         f"{_met(r <= lim)} |")
    if "jinv" in res["batches"]:
        b = res["batches"]["jinv"]
        fastest_map = min(v["seconds"] for meth, v in b.items() if meth.startswith("CasADi"))
        for meth in ("ours (C via ctypes)", "ours (numpy)"):
            r = b[meth]["seconds"] / fastest_map
            lines.append(f"| Python batch of {res['batch']} `jinv`, {meth} / the faster Function.map | <= 1 | {r:.2f} | "
                         f"{_met(r <= 1)} |")
    rg = res["regenerate_s"]
    if rg["cpu"] == rg["cpu"]:
        lines.append(f"| `make regenerate` (default geometry; median of 3, CPU time; wall {rg['wall']:.1f} s) | "
                     f"< {REGENERATE_LIMIT_S:.0f} s | {rg['cpu']:.1f} s | {_met(rg['cpu'] < REGENERATE_LIMIT_S)} |")
    for law, c in res["case_study"].items():
        lines.append(f"| 4001-step case study, `cldk_step_{law}` from Python, one ctypes call per step (median of 5, "
                     f"CPU time; wall {c['wall_ms']:.1f} ms) | < {CASE_STUDY_LIMIT_MS:.0f} ms | {c['ms']:.1f} ms | "
                     f"{_met(c['ms'] < CASE_STUDY_LIMIT_MS)} |")
    lines.append("")
    return "\n".join(lines)
