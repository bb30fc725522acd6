"""Firmware checks of the generated C: cross-builds, binary check, size and stack table, on-target
tests under QEMU, sanitizers, libFuzzer, cppcheck, the CLDK case study in float and double.

    python tests/firmware/firmware.py {build,emulate,sanitize,fuzz,cppcheck,misra,cldk,servo,accuracy,all} [--seconds S]
        [--geometry FILE --generated DIR]

--geometry and --generated run the steps on another geometry's generated C (a whole machine's,
with the tool kernels: build/firmware-<DIR name>/ holds its harness); cldk, servo and accuracy
are the default geometry's.

Each step prints its table and exits 1 when a check fails.  When a tool is missing the step is
skipped with exit status 77, except under CI (CI=true), where a missing tool is a failure: CI
must never pass by skipping.  Everything is written under build/firmware/; the numbers of the
last run are collected in build/firmware/results.json (the README quotes them).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

import harness  # noqa: E402
from derive import geometry, runtime, verification  # noqa: E402

BUILD = ROOT / "build" / "firmware"
GENERATED_C = ROOT / "generated" / "c"
GEOMETRY = geometry.DEFAULT_GEOMETRY


def configure(geometry_file: Path, generated: Path) -> None:
    """Run the steps on ``generated`` (made from ``geometry_file``) instead of generated/."""
    global BUILD, GENERATED_C, GEOMETRY
    GEOMETRY = Path(geometry_file)
    GENERATED_C = Path(generated).resolve() / "c"
    if GENERATED_C != (ROOT / "generated" / "c"):
        BUILD = ROOT / "build" / f"firmware-{Path(generated).resolve().name}"
STRICT = runtime.STRICT_FLAGS
EXIT_SKIPPED = 77
QEMU_TIMEOUT_S = 60

# Stack budget per public function (bytes): its worst call chain inside the generated code, each
# frame as -fstack-usage reports it, the chain from -fcallgraph-info (dk_newton calls ik_p and
# jacobian); every frame must be static (fixed size).  Leaves room in a 2 KiB RTOS task stack for
# the caller and for libm's trig, which comes on top.
STACK_BUDGET = {"m4f": 384, "m7": 768}
# -fno-math-errno lets sqrtf/sqrt become one vsqrt instruction (the kernels test the argument
# before every square root, so errno could never be set anyway).  No loops today, but a zeroing
# loop must never turn into a memset call.
FIRMWARE_FLAGS = ["-O2", "-fno-math-errno", "-fno-tree-loop-distribute-patterns", "-ffunction-sections",
                  "-fdata-sections", "-fstack-usage", "-fcallgraph-info=su"]
# The only library calls a kernel object may make: trig where the formulation needs it (x-kernels).
ALLOWED_CALLS = {"float": {"sinf", "cosf", "atan2f"}, "double": {"sin", "cos", "atan2"}}


@dataclass(frozen=True)
class Target:
    key: str
    cpu: str
    precision: str
    flags: tuple
    machine: str


TARGETS = {
    "m4f": Target("m4f", "Cortex-M4F", "float",
                  ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"), "mps2-an386"),
    "m7": Target("m7", "Cortex-M7", "double",
                 ("-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16"), "mps2-an500"),
}


class ToolMissing(RuntimeError):
    pass


class CheckFailed(RuntimeError):
    pass


def need(*tools: str) -> None:
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        raise ToolMissing(f"missing tools: {', '.join(missing)} (see .ci/run for the apt packages)")


def run(cmd, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)


def must(cmd, what: str, **kw) -> subprocess.CompletedProcess:
    res = run(cmd, **kw)
    if res.returncode != 0:
        raise CheckFailed(f"{what} failed ({res.returncode}):\n$ {' '.join(map(str, cmd))}\n{res.stdout}{res.stderr}")
    return res


def name() -> str:
    return geometry.load(GEOMETRY).name


def source() -> Path:
    return GENERATED_C / f"{name()}.c"


def precision_define(precision: str) -> list[str]:
    return [f"-D{name().upper()}_USE_FLOAT"] if precision == "float" else []


def ensure_harness() -> None:
    """The call table, vectors and seeds, regenerated when the generated C or the harness changed."""
    stamp = BUILD / "harness_calls.h"
    inputs = [source(), HERE / "harness.py", *(ROOT / "derive" / "verification").glob("*.py"),
              *(ROOT / "derive" / "kernels").glob("*.py")]
    if stamp.exists() and all(stamp.stat().st_mtime >= p.stat().st_mtime for p in inputs):
        return
    harness.write(BUILD, GEOMETRY, generated=GENERATED_C.parent)


def record(key: str, value) -> None:
    path = BUILD / "results.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data[key] = value
    BUILD.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


# --- cross-builds, binary check, size and stack table ---------------------------------------

def cross_compile(t: Target, src: Path, out: Path, extra=()) -> None:
    must(["arm-none-eabi-gcc", *t.flags, *STRICT, *FIRMWARE_FLAGS, *precision_define(t.precision), *extra,
          "-c", src, "-o", out], f"{t.cpu} build of {src.name}", cwd=out.parent)


def undefined_symbols(obj: Path) -> set[str]:
    res = must(["arm-none-eabi-nm", "-u", obj], "nm")
    return {line.split()[-1] for line in res.stdout.splitlines() if line.strip()}


def binary_problems(t: Target, obj: Path) -> list[str]:
    """Calls a kernel object must not make: soft-float or double helpers, libm beyond trig."""
    problems = []
    for sym in sorted(undefined_symbols(obj)):
        if sym.startswith("__aeabi_d") or sym == "__aeabi_f2d":
            problems.append(f"{sym}: double-precision helper")
        elif sym.startswith("__aeabi_f") or sym.startswith("__aeabi_"):
            problems.append(f"{sym}: soft-float or runtime helper")
        elif sym not in ALLOWED_CALLS[t.precision]:
            problems.append(f"{sym}: call not allowed in a {t.precision} kernel (expected one of "
                            f"{', '.join(sorted(ALLOWED_CALLS[t.precision]))})")
    return problems


def function_sizes(obj: Path, prefix: str) -> dict[str, int]:
    res = must(["arm-none-eabi-size", "-A", obj], "size")
    sizes = {}
    for line in res.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(f".text.{prefix}_"):
            sizes[parts[0][len(".text."):]] = int(parts[1])
    return sizes


def stack_usage(su: Path) -> dict[str, tuple[int, str]]:
    usage = {}
    for line in su.read_text().splitlines():
        where, size, kind = line.rsplit("\t", 2)
        usage[where.rsplit(":", 1)[-1]] = (int(size), kind)
    return usage


def call_graph(ci: Path) -> dict[str, list[str]]:
    """caller -> callees, from gcc's -fcallgraph-info (VCG) file."""
    graph: dict[str, list[str]] = {}
    for m in re.finditer(r'edge: \{ sourcename: "(\w+)" targetname: "(\w+)"', ci.read_text()):
        graph.setdefault(m.group(1), []).append(m.group(2))
    return graph


def chain_stack(fn: str, frames: dict, graph: dict, seen=()) -> int:
    """The frame of ``fn`` plus the deepest chain of the generated functions it calls (library
    calls excluded); recursion would make the stack unbounded and is an error."""
    if fn in seen:
        raise CheckFailed(f"recursion through {fn}: the stack is unbounded")
    callees = [g for g in graph.get(fn, []) if g in frames]
    return frames[fn][0] + max((chain_stack(g, frames, graph, (*seen, fn)) for g in callees), default=0)


def build() -> bool:
    need("arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-size")
    BUILD.mkdir(parents=True, exist_ok=True)
    prefix = name()
    ok = True
    table = {}
    for t in TARGETS.values():
        obj = BUILD / f"{prefix}_{t.key}.o"
        cross_compile(t, source(), obj)
        problems = binary_problems(t, obj)
        calls = sorted(undefined_symbols(obj))
        print(f"{t.cpu} ({t.precision}): {obj.name} built with -Werror; library calls: {', '.join(calls) or 'none'}")
        for p in problems:
            print(f"  FAIL binary check: {p}")
        ok &= not problems
        sizes, stack = function_sizes(obj, prefix), stack_usage(obj.with_suffix(".su"))
        graph = call_graph(obj.with_suffix(".ci"))
        table[t.key] = {"cpu": t.cpu, "precision": t.precision, "calls": calls, "problems": problems,
                        "budget": STACK_BUDGET[t.key], "functions": {}}
        for fn in sorted(set(sizes) | set(stack), key=lambda f: list(stack).index(f) if f in stack else 99):
            st, kind = stack.get(fn, (-1, "missing"))
            chain = chain_stack(fn, stack, graph) if fn in stack else -1
            over = chain > STACK_BUDGET[t.key] or kind != "static"
            table[t.key]["functions"][fn] = {"text": sizes.get(fn, 0), "stack": st, "kind": kind, "chain": chain,
                                             "calls": sorted(set(graph.get(fn, [])))}
            ok &= not over
    print_table(table)
    record("firmware", table)
    return ok


def print_table(table: dict) -> None:
    keys = list(table)
    fns = list(next(iter(table.values()))["functions"])
    head = "| function | " + " | ".join(f"{table[k]['cpu']} {table[k]['precision']}: text (B) | frame (B) | "
                                     f"worst chain (B)" for k in keys) + " |"
    print(head)
    print("|" + "---|" * (1 + 3 * len(keys)))
    for fn in fns:
        cells = []
        for k in keys:
            f = table[k]["functions"].get(fn, {"text": 0, "stack": -1, "kind": "missing", "chain": -1})
            flag = "" if f["chain"] <= table[k]["budget"] and f["kind"] == "static" else f" OVER ({f['kind']})"
            cells += [str(f["text"]), str(f["stack"]), f"{f['chain']}{flag}"]
        print(f"| `{fn}` | " + " | ".join(cells) + " |")
    totals = [str(sum(f["text"] for f in table[k]["functions"].values())) for k in keys]
    print("| total (budget) | " + " | ".join(f"{t} | | ({table[k]['budget']})" for t, k in zip(totals, keys)) + " |")


# --- on-target tests under QEMU --------------------------------------------------------------

def target_image(t: Target, program: Path, out: Path, extra=()) -> Path:
    ensure_harness()
    must(["arm-none-eabi-gcc", *t.flags, *STRICT, *FIRMWARE_FLAGS, *precision_define(t.precision),
          f"-I{BUILD}", f"-I{GENERATED_C}", f"-I{HERE}", *extra, program, HERE / "startup.c", source(),
          "--specs=rdimon.specs", "-nostartfiles", "-T", HERE / "link.ld", "-Wl,--gc-sections", "-lm", "-o", out],
         f"{t.cpu} image {out.name}", cwd=BUILD)
    return out


def qemu(t: Target, elf: Path, args=()) -> subprocess.CompletedProcess:
    cmd = ["timeout", str(QEMU_TIMEOUT_S), "qemu-system-arm", "-M", t.machine, "-nographic", "-monitor", "none",
           "-serial", "none", "-semihosting-config", "enable=on,target=native", "-kernel", elf]
    if args:
        cmd += ["-append", " ".join(args)]
    return run(cmd)


def emulate() -> bool:
    need("arm-none-eabi-gcc", "qemu-system-arm", "timeout")
    ok, summary = True, {}
    for t in TARGETS.values():
        elf = target_image(t, HERE / "target_test.c", BUILD / f"target_test_{t.key}.elf",
                           [f'-DVECTORS="vectors_{t.precision}.h"'])
        res = qemu(t, elf)
        print(f"== {t.cpu} ({t.precision}) under qemu-system-arm -M {t.machine}: exit {res.returncode}")
        print(res.stdout + res.stderr)
        summary[t.key] = parse_target_output(res.stdout) | {"exit": res.returncode}
        ok &= res.returncode == 0
    record("emulate", summary)
    return ok


def parse_target_output(text: str) -> dict:
    worst = {}
    for line in text.splitlines():
        m = re.match(r"^(\w+)\s+(\d+)\s+([\d.]+)\s+(ok|FAIL)$", line)
        if m:
            worst[m.group(1)] = float(m.group(3))
    m = re.search(r"(\d+) vectors, (\d+) failures", text)
    return {"max_err_u_kappa": worst, "vectors": int(m.group(1)) if m else 0,
            "failures": int(m.group(2)) if m else -1}


# --- host builds: sanitizers -------------------------------------------------------------------

SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g", "-O1"]


def host_program(program: Path, precision: str, out: Path, extra=(), cc="gcc", flags=()) -> Path:
    ensure_harness()
    must([cc, *STRICT, *flags, *precision_define(precision), f"-I{BUILD}", f"-I{GENERATED_C}", f"-I{HERE}", *extra,
          program, source(), "-lm", "-o", out], f"host build {out.name}")
    return out


def sanitize() -> bool:
    need("gcc")
    ok = True
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1", UBSAN_OPTIONS="print_stacktrace=1")
    for prec in ("double", "float"):
        progs = [
            (HERE / "target_test.c", [f'-DVECTORS="vectors_{prec}.h"'], []),
            (HERE / "cldk_case_study.c", [], []),
            (HERE / "servo_sim.c", [], [HERE / "servo_loop.c"]),
        ]
        for prog, defs, more in progs:
            exe = BUILD / f"asan_{prog.stem}_{prec}"
            host_program(prog, prec, exe, [*defs, *more], flags=SANITIZE)
            res = run([exe], env=env)
            status = "ok" if res.returncode == 0 else "FAIL"
            print(f"{status}  ASan+UBSan {prog.name} ({prec}): exit {res.returncode}")
            if res.returncode != 0:
                print(res.stdout[-3000:] + res.stderr[-3000:])
            ok &= res.returncode == 0
    return ok


# --- libFuzzer ---------------------------------------------------------------------------------

def fuzz(seconds: float) -> bool:
    need("clang")
    ensure_harness()
    ok, stats = True, {}
    per = max(1, int(seconds / 2))
    for prec in ("double", "float"):
        exe = BUILD / f"fuzz_{prec}"
        try:
            host_program(HERE / "fuzz_target.c", prec, exe, cc="clang",
                         flags=["-g", "-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all"])
        except CheckFailed as exc:
            if "libclang_rt" in str(exc) or "cannot find" in str(exc):
                raise ToolMissing(f"clang cannot link libFuzzer (install libclang-rt-14-dev): {exc}") from exc
            raise
        corpus = BUILD / f"corpus_{prec}"
        shutil.rmtree(corpus, ignore_errors=True)
        corpus.mkdir()
        artifacts = BUILD / f"fuzz_artifacts_{prec}"
        shutil.rmtree(artifacts, ignore_errors=True)
        artifacts.mkdir()
        res = run(["timeout", str(per + 60), exe, f"-max_total_time={per}", "-print_final_stats=1",
                   f"-dict={BUILD / f'fuzz_{prec}.dict'}", f"-artifact_prefix={artifacts}/", "-seed=1",
                   corpus, BUILD / f"seed_{prec}"])
        log = res.stdout + res.stderr
        execs = re.search(r"stat::number_of_executed_units:\s*(\d+)", log)
        corp = re.findall(r"corp: (\d+)/", log)
        cov = re.findall(r"cov: (\d+)", log)
        crashes = sorted(p.name for p in artifacts.iterdir())
        s = {"seconds": per, "executions": int(execs.group(1)) if execs else 0,
             "corpus_units": int(corp[-1]) if corp else 0, "coverage_edges": int(cov[-1]) if cov else 0, "seeds": len(list((BUILD / f"seed_{prec}").iterdir())),
             "new_units_written": len(list(corpus.iterdir())), "findings": crashes, "exit": res.returncode}
        stats[prec] = s
        print(f"{'ok' if res.returncode == 0 and not crashes else 'FAIL'}  libFuzzer {prec}: {s['executions']} executions "
              f"in {per} s, corpus {s['corpus_units']} units at the end ({s['seeds']} seeds in, {s['new_units_written']} "
              f"new inputs written), {s['coverage_edges']} edges covered, "
              f"findings: {', '.join(crashes) or 'none'}")
        if res.returncode != 0 or crashes:
            print("\n".join(l for l in log.splitlines() if not l.startswith("#"))[-4000:])
            ok = False
    record("fuzz", stats)
    return ok


# --- cppcheck ------------------------------------------------------------------------------------

def cppcheck() -> bool:
    need("cppcheck")
    ok = True
    # Without -D cppcheck checks every configuration of the #ifdefs: double and TRICEPT_USE_FLOAT.
    res = run(["cppcheck", "--std=c99", "--enable=warning,portability", "--error-exitcode=1", "--quiet",
               f"-I{GENERATED_C}", source()])
    print(f"{'ok' if res.returncode == 0 else 'FAIL'}  cppcheck --enable=warning,portability (double and float)"
          f"{': ' + res.stderr.strip() if res.stderr.strip() else ''}")
    ok &= res.returncode == 0
    return ok


def misra() -> bool:
    """The MISRA C:2012 addon: advisory only, never fails (Debian's cppcheck ships no rule texts,
    so findings are rule numbers).  One configuration: float differs only in the macros."""
    need("cppcheck")
    report = {}
    res = run(["cppcheck", "--std=c99", "--addon=misra", "--quiet", f"-U{name().upper()}_USE_FLOAT",
               f"-I{GENERATED_C}", source()])
    rules: dict[str, int] = {}
    for m in re.finditer(r"misra-c2012-(\d+\.\d+)", res.stderr):
        rules[m.group(1)] = rules.get(m.group(1), 0) + 1
    order = sorted(rules, key=lambda r: tuple(int(x) for x in r.split(".")))
    print("MISRA C:2012 addon (advisory): " + (", ".join(f"rule {r}: {rules[r]}" for r in order) or "no findings"))
    report["misra"] = {r: rules[r] for r in order}
    record("cppcheck", report)
    return True


# --- the CLDK case study in float and double -------------------------------------------------

def cldk() -> bool:
    """Final pose error float vs double at 4 s, and the steady-state floor (run to 30 s)."""
    need("gcc")
    import numpy as np

    py = runtime.import_python(ROOT / "generated" / "python" / f"{name()}.py")
    runs = {}
    for prec in ("double", "float"):
        exe = host_program(HERE / "cldk_case_study.c", prec, BUILD / f"cldk_case_study_{prec}", flags=["-O2"])
        for t_end in ("4", "30"):
            res = must([exe, t_end], "CLDK case study")
            for line in res.stdout.splitlines():
                parts = line.split()
                if parts[0] == "pose":
                    runs.setdefault((prec, t_end, parts[1]), []).append([float(v) for v in parts[2:]])
                elif parts[0] == "summary":
                    runs[(prec, t_end, parts[1], "summary")] = (float(parts[2]), float(parts[3]), int(parts[4]))
    qd_final = np.array([891.0, 838.0, 1337.0])
    out, ok = {}, True
    for law in ("inverse", "transpose"):
        exact = np.array(runs[("double", "30", "inverse")][-1][1:])      # converged: |e| ~ 1e-13 mm
        row = {}
        for prec in ("double", "float"):
            p4 = np.array(runs[(prec, "4", law)][-1][1:])
            tail = np.array([r[1:] for r in runs[(prec, "30", law)]])
            leg_floor = float(np.max(np.abs(py.ik_p(tail) - qd_final)))
            row[prec] = {
                "p_4s": p4.tolist(),
                "leg_error_4s_mm": float(np.max(np.abs(py.ik_p(p4) - qd_final))),
                "pose_error_4s_vs_exact_mm": float(np.max(np.abs(p4 - exact))),
                "floor_leg_error_mm": leg_floor,
                "floor_pose_error_vs_exact_mm": float(np.max(np.abs(tail - exact))),
                "max_tracking_error_moving_mm": runs[(prec, "4", law, "summary")][0],
                "max_tracking_error_after_2s_mm": runs[(prec, "4", law, "summary")][1],
                "steps_outside_workspace": runs[(prec, "4", law, "summary")][2],
            }
        row["float_vs_double_4s_mm"] = float(np.max(np.abs(np.array(row["float"]["p_4s"]) - np.array(row["double"]["p_4s"]))))
        out[law] = row
    out["exact_final_pose_mm"] = np.array(runs[("double", "30", "inverse")][-1][1:]).tolist()
    # Bound on the float floor: the float pose can stall where |dt v| < ulp(p)/2 and q(p) carries
    # the kernel's rounding (<= ERROR_GROWTH u |q|); mapped to the pose through ||J||_inf.
    J = py.jacobian(np.array(out["exact_final_pose_mm"]))
    u = verification.UNIT_ROUNDOFF["float"]
    leg_bound = verification.ERROR_GROWTH * u * float(np.max(qd_final))
    out["float_leg_floor_bound_mm"] = leg_bound
    print("| law | precision | pose at 4 s (mm) | leg error at 4 s (mm) | pose error vs exact at 4 s (mm) "
          "| steady-state leg error floor (mm) | steady-state pose error vs exact (mm) |")
    print("|---|---|---|---|---|---|---|")
    for law in ("inverse", "transpose"):
        for prec in ("double", "float"):
            r = out[law][prec]
            print(f"| {law} | {prec} | {', '.join(f'{v:.5f}' for v in r['p_4s'])} | {r['leg_error_4s_mm']:.2e} | "
                  f"{r['pose_error_4s_vs_exact_mm']:.2e} | {r['floor_leg_error_mm']:.2e} | "
                  f"{r['floor_pose_error_vs_exact_mm']:.2e} |")
        f, d = out[law]["float"], out[law]["double"]
        print(f"float vs double pose at 4 s, {law}: {out[law]['float_vs_double_4s_mm']:.2e} mm; largest |e| while "
              f"q_d moves (t < 2 s) {f['max_tracking_error_moving_mm']:.3g} mm float, "
              f"{d['max_tracking_error_moving_mm']:.3g} mm double; from the jump at 2 s on "
              f"{f['max_tracking_error_after_2s_mm']:.3g} / {d['max_tracking_error_after_2s_mm']:.3g} mm; "
              f"steps flagged OUTSIDE_WORKSPACE {f['steps_outside_workspace']} of 4000")
        fl = out[law]["float"]
        ok &= fl["floor_leg_error_mm"] <= leg_bound
    print(f"exact final pose (double, inverse law, 30 s): {out['exact_final_pose_mm']}; "
          f"float leg floor bound {leg_bound:.2e} mm; ||J||_inf there {float(np.max(np.sum(np.abs(J), axis=-1))):.3f}")
    ok &= out["inverse"]["double"]["floor_leg_error_mm"] < 1e-9
    record("cldk", out)
    return ok


# --- float accuracy per kernel -----------------------------------------------------------------

def accuracy(points: int = 1000) -> bool:
    """The host check's comparison with mpmath (derive/verification.py), C in float and double, plus the
    range of kappa = cond_inf(J^-1) over the same points for the kernels that invert J^-1."""
    need("gcc")
    import numpy as np

    from derive import kernels as K, model
    geo = geometry.load(geometry.DEFAULT_GEOMETRY)
    deriv = model.derive(geo)
    ks = K.build(deriv)
    results = verification.verify(ROOT / "generated", deriv, ks, n=points, languages=("c",))
    py = runtime.import_python(ROOT / "generated" / "python" / f"{geo.name}.py")
    p = verification.random_inputs(geo, points)["p"]
    Ji = py.jinv(p)
    kappa = np.linalg.norm(Ji, np.inf, axis=(-2, -1)) * np.linalg.norm(np.linalg.inv(Ji), np.inf, axis=(-2, -1))
    table = {}
    for r in results:
        table.setdefault(r.function, {})[r.precision] = {
            "u_kappa": r.max_error, "relative": r.max_relative_error, "passed": r.passed}
    print(f"{points} random points over the workspace widened by 5 %; kappa = cond_inf(J^-1) in "
          f"[{kappa.min():.2f}, {kappa.max():.2f}] (median {np.median(kappa):.2f})")
    print("| function | float: max err (u kappa) | float: max normwise relative error | "
          "double: max err (u kappa) | double: max normwise relative error |")
    print("|---|---|---|---|---|")
    for fn, row in table.items():
        f, d = row["float"], row["double"]
        print(f"| `{fn}` | {f['u_kappa']:.2f} | {f['relative']:.1e} | {d['u_kappa']:.2f} | {d['relative']:.1e} |")
    record("accuracy", {"points": points, "kappa": [float(kappa.min()), float(np.median(kappa)), float(kappa.max())],
                        "functions": table})
    return all(r.passed for r in results)


# --- the servo-loop example ------------------------------------------------------------------

def servo() -> bool:
    """The README's 1 kHz example: strict-flag builds for both targets, then run under QEMU (M4F)."""
    need("arm-none-eabi-gcc", "qemu-system-arm", "timeout")
    ok = True
    for t in TARGETS.values():
        cross_compile(t, HERE / "servo_loop.c", BUILD / f"servo_loop_{t.key}.o", [f"-I{GENERATED_C}"])
        elf = target_image(t, HERE / "servo_sim.c", BUILD / f"servo_{t.key}.elf", [HERE / "servo_loop.c"])
        res = qemu(t, elf)
        print(f"{'ok' if res.returncode == 0 else 'FAIL'}  servo loop example on {t.cpu} ({t.precision}): "
              f"exit {res.returncode}\n{res.stdout.strip()}")
        ok &= res.returncode == 0
    return ok


STEPS = {"build": build, "emulate": emulate, "sanitize": sanitize, "cppcheck": cppcheck, "cldk": cldk,
         "servo": servo, "accuracy": accuracy, "misra": misra}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("step", choices=[*STEPS, "fuzz", "all"])
    ap.add_argument("--seconds", type=float, default=60.0, help="total libFuzzer time, split over float and double")
    ap.add_argument("--geometry", type=Path, default=geometry.DEFAULT_GEOMETRY, metavar="FILE",
                    help="the geometry of --generated (default: the default geometry)")
    ap.add_argument("--generated", type=Path, default=ROOT / "generated", metavar="DIR",
                    help="the generated output folder whose C the steps check (default: generated/)")
    args = ap.parse_args(argv)
    configure(args.geometry, args.generated)
    steps = [*STEPS, "fuzz"] if args.step == "all" else [args.step]
    ci = os.environ.get("CI", "").lower() == "true"
    status = 0
    for step in steps:
        try:
            ok = fuzz(args.seconds) if step == "fuzz" else STEPS[step]()
        except ToolMissing as exc:
            if ci:
                print(f"FAIL {step}: {exc} (CI=true: tools must be installed)")
                status = 1
                continue
            print(f"skipped {step}: {exc}")
            status = status or EXIT_SKIPPED
            continue
        except CheckFailed as exc:
            print(f"FAIL {step}: {exc}")
            ok = False
        if not ok:
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
