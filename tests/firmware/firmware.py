"""Firmware checks of the generated C: cross-builds, binary check, size and stack table, on-target
tests under QEMU, sanitizers, libFuzzer, cppcheck with the MISRA C:2012 addon, C++ and CMake
consumers, the CLDK case study in float and double.

    python tests/firmware/firmware.py [--geometry FILE] [--out DIR] [--build DIR] STEP [--seconds S]
    STEP: build, emulate, sanitize, fuzz, cppcheck, cxx, cmake, cldk, servo, accuracy, all

Every step tests the generated folder DIR (default generated/: DIR/c/<name>.c, <name> the
geometry's name), which must have been generated from FILE (default the paper's HP1).  Each step
prints its table and exits 1 when a check fails.  When a tool is missing the step is skipped with
exit status 77, except under CI (CI=true), where a missing tool is a failure: CI must never pass
by skipping.  The paper's case study (cldk) and the servo example, whose encoders follow the
paper's trajectory, run for the paper's geometry only; for another one they are skipped (exit
77), also under CI, with the reason.  Everything is written under build/firmware/<name>/ (or
--build DIR); the numbers of the last run are collected in results.json there (docs/firmware.md quotes
them).
"""
from __future__ import annotations

import argparse
import hashlib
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
from derive.commands.common import default_out  # noqa: E402

BUILD_ROOT = ROOT / "build" / "firmware"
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


class NotApplicable(RuntimeError):
    """A step that does not apply to this geometry (the paper's case study on another machine)."""


@dataclass(frozen=True)
class Setup:
    """What the steps test: the folder ``out`` generated from ``geometry``."""

    geometry: Path
    out: Path
    name: str
    paper: bool              # the paper's machine: its case study and the servo example apply
    build_dir: Path | None = None

    @property
    def c_dir(self) -> Path:
        return self.out / "c"

    @property
    def source(self) -> Path:
        return self.c_dir / f"{self.name}.c"

    @property
    def header(self) -> Path:
        return self.c_dir / f"{self.name}.h"

    @property
    def build(self) -> Path:
        """Per geometry by default, so that two geometries never mix their harness files."""
        return self.build_dir or BUILD_ROOT / self.name


def configure(geometry_file: Path = geometry.DEFAULT_GEOMETRY, out: Path = ROOT / "generated",
              validate: bool = True, build: Path | None = None) -> Setup:
    """The setup for ``out`` generated from ``geometry_file``; with ``validate``, refuses a folder
    that lacks the C or was generated from another geometry (its manifest says which)."""
    geo = geometry.load(geometry_file)
    paper = geo.sha256 == geometry.load(geometry.DEFAULT_GEOMETRY).sha256
    setup = Setup(Path(geometry_file).resolve(), Path(out).resolve(), geo.name, paper,
                  Path(build).resolve() if build else None)
    if validate:
        regen = f"python -m derive regenerate --geometry {geometry_file} --out {out}"
        if not setup.source.is_file() or not setup.header.is_file():
            raise CheckFailed(f"{setup.source} or its header is missing: run {regen}")
        manifest = setup.out / "manifest.json"
        made = json.loads(manifest.read_text()).get("geometry", {}) if manifest.is_file() else {}
        if made.get("sha256") != geo.sha256:
            raise CheckFailed(f"{setup.out} was not generated from {geometry_file} "
                              f"(manifest.json: {made.get('file', 'missing')}): run {regen}")
    return setup


S = configure(validate=False)        # the paper's geometry in generated/; main() sets the one asked for


def precision_define(precision: str) -> list[str]:
    return [f"-D{S.name.upper()}_USE_FLOAT"] if precision == "float" else []


def ensure_harness() -> None:
    """The call table, vectors and seeds under S.build, rewritten unless they were made from the
    same geometry, generated C and harness code (a digest of all of them is kept beside)."""
    digest = hashlib.sha256()
    inputs = [S.geometry, S.source, S.header, HERE / "harness.py", *sorted((ROOT / "derive").rglob("*.py"))]
    for path in inputs:
        digest.update(path.read_bytes())
    key = digest.hexdigest()
    stamp = S.build / "harness.sha256"
    if stamp.is_file() and stamp.read_text() == key and (S.build / "harness_calls.h").is_file():
        return
    harness.write(S.build, S.geometry, c_dir=S.c_dir)
    stamp.write_text(key)


def record(key: str, value) -> None:
    path = S.build / "results.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data[key] = value
    S.build.mkdir(parents=True, exist_ok=True)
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
    S.build.mkdir(parents=True, exist_ok=True)
    prefix = S.name
    ok = True
    table = {}
    for t in TARGETS.values():
        obj = S.build / f"{prefix}_{t.key}.o"
        cross_compile(t, S.source, obj)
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
          f"-I{S.build}", f"-I{S.c_dir}", f"-I{HERE}", *extra, program, HERE / "startup.c", S.source,
          "--specs=rdimon.specs", "-nostartfiles", "-T", HERE / "link.ld", "-Wl,--gc-sections", "-lm", "-o", out],
         f"{t.cpu} image {out.name}", cwd=S.build)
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
        elf = target_image(t, HERE / "target_test.c", S.build / f"target_test_{t.key}.elf",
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
    must([cc, *STRICT, *flags, *precision_define(precision), f"-I{S.build}", f"-I{S.c_dir}", f"-I{HERE}", *extra,
          program, S.source, "-lm", "-o", out], f"host build {out.name}")
    return out


PAPER_ONLY = ("the paper's case study (its trajectory, and the prefix tricept_ in the C): "
              "run for the paper's geometry only")


def paper_only(step: str) -> None:
    if not S.paper:
        raise NotApplicable(f"{step}: {PAPER_ONLY}; {S.geometry.name} is another machine")


def sanitize() -> bool:
    need("gcc")
    ok = True
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1", UBSAN_OPTIONS="print_stacktrace=1")
    if not S.paper:
        print(f"skipped cldk_case_study.c and servo_sim.c: {PAPER_ONLY}")
    for prec in ("double", "float"):
        progs = [(HERE / "target_test.c", [f'-DVECTORS="vectors_{prec}.h"'], [])]
        if S.paper:
            progs += [(HERE / "cldk_case_study.c", [], []), (HERE / "servo_sim.c", [], [HERE / "servo_loop.c"])]
        for prog, defs, more in progs:
            exe = S.build / f"asan_{prog.stem}_{prec}"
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
        exe = S.build / f"fuzz_{prec}"
        try:
            host_program(HERE / "fuzz_target.c", prec, exe, cc="clang",
                         flags=["-g", "-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all"])
        except CheckFailed as exc:
            if "libclang_rt" in str(exc) or "cannot find" in str(exc):
                raise ToolMissing(f"clang cannot link libFuzzer (install libclang-rt-14-dev): {exc}") from exc
            raise
        corpus = S.build / f"corpus_{prec}"
        shutil.rmtree(corpus, ignore_errors=True)
        corpus.mkdir()
        artifacts = S.build / f"fuzz_artifacts_{prec}"
        shutil.rmtree(artifacts, ignore_errors=True)
        artifacts.mkdir()
        res = run(["timeout", str(per + 60), exe, f"-max_total_time={per}", "-print_final_stats=1",
                   f"-dict={S.build / f'fuzz_{prec}.dict'}", f"-artifact_prefix={artifacts}/", "-seed=1",
                   corpus, S.build / f"seed_{prec}"])
        log = res.stdout + res.stderr
        execs = re.search(r"stat::number_of_executed_units:\s*(\d+)", log)
        corp = re.findall(r"corp: (\d+)/", log)
        cov = re.findall(r"cov: (\d+)", log)
        crashes = sorted(p.name for p in artifacts.iterdir())
        s = {"seconds": per, "executions": int(execs.group(1)) if execs else 0,
             "corpus_units": int(corp[-1]) if corp else 0, "coverage_edges": int(cov[-1]) if cov else 0,
             "seeds": len(list((S.build / f"seed_{prec}").iterdir())),
             "new_units_written": len(list(corpus.iterdir())), "findings": crashes, "exit": res.returncode}
        stats[prec] = s
        print(f"{'ok' if res.returncode == 0 and not crashes else 'FAIL'}  libFuzzer {prec}: "
              f"{s['executions']} executions in {per} s, corpus {s['corpus_units']} units at the end "
              f"({s['seeds']} seeds in, {s['new_units_written']} new inputs written), "
              f"{s['coverage_edges']} edges covered, findings: {', '.join(crashes) or 'none'}")
        if res.returncode != 0 or crashes:
            print("\n".join(line for line in log.splitlines() if not line.startswith("#"))[-4000:])
            ok = False
    record("fuzz", stats)
    return ok


# --- cppcheck and the MISRA C:2012 addon -------------------------------------------------------

# The category of every MISRA C:2012 rule (first edition, with the rules of Amendments 1 and 2);
# Debian's cppcheck ships no rule texts, so its addon reports only the numbers.  A finding under a
# mandatory or required rule fails the step, and so does one under a rule missing here.
MISRA_MANDATORY = {"9.1", "12.5", "13.6", "17.3", "17.4", "17.6", "19.1", "21.13", "21.17", "21.18",
                   "21.19", "21.20", "22.2", "22.4", "22.5", "22.6"}
MISRA_ADVISORY = {"1.2", "2.3", "2.4", "2.5", "2.6", "2.7", "4.2", "5.9", "8.7", "8.9", "8.11", "8.13",
                  "10.5", "11.4", "11.5", "12.1", "12.3", "12.4", "13.3", "13.4", "15.1", "15.4", "15.5",
                  "17.5", "17.8", "18.4", "18.5", "19.2", "20.1", "20.5", "20.10", "21.12"}
MISRA_RULES = {
    1: 4, 2: 7, 3: 2, 4: 2, 5: 9, 6: 2, 7: 4, 8: 14, 9: 5, 10: 8, 11: 9, 12: 5, 13: 6, 14: 4, 15: 7,
    16: 7, 17: 8, 18: 8, 19: 2, 20: 14, 21: 21, 22: 10,
}   # rules per section; every rule neither mandatory nor advisory is required
MISRA_CATEGORY = {f"{sec}.{n}": ("mandatory" if f"{sec}.{n}" in MISRA_MANDATORY else
                                 "advisory" if f"{sec}.{n}" in MISRA_ADVISORY else "required")
                  for sec, count in MISRA_RULES.items() for n in range(1, count + 1)}
CPPCHECK_TEMPLATE = "{file}:{line}:{column}:{severity}:{id}:{message}"


def misra_category(rule: str) -> str:
    """mandatory, required or advisory; "unknown" for a number MISRA C:2012 does not have."""
    return MISRA_CATEGORY.get(rule, "unknown")


def cppcheck() -> bool:
    """One cppcheck run over every configuration of the #ifdefs (double and <NAME>_USE_FLOAT):
    --enable=warning,portability must find nothing, and the MISRA C:2012 addon nothing under a
    mandatory or required rule.  The advisory findings are counted per rule (docs/firmware.md lists
    them with their reasons; tests/test_firmware.py keeps their exact set)."""
    need("cppcheck")
    # the addon writes <source>.dump beside the source: analyse a copy, never the folder tested
    work = S.build / "cppcheck"
    work.mkdir(parents=True, exist_ok=True)
    for f in (S.source, S.header):
        shutil.copyfile(f, work / f.name)
    res = run(["cppcheck", "--std=c99", "--enable=warning,portability", "--addon=misra", "--quiet",
               f"--template={CPPCHECK_TEMPLATE}", f"-I{work}", work / S.source.name])
    warnings, rules, failing, other = [], {}, [], []
    for line in (res.stdout + res.stderr).splitlines():
        parts = line.split(":", 5)
        if len(parts) < 6 or not parts[1].isdigit():
            if line.strip():
                other.append(line)
            continue
        m = re.fullmatch(r"misra-c2012-(\d+\.\d+)", parts[4])
        if not m:
            warnings.append(line)
            continue
        rule = m.group(1)
        rules[rule] = rules.get(rule, 0) + 1
        if misra_category(rule) != "advisory":
            failing.append(f"{line} [rule {rule}: {misra_category(rule)}]")
    ok = not warnings and not failing and not other and res.returncode == 0
    print(f"{'ok' if not warnings else 'FAIL'}  cppcheck --enable=warning,portability (double and float)"
          + "".join(f"\n  {w}" for w in warnings))
    order = sorted(rules, key=lambda r: tuple(int(x) for x in r.split(".")))
    by_cat = {c: {r: rules[r] for r in order if misra_category(r) == c}
              for c in ("mandatory", "required", "advisory", "unknown")}
    print(f"{'ok' if not failing else 'FAIL'}  MISRA C:2012 addon, mandatory and required rules: "
          + (", ".join(f"rule {r}: {n}" for c in ("mandatory", "required", "unknown")
                       for r, n in by_cat[c].items()) or "no findings")
          + "".join(f"\n  {f}" for f in failing[:40]))
    print("MISRA C:2012 addon, advisory rules: "
          + (", ".join(f"rule {r}: {n}" for r, n in by_cat["advisory"].items()) or "no findings"))
    if other or res.returncode != 0:
        print(f"FAIL  cppcheck exit {res.returncode}, unexpected output:\n" + "\n".join(other[-20:]))
    record("cppcheck", {"warnings": warnings, "misra": {c: by_cat[c] for c in by_cat if by_cat[c]}})
    return ok


# --- the CLDK case study in float and double -------------------------------------------------

def cldk() -> bool:
    """Final pose error float vs double at 4 s, and the steady-state floor (run to 30 s)."""
    paper_only("cldk")
    need("gcc")
    import numpy as np

    py = runtime.import_python(S.out / "python" / f"{S.name}.py")
    runs = {}
    for prec in ("double", "float"):
        exe = host_program(HERE / "cldk_case_study.c", prec, S.build / f"cldk_case_study_{prec}", flags=["-O2"])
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
        p_float, p_double = np.array(row["float"]["p_4s"]), np.array(row["double"]["p_4s"])
        row["float_vs_double_4s_mm"] = float(np.max(np.abs(p_float - p_double)))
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
    geo = geometry.load(S.geometry)
    deriv = model.derive(geo)
    ks = K.build(deriv)
    results = verification.verify(S.out, deriv, ks, n=points, languages=("c",))
    py = runtime.import_python(S.out / "python" / f"{geo.name}.py")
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
    """The 1 kHz example of docs/firmware.md: strict-flag builds for both targets, then run under QEMU."""
    paper_only("servo")
    need("arm-none-eabi-gcc", "qemu-system-arm", "timeout")
    ok = True
    for t in TARGETS.values():
        cross_compile(t, HERE / "servo_loop.c", S.build / f"servo_loop_{t.key}.o", [f"-I{S.c_dir}"])
        elf = target_image(t, HERE / "servo_sim.c", S.build / f"servo_{t.key}.elf", [HERE / "servo_loop.c"])
        res = qemu(t, elf)
        print(f"{'ok' if res.returncode == 0 else 'FAIL'}  servo loop example on {t.cpu} ({t.precision}): "
              f"exit {res.returncode}\n{res.stdout.strip()}")
        ok &= res.returncode == 0
    return ok


# --- C++ and CMake consumers ------------------------------------------------------------------

CXX_FLAGS = ["-std=c++17", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
CMAKE_CONSUMER = ROOT / "tests" / "cmake_consumer"
ARM_TOOLCHAIN = HERE / "arm-none-eabi.cmake"


def cxx() -> bool:
    """A C++17 program that includes the generated header (through the call table) and calls every
    public function, linked with g++ against <name>.o compiled by gcc as C99: it links only if the
    header's extern "C" guards are right.  It runs every test vector, double and float."""
    need("gcc", "g++")
    ensure_harness()
    ok = True
    for prec in ("double", "float"):
        c_obj = S.build / f"cxx_{S.name}_{prec}.o"
        must(["gcc", *STRICT, "-O2", *precision_define(prec), "-c", S.source, "-o", c_obj], f"gcc {S.source.name}")
        cxx_obj = S.build / f"cxx_consumer_{prec}.o"
        must(["g++", *CXX_FLAGS, "-O2", *precision_define(prec), f'-DVECTORS="vectors_{prec}.h"', f"-I{S.build}",
              f"-I{S.c_dir}", "-c", HERE / "cxx_consumer.cpp", "-o", cxx_obj], "g++ -std=c++17 cxx_consumer.cpp")
        exe = S.build / f"cxx_consumer_{prec}"
        must(["g++", cxx_obj, c_obj, "-lm", "-o", exe], "g++ link against the C object")
        res = run([exe])
        print(f"{'ok' if res.returncode == 0 else 'FAIL'}  C++17 consumer ({prec}): {res.stdout.strip()}")
        ok &= res.returncode == 0
    return ok


def cmake_build(name: str, defines: dict, toolchain: Path | None = None) -> Path:
    """Configure and build tests/cmake_consumer (add_subdirectory of S.c_dir) in a fresh folder."""
    folder = S.build / f"cmake_{name}"
    shutil.rmtree(folder, ignore_errors=True)
    args = [f"-D{k}={v}" for k, v in {"KINEMATICS_DIR": S.c_dir, "KINEMATICS_NAME": S.name,
                                       "HARNESS_DIR": S.build, **defines}.items()]
    if toolchain is not None:
        args.append(f"-DCMAKE_TOOLCHAIN_FILE={toolchain}")
    must(["cmake", "-S", CMAKE_CONSUMER, "-B", folder, *args], f"cmake configure ({name})")
    must(["cmake", "--build", folder, "--parallel", "2"], f"cmake build ({name})")
    return folder


def cmake() -> bool:
    """The generated c/CMakeLists.txt used as docs/firmware.md says (add_subdirectory, the target named
    after the geometry, <NAME>_USE_FLOAT): the consumer project builds and runs the vector test and
    the C++17 consumer on the host, in double and float, and cross-builds the vector test for the
    Cortex-M4F in float with the toolchain file tests/firmware/arm-none-eabi.cmake (compiled and
    linked, not run: the emulate step runs the same program on the targets)."""
    need("cmake", "gcc", "g++")
    ensure_harness()
    ok = True
    upper = S.name.upper()
    strict = ";".join(STRICT)                     # the strict warnings and -Werror, for every C file
    for prec in ("double", "float"):
        folder = cmake_build(f"host_{prec}", {f"{upper}_USE_FLOAT": "ON" if prec == "float" else "OFF",
                                              "CONSUMER_CXX": "ON", "CONSUMER_C_FLAGS": strict})
        for exe in ("vector_test", "cxx_consumer"):
            res = run([folder / exe])
            last = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else res.stderr.strip()[-300:]
            print(f"{'ok' if res.returncode == 0 else 'FAIL'}  CMake consumer on the host ({prec}): {exe}: {last}")
            ok &= res.returncode == 0
    need("arm-none-eabi-gcc")
    t = TARGETS["m4f"]
    folder = cmake_build("m4f", {f"{upper}_USE_FLOAT": "ON", "CONSUMER_C_FLAGS": strict}, ARM_TOOLCHAIN)
    elf = folder / "vector_test"
    attrs = must(["arm-none-eabi-readelf", "-h", "-A", elf], "readelf").stdout
    want = ('Machine:                           ARM', 'Tag_CPU_name: "7E-M"', "Tag_FP_arch: VFPv4-D16",
            "Tag_ABI_VFP_args: VFP registers")
    arm = all(w in attrs for w in want)
    print(f"{'ok' if arm else 'FAIL'}  CMake consumer cross-built for the {t.cpu} ({t.precision}) with "
          f"{ARM_TOOLCHAIN.name}: {elf.name} is an ARMv7E-M executable with VFPv4-D16 hard-float calls"
          + ("" if arm else f"\n{attrs}"))
    return ok and arm


STEPS = {"build": build, "emulate": emulate, "sanitize": sanitize, "cppcheck": cppcheck, "cxx": cxx,
         "cmake": cmake, "cldk": cldk, "servo": servo, "accuracy": accuracy}


def main(argv=None) -> int:
    global S
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("step", choices=[*STEPS, "fuzz", "all"])
    ap.add_argument("--geometry", type=Path, default=geometry.DEFAULT_GEOMETRY, metavar="FILE",
                    help="the geometry DIR was generated from (default: the paper's HP1)")
    ap.add_argument("--out", type=Path, default=None, metavar="DIR",
                    help="the generated folder to test: DIR/c/<name>.c (default: generated for the default "
                         "geometry, build/STEM for any other (the file's name without .toml), as make regenerate "
                         "writes)")
    ap.add_argument("--build", type=Path, metavar="DIR",
                    help="where the step writes (default: build/firmware/<name>)")
    ap.add_argument("--seconds", type=float, default=60.0, help="total libFuzzer time, split over float and double")
    args = ap.parse_args(argv)
    try:
        out = args.out if args.out is not None else ROOT / default_out(args.geometry)
        S = configure(args.geometry, out, build=args.build)
    except (CheckFailed, geometry.GeometryError, OSError) as exc:
        print(f"FAIL: {exc}")
        return 1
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
        except NotApplicable as exc:
            print(f"skipped {exc}")
            if args.step != "all":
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
