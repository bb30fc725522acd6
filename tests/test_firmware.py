"""Firmware-grade checks of the generated C (tests/firmware/firmware.py does the work).

Each step runs as a user would run it (`python tests/firmware/firmware.py STEP`).  A step whose
tools are missing exits 77 and is skipped here, but only outside CI: with CI=true the driver
itself turns a missing tool into a failure.
"""
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIRMWARE = ROOT / "tests" / "firmware"
DRIVER = FIRMWARE / "firmware.py"
SKIPPED = 77


def _driver(*args):
    res = subprocess.run([sys.executable, DRIVER, *args], cwd=ROOT, capture_output=True, text=True)
    if res.returncode == SKIPPED:
        assert os.environ.get("CI", "").lower() != "true", "a step may not be skipped under CI"
        pytest.skip(res.stdout.strip().splitlines()[-1])
    assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-3000:]
    return res.stdout


def _module(name):
    sys.path.insert(0, str(FIRMWARE))
    spec = importlib.util.spec_from_file_location(name, FIRMWARE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod          # dataclasses look their module up while the class is built
    spec.loader.exec_module(mod)
    return mod


def test_cross_builds_pass_binary_check_and_stack_budget():
    out = _driver("build")
    assert "Cortex-M4F (float)" in out and "Cortex-M7 (double)" in out
    assert "FAIL" not in out and "OVER" not in out


def test_vectors_pass_on_emulated_targets():
    out = _driver("emulate")
    assert out.count("under qemu-system-arm") == 2 and out.count(" vectors, 0 failures") == 2, out


def test_c_tests_under_asan_and_ubsan():
    out = _driver("sanitize")
    assert out.count("ok  ASan+UBSan") == 6, out


def test_fuzz_every_public_function():
    seconds = os.environ.get("FUZZ_SECONDS", "60")
    out = _driver("fuzz", "--seconds", seconds)
    assert out.count("findings: none") == 2, out


def test_cppcheck_clean_at_warning_level():
    out = _driver("cppcheck")
    assert "ok  cppcheck --enable=warning,portability (double and float)" in out


def test_cldk_case_study_in_float_and_double():
    out = _driver("cldk")
    assert "| inverse | float |" in out and "| transpose | float |" in out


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
    assert [e.name for e in entries][:len(hp1_generated.kernels)] == [k.name for k in hp1_generated.kernels]


def test_binary_check_rejects_double_in_a_float_build(tmp_path):
    fw = _module("firmware")
    try:
        fw.need("arm-none-eabi-gcc", "arm-none-eabi-nm")
    except fw.ToolMissing as exc:
        if os.environ.get("CI", "").lower() == "true":
            raise
        pytest.skip(str(exc))
    src = tmp_path / "promotes.c"
    # sqrt (not sqrtf) of a float and a double literal: both must show in the binary check
    src.write_text("#include <math.h>\nfloat f(float x);\nfloat f(float x) { return (float)sqrt((double)x * 1.5); }\n")
    obj = tmp_path / "promotes.o"
    fw.cross_compile(fw.TARGETS["m4f"], src, obj)
    problems = fw.binary_problems(fw.TARGETS["m4f"], obj)
    assert any("__aeabi_f2d" in p for p in problems), problems
    assert any("__aeabi_d" in p and "double-precision" in p for p in problems), problems


def test_readme_embeds_the_compiled_servo_example():
    readme = (ROOT / "README.md").read_text()
    example = (FIRMWARE / "servo_loop.c").read_text()
    assert example in readme, "README's servo-loop listing differs from tests/firmware/servo_loop.c"


@pytest.mark.parametrize("ci,expected", [("", SKIPPED), ("true", 1)])
def test_missing_tools_skip_outside_ci_and_fail_under_ci(tmp_path, ci, expected):
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PATH"] = str(tmp_path)                     # no compiler, no emulator, nothing
    if ci:
        env["CI"] = ci
    for step in ("build", "emulate", "fuzz", "cppcheck"):
        res = subprocess.run([sys.executable, DRIVER, step], cwd=ROOT, env=env, capture_output=True, text=True)
        assert res.returncode == expected, (step, res.stdout, res.stderr)
        assert "missing tools" in res.stdout


def test_harness_calls_every_tool_function(tool_built):
    """A wrist geometry's call table has tool_pose, tool_ik (and its NULL-ref form), tool_jacobian
    and tool_fk (hand-written, as dk_newton, with an explicit and a NULL seed); tool_ik's outputs
    are untouched only on INVALID_INPUT (it writes them on SINGULAR), tool_fk's on SINGULAR,
    INVALID_INPUT and NOT_CONVERGED."""
    harness = _module("harness")
    b = tool_built["wrist"]
    header = (b.folder / "c" / "tricept.h").read_text()
    entries = {e.name: e for e in harness.entries("tricept", b.gen.kernels, header)}
    assert {"tool_pose", "tool_ik", "tool_ik_null_ref", "tool_jacobian", "tool_fk", "tool_fk_default_seed"} <= set(entries)
    assert entries["tool_ik"].untouched == ("INVALID_INPUT",) and entries["tool_ik_null_ref"].n_in == 12
    assert entries["tool_fk"].untouched == ("SINGULAR", "INVALID_INPUT", "NOT_CONVERGED")
    text = harness.calls_header("tricept", b.gen.kernels, header)
    assert "return tricept_tool_ik(in + 0, NULL, out + 0);" in text
    assert "tricept_tool_fk(in, NULL, out, &it)" in text and "tricept_tool_fk(in, in + 6, out, &it)" in text
    declared = re.findall(r"^tricept_status tricept_(\w+)\(", header, re.M)
    for name in declared:
        assert re.search(rf"^static h_status h_call_{name}\w*\(const h_real \*in, h_real \*out\)", text, re.M), name


WRIST_OPTS = ("--geometry", "derive/geometries/tricept_hp1_wrist.toml")


def _wrist_generated(tool_built):
    return ("--generated", str(tool_built["wrist"].folder))


@pytest.mark.thorough
def test_tool_kernels_under_asan_and_ubsan(tool_built):
    out = _driver("sanitize", *WRIST_OPTS, *_wrist_generated(tool_built))
    assert out.count("ok  ASan+UBSan") == 6, out


@pytest.mark.thorough
def test_fuzz_every_tool_function(tool_built):
    out = _driver("fuzz", "--seconds", os.environ.get("FUZZ_SECONDS", "60"), *WRIST_OPTS, *_wrist_generated(tool_built))
    assert out.count("findings: none") == 2, out


@pytest.mark.thorough
def test_tool_vectors_pass_on_emulated_targets(tool_built):
    out = _driver("emulate", *WRIST_OPTS, *_wrist_generated(tool_built))
    assert out.count(" vectors, 0 failures") == 2 and "tool_fk_default_seed" in out, out
