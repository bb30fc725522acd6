"""The benchmark's rivals compute what our kernels compute, its op counter reads objects right, its
lower bound is what it says, and the docs page is the rendering of its results file."""
import ctypes
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from derive import kernels
from derive.bench import bounds, formulations, harness, objcount, report, rivals
from derive.bench.run import make_inputs, max_difference, symforce_spec

ROOT = Path(__file__).resolve().parent.parent
FUNCTIONS = ("ik_p", "jinv", "jacobian", "cldk_step_inverse", "cldk_step_transpose")
N = 20
# The issue's bound, relative to each output's max-norm.  The CLDK steps' outputs hold small
# differences (e = q_d - q, J (q_d_dot + K e)), whose cancellation costs digits in every
# formulation: measured up to 6e-13 over 1024 poses, so 1e-12 holds with room for that.
RELATIVE = 1e-12


@pytest.fixture(scope="module")
def inputs(hp1, py_kernels):
    return make_inputs(hp1, py_kernels, N, seed=7)


@pytest.fixture(scope="module")
def reference_kernels(hp1_generated):
    """The model's formulation, which the benchmark gives to CasADi and SymPy."""
    return {k.name: k for k in kernels.build(hp1_generated.derivation, structured=False)}


@pytest.fixture(scope="module")
def ours(hp1_generated):
    return {k.name: k for k in hp1_generated.kernels}


@pytest.fixture(scope="module")
def trig_free(hp1_generated):
    return formulations.trig_free(hp1_generated.derivation)


def _ours_outputs(py_kernels, k, inputs):
    res = getattr(py_kernels, k.name)(*[inputs[a.name] for a in k.inputs])
    return [np.reshape(o, (N, -1)) for o in (res if isinstance(res, tuple) else (res,))]


def _flat(k, inputs):
    return {a.name: np.reshape(inputs[a.name], (N, -1)) for a in k.inputs}


def _casadi_outputs(f, k, inputs):
    flat = _flat(k, inputs)
    got = [[] for _ in k.outputs]
    for i in range(N):
        res = f(*[flat[a.name][i] for a in k.inputs])
        for j, r in enumerate(res if isinstance(res, (list, tuple)) else [res]):
            got[j].append(np.ravel(np.array(r)))
    return [np.array(g) for g in got]


@pytest.mark.parametrize("structured", (True, False), ids=("our-ir", "model"))
@pytest.mark.parametrize("fn", FUNCTIONS)
def test_casadi_and_sympy_agree_with_our_kernel(fn, structured, ours, reference_kernels, py_kernels, inputs):
    k = ours[fn] if structured else reference_kernels[fn]
    expected = _ours_outputs(py_kernels, k, inputs)
    assert max_difference(expected, _casadi_outputs(rivals.casadi_function(k), k, inputs)) < RELATIVE
    lam = rivals.lambdified(k)
    flat = _flat(k, inputs)
    cols = [flat[a.name][:, j] for a in k.inputs for j in range(flat[a.name].shape[1])]
    vals, out, i = lam(*cols), [], 0
    for a in k.outputs:
        out.append(np.stack([np.broadcast_to(vals[i + j], (N,)) for j in range(a.size)], axis=-1))
        i += a.size
    assert max_difference(expected, out) < RELATIVE


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_casadi_ad_agrees_with_our_kernel(fn, ours, trig_free, py_kernels, inputs):
    """Every CasADi AD variant (both forms of R(p), J by solve and by the adjugate)."""
    k = ours[fn]
    expected = _ours_outputs(py_kernels, k, inputs)
    made = formulations.variants(fn, "casadi")
    assert len(made) == (4 if fn in formulations.NEEDS_INVERSE else 2)
    for key, form, inverse in made:
        got = _casadi_outputs(rivals.casadi_ad_function(trig_free, k, form, inverse), k, inputs)
        assert max_difference(expected, got) < RELATIVE, key


def test_trig_free_rotation_is_the_models(hp1_generated, trig_free):
    """R(p) in both forms equals the model's R at x(p), and is orthogonal."""
    import sympy as sp

    from derive import model as M
    p = (123.0, -210.0, 1300.0)
    x = [float(v) for v in hp1_generated.derivation.numeric.x_of_p.subs(dict(zip(M.P, p)))]
    R_model = np.array(hp1_generated.derivation.numeric.R.subs(dict(zip(M.X, x))).evalf(), dtype=float)
    for form in formulations.FORMS:
        env = {s: sp.Float(v, 30) for s, v in zip(trig_free.p, p)}
        rows = formulations.rotation(trig_free, form, env, lambda e, en: sp.sympify(e).xreplace(en).evalf(30))
        R = np.array(rows, dtype=float)
        assert np.max(np.abs(R - R_model)) < 1e-15
        assert np.max(np.abs(R @ R.T - np.eye(3))) < 1e-15


@pytest.fixture(scope="module")
def symforce_lib(ours, tmp_path_factory):
    """SymForce's generated C++ for every function and variant, built with the benchmark's flags
    into a shared library (SymForce runs in its own process, as in the benchmark)."""
    if not (harness.EIGEN_INCLUDE / "Eigen" / "Core").exists():
        if os.environ.get("CI"):
            pytest.fail(f"Eigen's headers are missing ({harness.EIGEN_INCLUDE}; Debian: libeigen3-dev)")
        pytest.skip(f"Eigen's headers are missing ({harness.EIGEN_INCLUDE}; Debian: libeigen3-dev)")
    folder = tmp_path_factory.mktemp("symforce")
    spec = folder / "spec.json"
    spec.write_text(json.dumps(symforce_spec(Path("derive/geometries/tricept_hp1.toml"),
                                             [ours[f] for f in FUNCTIONS])))
    res = subprocess.run([sys.executable, "-m", "derive.bench.symforce_rival", str(spec), str(folder)],
                         capture_output=True, text=True, cwd=ROOT, check=True)
    made = json.loads(res.stdout.strip().splitlines()[-1])
    obj = folder / "symforce_kernels.o"
    harness.compile_unit(Path(made["unit"]), obj, ["-O2", "-fPIC"], [harness.EIGEN_INCLUDE], folder)
    lib = folder / "libsymforce.so"
    subprocess.run(["g++", "-shared", "-o", str(lib), str(obj), "-lm"], check=True)
    return ctypes.CDLL(str(lib)), made


def _plain_c_outputs(lib, symbol, k, inputs):
    f = getattr(lib, symbol)
    f.restype = ctypes.c_int
    flat = _flat(k, inputs)
    outs = [np.empty((N, a.size)) for a in k.outputs]
    for i in range(N):
        args = []
        for a in k.inputs:
            row = np.ascontiguousarray(flat[a.name][i])
            args.append(row.ctypes.data_as(ctypes.c_void_p) if a.shape else ctypes.c_double(row[0]))
        rows = [np.empty(a.size) for a in k.outputs]
        assert f(*args, *[r.ctypes.data_as(ctypes.c_void_p) for r in rows]) == 0
        for o, r in zip(outs, rows):
            o[i] = r
    return outs


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_symforce_agrees_with_our_kernel(fn, ours, symforce_lib, py_kernels, inputs):
    lib, made = symforce_lib
    k = ours[fn]
    variants = [v["variant"] for v in made["functions"][fn]]
    assert variants == [key for key, _, _ in formulations.variants(fn, "symforce")]
    expected = _ours_outputs(py_kernels, k, inputs)
    for v in variants:
        assert max_difference(expected, _plain_c_outputs(lib, f"{v}_{fn}", k, inputs)) < RELATIVE, v


def test_ours_without_checks_equals_ours(ours, py_kernels, inputs, tmp_path):
    """The stripped variant computes the same outputs (it drops only the checks) and holds no check."""
    ks = [ours[f] for f in FUNCTIONS]
    text, _ = rivals.ours_nochecks_source(ks, "tricept", harness.environment())
    assert "return TRICEPT" not in text and "isfinite" not in text and "if (" not in text
    c = tmp_path / "ours_nochecks.c"
    c.write_text(text)
    lib = tmp_path / "libnochecks.so"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-O2", "-fPIC", "-shared", "-o", str(lib), str(c), "-lm"],
                   check=True)
    so = ctypes.CDLL(str(lib))
    for k in ks:
        assert max_difference(_ours_outputs(py_kernels, k, inputs),
                              _plain_c_outputs(so, f"ours_nochecks_{k.name}", k, inputs)) < RELATIVE, k.name


@pytest.mark.skipif(platform.machine() != "x86_64", reason="the counter reads x86-64 SSE/AVX mnemonics")
def test_object_counter(tmp_path):
    c = tmp_path / "t.c"
    c.write_text("#include <math.h>\ndouble f(double x, double y) { return sqrt(x) / y + x * y - 1.0; }\n"
                 "double g(double x, double y, double z) { return x * y + z; }\n")
    obj = tmp_path / "t.o"
    subprocess.run(["gcc", "-O2", "-c", str(c), "-o", str(obj)], check=True)
    got = objcount.count(obj, "f")
    assert (got["div"], got["sqrt"], got["mul"], got["add"], got["fma"]) == (1, 1, 1, 2, 0)
    assert got["libm"] == 1 and got["call:sqrt"] == 1          # sqrt's errno fallback stays at -O2
    subprocess.run(["gcc", "-O2", "-mfma", "-ffp-contract=fast", "-c", str(c), "-o", str(obj)], check=True)
    got = objcount.count(obj, "g")
    assert (got["mul"], got["add"], got["fma"]) == (1, 1, 1)  # one instruction: add + mul - fma = 1


def test_lower_bound_is_the_larger_of_divider_and_flops():
    ops = {"ns": {"thr_div": 1.0, "thr_sqrt": 2.0, "thr_addmul": 0.25}}
    b = bounds.bound({"div": 3, "sqrt": 5, "add": 40, "mul": 30, "fma": 10}, ops)
    assert (b["divider_ns"], b["n_flop"], b["flop_ns"], b["ns"]) == (13.0, 60, 15.0, 15.0)
    b = bounds.bound({"div": 3, "sqrt": 5, "add": 4}, ops)
    assert b["ns"] == 13.0


def test_critical_path_follows_the_dependencies():
    import sympy as sp

    from derive.bench import pipeline_access as pa
    x, y, a, b = sp.symbols("x y a b", real=True)
    lat = {"ns": {"lat_add": 1.0, "lat_mul": 2.0, "lat_div": 10.0, "lat_sqrt": 20.0}}

    class Low:
        statements = [pa.Let(a, sp.sqrt(x * x + y)), pa.Let(b, 1 / a)]
        stores = [("o", 0, b + x), ("o", 1, x * y)]
    # x*x (2) + y (1) -> sqrt (20) -> 1/a (10) -> + x (1)
    assert bounds.critical_path(Low, lat) == 34.0


def test_sympy_rival_is_plain_c(ours, tmp_path):
    c = tmp_path / "s.c"
    c.write_text("#include <math.h>\n" + rivals.sympy_rival(ours["jinv"]).source)
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-O2", "-c", str(c), "-o", str(tmp_path / "s.o")],
                   check=True)


def test_docs_page_is_the_rendering_of_its_results_file():
    results = json.loads((ROOT / "docs" / "benchmarks.json").read_text())
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    assert report.is_ours_page(page.encode()) and report.is_ours_json((ROOT / "docs" / "benchmarks.json").read_bytes())
    assert report.render(results, "docs") == page
    # a full run: every default function that exists, both flag sets, the Python side
    assert not results["c_only"] and not results["quick"] and set(results["timing"]) == set(harness.FLAG_SETS)
    assert results["absent"] == [f for f in results["targets"] if f not in results["functions"]]


@pytest.mark.thorough
def test_a_quick_run_end_to_end(tmp_path):
    """`--quick` on one function: every variant is timed and checked against ours, the lower bound
    and the page are there, and the build folder is ours (manifest) and holds only what it lists."""
    out = tmp_path / "bench"
    res = subprocess.run([sys.executable, "-m", "derive.bench", "--quick", "--functions", "ik_p", "tool_ik",
                          "--out", str(out)], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    r = json.loads((out / "results.json").read_text())
    assert r["functions"] == ["ik_p"] and r["absent"] == ["tool_ik"]
    t = r["timing"]["-O2"]["ik_p"]
    keys = [v["key"] for v in r["variants"]["ik_p"]]
    assert set(t["ns"]) == set(keys) and t["fastest"] not in ("ours", "ours_nochecks", "empty", "empty_casadi")
    assert {"casadi", "casadi_ir", "casadi_ad", "casadi_ad_sc", "symforce", "symforce_sc", "sympy"} <= set(keys)
    assert all(r["agreement"][f"{k}/ik_p"] < RELATIVE for k in keys if not k.startswith("empty") and k != "ours")
    lb = r["lower_bound"]["-O2"]["ik_p"]
    assert lb["n_sqrt"] == 5 and lb["ns"] > 0 and lb["critical_path_ns"] > 0
    assert (out / "results.md").read_text() == report.render(r, "build")
    from derive import output
    assert output.foreign_entries(out) == []
    # a folder that is not ours is refused before any work
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    res = subprocess.run([sys.executable, "-m", "derive.bench", "--quick", "--out", str(foreign)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode != 0 and "not made by this generator" in res.stderr
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
