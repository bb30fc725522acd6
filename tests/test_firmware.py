"""Firmware-grade checks of the generated C (tools/firmware/firmware.py does the work).

Each step runs as a user would run it (`python tools/firmware/firmware.py [--geometry F --out D]
STEP`), on the committed generated/ (the paper's geometry) and on the skewed test geometry,
regenerated into a temporary folder.  A step whose tools are missing exits 77 and is skipped
here, but only outside CI: with CI=true the driver itself turns a missing tool into a failure.
"""

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from derive.conventions.status import Status
from tests import docs_facts
from tests.conftest import SKEWED

ROOT = Path(__file__).resolve().parent.parent
FIRMWARE = ROOT / "tools" / "firmware"
DRIVER = FIRMWARE / "firmware.py"
SKIPPED = 77
# What the MISRA C:2012 addon still reports on the generated C, all under advisory rules
# (docs/firmware.md gives the reasons); a finding under any other rule, or one more or
# one less of these, fails the test so that it is looked at.
MISRA_ADVISORY = {"2.5": 2, "8.7": 1, "12.1": 12, "15.5": 86, "20.10": 1}


def _driver(*args, geometry=None, out=None):
    where = [] if geometry is None else ["--geometry", str(geometry), "--out", str(out)]
    res = subprocess.run([sys.executable, DRIVER, *where, *args], cwd=ROOT, capture_output=True, text=True)
    if res.returncode == SKIPPED:
        assert os.environ.get("CI", "").lower() != "true", "a step may not be skipped under CI"
        pytest.skip(res.stdout.strip().splitlines()[-1])
    assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-3000:]
    return res.stdout


def _skewed(*args, out):
    return _driver(*args, geometry=SKEWED, out=out)


def _misra(out: str) -> tuple[dict, dict]:
    """(mandatory and required findings, advisory findings) per rule, from the cppcheck step."""

    def rules(line):
        return {r: int(n) for r, n in re.findall(r"rule (\d+\.\d+): (\d+)", line)}

    required = next(line for line in out.splitlines() if "mandatory and required rules" in line)
    advisory = next(line for line in out.splitlines() if "advisory rules:" in line)
    return rules(required), rules(advisory)


def _module(name):
    sys.path.insert(0, str(FIRMWARE))
    spec = importlib.util.spec_from_file_location(name, FIRMWARE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up while the class is built
    spec.loader.exec_module(mod)
    return mod


def _need(fw, *tools):
    """Skip when a tool is missing, except under CI (CI=true), where that is a failure."""
    try:
        fw.need(*tools)
    except fw.ToolMissing as exc:
        if os.environ.get("CI", "").lower() == "true":
            raise
        pytest.skip(str(exc))


def _table_rows(out: str, first: str) -> list[list[str]]:
    """The rows of the Markdown table a step printed whose lines start with ``first``."""
    return [docs_facts._cells(line) for line in out.splitlines() if line.startswith(first)]


def test_cross_builds_pass_binary_check_and_stack_budget():
    out = _driver("build")
    assert "Cortex-M4F (float)" in out and "Cortex-M7 (double)" in out
    assert "FAIL" not in out and "OVER" not in out
    # docs/firmware.md quotes the table (deterministic for the installed arm-none-eabi-gcc)
    total = _table_rows(out, "| total (budget) |")[0]
    totals = [["total", total[1], "", "", total[4], "", ""]]
    docs_facts.check_table("firmware.sizes", _table_rows(out, "| `tricept_") + totals)
    docs_facts.check("firmware.budget.m4f", int(total[3].strip("()")), "d")
    docs_facts.check("firmware.budget.m7", int(total[6].strip("()")), "d")


def test_vectors_pass_on_emulated_targets():
    out = _driver("emulate")
    assert out.count("under qemu-system-arm") == 2 and out.count(" vectors, 0 failures") == 2, out
    # docs/firmware.md quotes the worst errors (deterministic: the same images, the same vectors)
    m4f, m7 = (_module("firmware").parse_target_output(part) for part in out.split("== ")[1:])
    assert list(m4f["max_err_u_kappa"]) == list(m7["max_err_u_kappa"]) and m4f["vectors"] == m7["vectors"]
    docs_facts.check("firmware.vectors", m4f["vectors"], "d")
    docs_facts.check_table(
        "firmware.emulate",
        [[f"`{fn}`", f"{err:.2f}", f"{m7['max_err_u_kappa'][fn]:.2f}"] for fn, err in m4f["max_err_u_kappa"].items()],
    )


@pytest.mark.thorough
def test_c_tests_under_asan_and_ubsan():
    out = _driver("sanitize")
    assert out.count("ok  ASan+UBSan") == 6, out


@pytest.mark.thorough
def test_fuzz_every_public_function():
    seconds = os.environ.get("FUZZ_SECONDS", "60")
    out = _driver("fuzz", "--seconds", seconds)
    assert out.count("findings: none") == 2, out


@pytest.mark.thorough
def test_cppcheck_clean_and_no_misra_required_rule_finding():
    out = _driver("cppcheck")
    assert "ok  cppcheck --enable=warning,portability (double and float)" in out
    required, advisory = _misra(out)
    assert required == {} and "mandatory and required rules: no findings" in out, out
    assert advisory == MISRA_ADVISORY, out


def test_misra_categories_are_those_of_misra_c_2012():
    """16 mandatory, 110 required, 32 advisory rules (2012 edition with Amendments 1 and 2); the
    addon's findings of the rules named in the issue; every rule the installed addon checks."""
    fw = _module("firmware")
    cats = list(fw.MISRA_CATEGORY.values())
    assert (cats.count("mandatory"), cats.count("required"), cats.count("advisory")) == (16, 110, 32)
    for rule in ("10.3", "10.4", "10.8", "11.9", "14.1", "14.4", "15.6", "15.7", "21.1", "21.2", "1.4", "21.21"):
        assert fw.misra_category(rule) == "required", rule
    for rule in ("2.5", "8.7", "8.9", "12.1", "12.3", "13.4", "15.5", "17.8", "18.4", "19.2", "20.10"):
        assert fw.misra_category(rule) == "advisory", rule
    for rule in ("9.1", "13.6", "17.3", "17.4", "21.13", "22.2"):
        assert fw.misra_category(rule) == "mandatory", rule
    assert fw.misra_category("23.1") == "unknown" and fw.misra_category("15.8") == "unknown"
    addon = Path("/usr/lib/x86_64-linux-gnu/cppcheck/addons/misra.py")
    if addon.is_file():
        checked = {f"{a}.{b}" for a, b in re.findall(r"def misra_(\d+)_(\d+)\(", addon.read_text())}
        assert checked and checked <= set(fw.MISRA_CATEGORY), sorted(checked - set(fw.MISRA_CATEGORY))


def test_misra_step_fails_on_a_required_rule_finding(tmp_path):
    """A generated folder whose C compares a real with an int literal (rule 10.4, required) fails
    the step, which names the rule; a small stand-in for tricept.c keeps cppcheck quick."""
    fw = _module("firmware")
    _need(fw, "cppcheck")
    out = tmp_path / "gen"
    (out / "c").mkdir(parents=True)
    (out / "manifest.json").write_text((ROOT / "generated" / "manifest.json").read_text())
    (out / "c" / "tricept.h").write_text(
        "#ifndef TRICEPT_H\n#define TRICEPT_H\ntypedef double tricept_real;\n"
        "_Bool tricept_positive(tricept_real a);\n#endif\n"
    )
    (out / "c" / "tricept.c").write_text(
        '#include "tricept.h"\n_Bool tricept_positive(tricept_real a)\n{\n    return a > 0;\n}\n'
    )
    res = subprocess.run(
        [sys.executable, DRIVER, "--out", out, "--build", tmp_path / "build", "cppcheck"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 1, res.stdout
    assert re.search(r"FAIL  MISRA C:2012 addon, mandatory and required rules: .*rule 10\.4: 1\b", res.stdout), (
        res.stdout
    )
    assert "[rule 10.4: required]" in res.stdout, res.stdout


def test_cldk_case_study_in_float_and_double():
    out = _driver("cldk")
    assert "| inverse | float |" in out and "| transpose | float |" in out
    # docs/firmware.md quotes the table and the figures printed beside it
    docs_facts.check_table("firmware.cldk", _table_rows(out, "| inverse |") + _table_rows(out, "| transpose |"))
    f_vs_d = dict(re.findall(r"float vs double pose at 4 s, (\w+): (\S+) mm", out))
    docs_facts.check("firmware.cldk.inverse.f_vs_d", f_vs_d["inverse"])
    docs_facts.check("firmware.cldk.transpose.f_vs_d", f_vs_d["transpose"])
    docs_facts.check("firmware.cldk.bound", re.search(r"float leg floor bound (\S+) mm", out).group(1))
    docs_facts.check("firmware.cldk.jnorm", re.search(r"\|\|J\|\|_inf there (\S+)", out).group(1))


def test_servo_loop_example_builds_and_runs_on_both_targets():
    out = _driver("servo")
    assert out.count("ok  servo loop example") == 2, out


def test_harness_calls_every_public_function(hp1_generated):
    """Every function the generated header declares is in the call table that the on-target
    test and the fuzzer iterate over (the kernels of the list, and dk_newton by hand)."""
    harness = _module("harness")
    header = (ROOT / "generated" / "c" / "tricept.h").read_text()
    text = harness.calls_header("tricept", hp1_generated.kernels, header)
    declared = re.findall(r"^tricept_status tricept_(\w+)\(", header, re.M)
    assert len(declared) >= len(hp1_generated.kernels) and set(k.name for k in hp1_generated.kernels) <= set(declared)
    for name in declared:
        assert re.search(rf"^static h_status h_call_{name}\w*\(const h_real \*in, h_real \*out\)", text, re.M), name
        assert f"return tricept_{name}(" in text or f"= tricept_{name}(" in text, name
    entries = harness.entries("tricept", hp1_generated.kernels, header)
    assert f"#define H_N_FNS {len(entries)}u" in text
    assert [e.name for e in entries][: len(hp1_generated.kernels)] == [k.name for k in hp1_generated.kernels]


def test_binary_check_rejects_double_in_a_float_build(tmp_path):
    fw = _module("firmware")
    _need(fw, "arm-none-eabi-gcc", "arm-none-eabi-nm")
    src = tmp_path / "promotes.c"
    # sqrt (not sqrtf) of a float and a double literal: both must show in the binary check
    src.write_text("#include <math.h>\nfloat f(float x);\nfloat f(float x) { return (float)sqrt((double)x * 1.5); }\n")
    obj = tmp_path / "promotes.o"
    fw.cross_compile(fw.TARGETS["m4f"], src, obj)
    problems = fw.binary_problems(fw.TARGETS["m4f"], obj)
    assert any("__aeabi_f2d" in p for p in problems), problems
    assert any("__aeabi_d" in p and "double-precision" in p for p in problems), problems


def test_firmware_docs_embed_the_compiled_servo_example():
    page = (ROOT / "docs" / "firmware.md").read_text()
    example = (FIRMWARE / "servo_loop.c").read_text()
    assert example in page, "docs/firmware.md's servo-loop listing differs from tools/firmware/servo_loop.c"


@pytest.mark.parametrize("ci,expected", [pytest.param("", SKIPPED, marks=pytest.mark.thorough), ("true", 1)])
def test_missing_tools_skip_outside_ci_and_fail_under_ci(tmp_path, ci, expected):
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PATH"] = str(tmp_path)  # no compiler, no emulator, nothing
    if ci:
        env["CI"] = ci
    for step in ("build", "fuzz", "cxx"):  # a cross-compiler, clang, g++: each step's tool check
        res = subprocess.run([sys.executable, DRIVER, step], cwd=ROOT, env=env, capture_output=True, text=True)
        assert res.returncode == expected, (step, res.stdout, res.stderr)
        assert "missing tools" in res.stdout


# --- C++ and CMake consumers -------------------------------------------------------------------


def test_cxx17_consumer_links_against_the_c_object():
    out = _driver("cxx")
    assert out.count("ok  C++17 consumer") == 2, out
    assert "1536 calls of the 16 public functions from C++17 (double), 0 failures" in out, out


def test_cxx_link_fails_without_the_extern_c_guards(tmp_path):
    """The check above can fail: with the guards taken out of the header, g++ finds no symbol."""
    fw = _module("firmware")
    _need(fw, "gcc", "g++")
    header = (ROOT / "generated" / "c" / "tricept.h").read_text()
    guards = re.findall(r'#ifdef __cplusplus\n(?:extern "C" \{|\})\n#endif\n', header)
    assert len(guards) == 2, 'the header must open and close an extern "C" block'
    for g in guards:
        header = header.replace(g, "")
    (tmp_path / "tricept.h").write_text(header)
    (tmp_path / "use.cpp").write_text(
        '#include "tricept.h"\n'
        "int main() { const tricept_real p[3] = {0.0, 0.0, 1300.0};\n"
        "  tricept_real q[3]; return tricept_ik_p(p, q) == TRICEPT_OK ? 0 : 1; }\n"
    )
    subprocess.run(["gcc", "-c", ROOT / "generated" / "c" / "tricept.c", "-o", tmp_path / "t.o"], check=True)
    res = subprocess.run(
        ["g++", "-std=c++17", f"-I{tmp_path}", tmp_path / "use.cpp", tmp_path / "t.o", "-lm", "-o", tmp_path / "use"],
        capture_output=True,
        text=True,
    )
    assert res.returncode != 0 and "tricept_ik_p" in res.stderr, res.stderr


def test_cmake_consumer_builds_and_runs_on_the_host_and_cross_builds_for_cortex_m4f():
    out = _driver("cmake")
    assert out.count("ok  CMake consumer on the host") == 4, out
    assert "ok  CMake consumer cross-built for the Cortex-M4F (float)" in out, out


@pytest.mark.parametrize("name", ["tricept", "skewed"])
def test_generated_cmakelists(name, skewed_out):
    folder = ROOT / "generated" if name == "tricept" else skewed_out
    text = (folder / "c" / "CMakeLists.txt").read_text()
    head = "\n".join(text.splitlines()[:3])
    assert "DO NOT EDIT" in head and "sha256" in head and f"Geometry: {name} from" in head, head
    N = name.upper()
    assert f"add_library({name} STATIC {name}.c {name}.h)" in text
    assert f'target_include_directories({name} PUBLIC "${{CMAKE_CURRENT_SOURCE_DIR}}")' in text
    assert f'option({N}_USE_FLOAT "' in text and f"target_compile_definitions({name} PUBLIC {N}_USE_FLOAT)" in text
    assert "if(NOT MSVC)" in text and f"target_link_libraries({name} PRIVATE m)" in text
    manifest = json.loads((folder / "manifest.json").read_text())
    assert "c/CMakeLists.txt" in manifest["files"]


# --- the same steps for another geometry -------------------------------------------------------


def test_skewed_cross_builds_pass_binary_check_and_stack_budget(skewed_out):
    out = _skewed("build", out=skewed_out)
    assert "skewed_m4f.o built with -Werror" in out and "skewed_m7.o built with -Werror" in out, out
    assert "`skewed_dk_newton`" in out and "FAIL" not in out and "OVER" not in out, out


@pytest.mark.thorough
def test_skewed_vectors_pass_on_emulated_targets(skewed_out):
    out = _skewed("emulate", out=skewed_out)
    assert out.count(" vectors, 0 failures") == 2, out
    calls = (ROOT / "build" / "firmware" / "skewed" / "harness_calls.h").read_text()
    assert '#include "skewed.h"' in calls and "tricept" not in calls  # its own build folder


@pytest.mark.thorough
def test_skewed_c_tests_under_asan_and_ubsan(skewed_out):
    out = _skewed("sanitize", out=skewed_out)
    assert out.count("ok  ASan+UBSan target_test.c") == 2, out
    assert "skipped cldk_case_study.c and servo_sim.c: the paper's case study" in out, out


@pytest.mark.thorough
def test_skewed_cppcheck_and_misra(skewed_out):
    out = _skewed("cppcheck", out=skewed_out)
    assert "ok  cppcheck --enable=warning,portability (double and float)" in out
    required, advisory = _misra(out)
    assert required == {} and advisory == MISRA_ADVISORY, out


@pytest.mark.thorough
def test_skewed_fuzz_briefly(skewed_out):
    out = _skewed("fuzz", "--seconds", "2", out=skewed_out)
    assert out.count("findings: none") == 2, out
    dictionary = (ROOT / "build" / "firmware" / "skewed" / "fuzz_double.dict").read_text()
    assert "workspace sizes" in dictionary


def test_fuzz_dictionary_holds_the_geometry_own_workspace():
    harness = _module("harness")
    from derive import geometry
    from derive.model import parallel as model

    values = harness.workspace_values(model.derive(geometry.load(SKEWED)))
    assert {800.0, 1400.0} <= set(values) and 930.0 not in values and 1530.0 not in values
    assert any(abs(v - 0.9599310885968813) < 1e-15 for v in values)  # alpha_max = 55 deg


@pytest.mark.parametrize("step", ["cldk", "servo"])
def test_paper_only_steps_say_why_they_skip_for_another_geometry(skewed_out, step):
    res = subprocess.run(
        [sys.executable, DRIVER, "--geometry", SKEWED, "--out", skewed_out, step],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == SKIPPED, res.stdout + res.stderr
    assert f"skipped {step}: the paper's case study" in res.stdout and "skewed.toml is another machine" in res.stdout


def test_firmware_refuses_a_folder_generated_from_another_geometry():
    res = subprocess.run(
        [sys.executable, DRIVER, "--geometry", SKEWED, "--out", ROOT / "generated", "build"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 1 and "or its header is missing" in res.stdout, res.stdout
    res = subprocess.run(
        [sys.executable, DRIVER, "--out", ROOT / "build" / "no-such-folder", "build"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 1 and "python -m derive regenerate" in res.stdout, res.stdout


def test_firmware_refuses_c_whose_manifest_names_another_geometry(skewed_out, tmp_path):
    out = tmp_path / "gen"
    (out / "c").mkdir(parents=True)
    for f in ("skewed.c", "skewed.h"):
        (out / "c" / f).write_text((skewed_out / "c" / f).read_text())
    (out / "manifest.json").write_text((ROOT / "generated" / "manifest.json").read_text())
    res = subprocess.run(
        [sys.executable, DRIVER, "--geometry", SKEWED, "--out", out, "build"], cwd=ROOT, capture_output=True, text=True
    )
    assert res.returncode == 1 and "was not generated from" in res.stdout, res.stdout


def test_harness_calls_every_tool_function(tool_built):
    """A wrist geometry's call table has tool_pose, tool_ik (and its NULL-ref form), tool_jacobian
    and tool_fk (hand-written, as dk_newton, with an explicit and a NULL seed); tool_ik's outputs
    are untouched only on INVALID_INPUT (it writes them on SINGULAR), tool_fk's on SINGULAR,
    INVALID_INPUT and NOT_CONVERGED."""
    harness = _module("harness")
    b = tool_built["wrist"]
    header = (b.folder / "c" / "tricept.h").read_text()
    entries = {e.name: e for e in harness.entries("tricept", b.gen.kernels, header)}
    assert {"tool_pose", "tool_ik", "tool_ik_null_ref", "tool_jacobian", "tool_fk", "tool_fk_default_seed"} <= set(
        entries
    )
    assert entries["tool_ik"].untouched == (Status.INVALID_INPUT,) and entries["tool_ik_null_ref"].n_in == 12
    assert entries["tool_fk"].untouched == (Status.SINGULAR, Status.INVALID_INPUT, Status.NOT_CONVERGED)
    text = harness.calls_header("tricept", b.gen.kernels, header)
    assert "return tricept_tool_ik(in + 0, NULL, out + 0);" in text
    assert "tricept_tool_fk(in, NULL, out, &it)" in text and "tricept_tool_fk(in, in + 6, out, &it)" in text
    declared = re.findall(r"^tricept_status tricept_(\w+)\(", header, re.M)
    for name in declared:
        assert re.search(rf"^static h_status h_call_{name}\w*\(const h_real \*in, h_real \*out\)", text, re.M), name


WRIST_OPTS = ("--geometry", "derive/geometries/tricept_hp1_wrist.toml")


def _wrist_generated(tool_built):
    return ("--out", str(tool_built["wrist"].folder))


@pytest.mark.thorough
def test_tool_kernels_under_asan_and_ubsan(tool_built):
    out = _driver("sanitize", *WRIST_OPTS, *_wrist_generated(tool_built))
    # the harness (every tool function) in both precisions; the paper's case study is the HP1's alone
    assert out.count("ok  ASan+UBSan target_test.c") == 2 and "skipped cldk_case_study.c" in out, out


@pytest.mark.thorough
def test_fuzz_every_tool_function(tool_built):
    out = _driver("fuzz", "--seconds", os.environ.get("FUZZ_SECONDS", "60"), *WRIST_OPTS, *_wrist_generated(tool_built))
    assert out.count("findings: none") == 2, out


@pytest.mark.thorough
def test_tool_vectors_pass_on_emulated_targets(tool_built):
    out = _driver("emulate", *WRIST_OPTS, *_wrist_generated(tool_built))
    assert out.count(" vectors, 0 failures") == 2 and "tool_fk_default_seed" in out, out
