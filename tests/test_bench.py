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
from derive.bench.run import make_inputs, max_difference, summarise, symforce_spec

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
    """Every CasADi AD variant (both forms of R(p), J by solve and by the adjugate, q(p) from the points
    and by the plane identity)."""
    k = ours[fn]
    expected = _ours_outputs(py_kernels, k, inputs)
    assert trig_free.in_plane  # the HP1: every platform point at z = 0 of frame 3
    made = formulations.variants(fn, "casadi", trig_free.in_plane)
    assert len(made) == (4 if fn in formulations.NEEDS_INVERSE else 2) * 2  # and each by the plane identity
    assert sum(v.plane for v in made) == len(made) // 2
    for v in made:
        got = _casadi_outputs(rivals.casadi_ad_function(trig_free, k, v.form, v.inverse, plane=v.plane), k, inputs)
        assert max_difference(expected, got) < RELATIVE, v.key


def test_trig_free_rotation_is_the_models(hp1_generated, trig_free):
    """R(p) in both forms equals the model's R at x(p), and is orthogonal."""
    import sympy as sp

    from derive.model import parallel as M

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
    spec.write_text(json.dumps(symforce_spec(Path("derive/geometries/tricept_hp1.toml"), [ours[f] for f in FUNCTIONS])))
    res = subprocess.run(
        [sys.executable, "-m", "derive.bench.symforce_rival", str(spec), str(folder)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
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
    assert variants == [v.key for v in formulations.variants(fn, "symforce", plane=True)]
    expected = _ours_outputs(py_kernels, k, inputs)
    for v in variants:
        assert max_difference(expected, _plain_c_outputs(lib, f"{v}_{fn}", k, inputs)) < RELATIVE, v


def _need_wrenfold():
    """wrenfold (the test extra) is a rival of the bench: skipped where it is missing, a failure under CI."""
    try:
        import wrenfold  # noqa: F401
    except ImportError:
        if os.environ.get("CI"):
            pytest.fail("wrenfold is not installed (the test extra: make venv)")
        pytest.skip("wrenfold is not installed (the test extra: make venv)")


@pytest.fixture(scope="module")
def wrenfold_lib(ours, trig_free, tmp_path_factory):
    """wrenfold's C++ of every function and variant, each its own unit as in the bench, built with the
    bench's C++ flags into one shared library."""
    _need_wrenfold()
    from derive.bench import wrenfold_rival

    folder = tmp_path_factory.mktemp("wrenfold")
    made, objs = {}, []
    for fn in FUNCTIONS:
        made[fn] = wrenfold_rival.rivals(trig_free, ours[fn])
        for rv in made[fn]:
            for rel, text in rv.headers.items():
                (folder / "include" / rel).parent.mkdir(parents=True, exist_ok=True)
                (folder / "include" / rel).write_text(text)
            src = folder / f"{rv.variant}_{fn}{rv.suffix}"
            src.write_text(rv.source)
            objs.append(folder / f"{rv.variant}_{fn}.o")
            harness.compile_unit(src, objs[-1], ["-O2", "-fPIC"], [folder / "include"], folder)
    lib = folder / "libwrenfold.so"
    subprocess.run(["g++", "-shared", "-o", str(lib), *map(str, objs), "-lm"], check=True)
    return ctypes.CDLL(str(lib)), made


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_wrenfold_agrees_with_our_kernel(fn, ours, wrenfold_lib, trig_free, py_kernels, inputs):
    """Every wrenfold variant (both forms of R(p), q(p) from the points and by the plane identity, J by
    the adjugate) equals ours; the options kept are among those tried."""
    from derive.bench import wrenfold_rival

    lib, made = wrenfold_lib
    k = ours[fn]
    assert [rv.variant for rv in made[fn]] == [v.key for v in formulations.variants(fn, "wrenfold", trig_free.in_plane)]
    assert len(made[fn]) == 4  # 2 forms of R x (q from the points, by the identity)
    expected = _ours_outputs(py_kernels, k, inputs)
    for rv in made[fn]:
        assert (rv.options["factorization_passes"], rv.options["binarize_operations"]) in wrenfold_rival.OPTIONS
        assert max_difference(expected, _plain_c_outputs(lib, f"{rv.variant}_{fn}", k, inputs)) < RELATIVE, rv.variant


def test_wrenfold_keeps_its_cheapest_options():
    """The cost read from wrenfold's operation-count comment: a division or a call weighs DIVISION_WEIGHT."""
    from derive.bench import wrenfold_rival

    code = "  // Operation counts:\n  // add: 9\n  // call: 1\n  // divide: 2\n  // multiply: 23\n  // total: 35\n"
    assert wrenfold_rival.cost(code) == 35 + (wrenfold_rival.DIVISION_WEIGHT - 1) * 3


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_sympy_plane_identity_agrees_with_our_kernel(fn, ours, trig_free, py_kernels, inputs, tmp_path):
    """SymPy cse+ccode of the trig-free q(p) by the plane identity (its own C unit) equals ours."""
    k = ours[fn]
    rv = rivals.sympy_plane_rival(trig_free, k)
    so = _build(tmp_path, f"sympy_pl_{fn}", rv.source)
    assert (
        max_difference(_ours_outputs(py_kernels, k, inputs), _plain_c_outputs(so, f"sympy_pl_{fn}", k, inputs))
        < RELATIVE
    )


def test_plane_identity_only_where_every_platform_point_is_at_z0(hp1_generated, trig_free, inputs):
    """The HP1's platform points are at z = 0 of frame 3: p . R(p) b_i = 0 at every bench input and the
    identity's q equals |p + R b_i - a_i|; the skewed geometry (points off that plane) gets no such variant
    and the identity refuses it."""
    import dataclasses

    import sympy as sp

    from derive import geometry
    from derive.model import parallel as model

    rows = []
    for p in inputs["p"]:
        env = {s: sp.Float(v, 30) for s, v in zip(trig_free.p, p)}
        R = np.array(
            formulations.rotation(trig_free, "expanded", env, lambda e, en: e.xreplace(en).evalf(30)), dtype=float
        )
        b, a = np.array(trig_free.platform), np.array(trig_free.base)
        # p . R b_i against its scale |p| |b_i|: zero but for the rounding of R's entries (about 1e-16)
        assert np.max(np.abs((R @ b.T).T @ p) / (np.linalg.norm(p) * np.linalg.norm(b, axis=1))) < 1e-14
        q = formulations.plane_leg_lengths(trig_free, list(p), R.tolist(), float(p @ p), np.sqrt)
        rows.append(np.abs(np.array(q) / np.linalg.norm(p + (R @ b.T).T - a, axis=1) - 1))
    assert np.max(rows) < 1e-12  # the same lengths: cancellation in |d|^2 costs a few digits
    skewed = formulations.trig_free(model.derive(geometry.load(ROOT / "tests" / "geometries" / "skewed.toml")))
    assert not skewed.in_plane
    assert not any(
        v.plane
        for tool in ("casadi", "symforce", "wrenfold")
        for fn in FUNCTIONS
        for v in formulations.variants(fn, tool, skewed.in_plane)
    )
    with pytest.raises(ValueError, match="z = 0"):
        formulations.plane_leg_lengths(skewed, [1.0, 2.0, 3.0], np.eye(3).tolist(), 14.0, np.sqrt)
    # one point off the plane is enough to lose the identity
    lifted = dataclasses.replace(trig_free, platform=trig_free.platform[:2] + ((*trig_free.platform[2][:2], 1e-3),))
    assert not lifted.in_plane


def test_ours_without_checks_equals_ours(ours, py_kernels, inputs, tmp_path):
    """The stripped variant computes the same outputs (it drops only the checks) and holds no check."""
    ks = [ours[f] for f in FUNCTIONS]
    text, _ = rivals.ours_nochecks_source(ks, "tricept", harness.environment())
    assert "return TRICEPT" not in text and "isfinite" not in text and "if (" not in text
    c = tmp_path / "ours_nochecks.c"
    c.write_text(text)
    lib = tmp_path / "libnochecks.so"
    subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Werror", "-O2", "-fPIC", "-shared", "-o", str(lib), str(c), "-lm"], check=True
    )
    so = ctypes.CDLL(str(lib))
    for k in ks:
        assert (
            max_difference(
                _ours_outputs(py_kernels, k, inputs), _plain_c_outputs(so, f"ours_nochecks_{k.name}", k, inputs)
            )
            < RELATIVE
        ), k.name


@pytest.mark.skipif(platform.machine() != "x86_64", reason="the counter reads x86-64 SSE/AVX mnemonics")
def test_object_counter(tmp_path):
    c = tmp_path / "t.c"
    c.write_text(
        "#include <math.h>\ndouble f(double x, double y) { return sqrt(x) / y + x * y - 1.0; }\n"
        "double g(double x, double y, double z) { return x * y + z; }\n"
    )
    obj = tmp_path / "t.o"
    subprocess.run(["gcc", "-O2", "-c", str(c), "-o", str(obj)], check=True)
    got = objcount.count(obj, "f")
    assert (got["div"], got["sqrt"], got["mul"], got["add"], got["fma"]) == (1, 1, 1, 2, 0)
    assert got["libm"] == 1 and got["call:sqrt"] == 1  # sqrt's errno fallback stays at -O2
    subprocess.run(["gcc", "-O2", "-mfma", "-ffp-contract=fast", "-c", str(c), "-o", str(obj)], check=True)
    got = objcount.count(obj, "g")
    assert (got["mul"], got["add"], got["fma"]) == (1, 1, 1)  # one instruction: add + mul - fma = 1
    # a wrapper the compiler makes a tail jump to a local function (CasADi's f0, SymForce's template)
    c.write_text(
        "static __attribute__((noinline)) double work(double x, double y) { return x / y + x * y; }\n"
        "double wrap(double x, double y) { return work(x, y); }\n"
    )
    subprocess.run(["gcc", "-O2", "-c", str(c), "-o", str(obj)], check=True)
    assert any("jmp" in line and "<work" in line for line in objcount.disassemble(obj)["wrap"])
    got = objcount.count(obj, "wrap")
    assert (got["div"], got["mul"], got["add"]) == (1, 1, 1)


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
    subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Werror", "-O2", "-c", str(c), "-o", str(tmp_path / "s.o")], check=True
    )


# --- the whole machine (a geometry with a [wrist]) -----------------------------------------------

WRIST = ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml"
MACHINE = ("tool_pose", "tool_jacobian", "tool_ik")
DYNAMICS = formulations.DYNAMICS_FUNCTIONS


@pytest.fixture(scope="module")
def wrist(tmp_path_factory):
    """The shipped three-axis wrist: its kernels, derivation, generated Python and the bench's inputs."""
    from derive import geometry, output, pipeline, runtime

    geo = geometry.load(WRIST)
    gen = pipeline.generate(geo, only=("python",))
    folder = tmp_path_factory.mktemp("wrist")
    output.write_tree(gen.files, folder / "out")
    py = runtime.load_python(folder / "out", geo.name)
    ours = {k.name: k for k in gen.kernels if k.name in MACHINE + DYNAMICS}
    reference = {k.name: k for k in kernels.build(gen.derivation, structured=False) if k.name in MACHINE}
    return {
        "geo": geo,
        "deriv": gen.derivation,
        "py": py,
        "ours": ours,
        "reference": reference,
        "inputs": make_inputs(geo, py, N, seed=7, wrist=True, dynamics=True),
        "tf": formulations.trig_free(gen.derivation),
        "wr": formulations.wrist(geo),
    }


def test_wrist_inputs_are_regular_and_inside(wrist):
    """tool_ik answers OK (inside the workspace and the limits, not singular) at every bench input, and
    gives back the joints the pose was made from (ref is near them)."""
    from derive.bench import run

    inp, py = wrist["inputs"], wrist["py"]
    joints, status = py.tool_ik(inp["T"], inp["ref"], return_status=True)
    assert np.all(np.asarray(status) == 0)
    assert np.max(np.abs(joints[:, 3:] - inp["theta"])) < 1e-9
    assert np.max(np.abs(inp["ref"][:, 3:] - inp["theta"])) < 6 * run.WRIST_REF_NOISE
    assert np.all(np.abs(inp["theta"][:, 1]) > 0.2)  # sin^2 theta_2 >= 0.05: away from theta_2 = 0


@pytest.mark.parametrize("fn", MACHINE)
def test_machine_casadi_rivals_agree_with_our_kernel(fn, wrist):
    """CasADi on the model's and our IR's expressions (tool_ik: the closed form, branches by if_else),
    and every product-of-exponentials variant, equal ours at the bench inputs."""
    k, inp = wrist["ours"][fn], wrist["inputs"]
    expected = _ours_outputs(wrist["py"], k, inp)
    assert max_difference(expected, _casadi_outputs(rivals.casadi_function(k), k, inp)) < RELATIVE
    assert wrist["tf"].in_plane
    made = formulations.variants(fn, "casadi", wrist["tf"].in_plane)
    # tool_jacobian also with q by the plane identity
    assert len(made) == {"tool_pose": 2, "tool_jacobian": 8, "tool_ik": 0}[fn]
    for v in made:
        f = rivals.casadi_ad_function_of(wrist["tf"], k, v.form, v.inverse, wr=wrist["wr"], plane=v.plane)
        assert f.sparsity_out(0).is_dense(), v.key
        assert max_difference(expected, _casadi_outputs(f, k, inp)) < RELATIVE, v.key


def test_dynamics_inputs_are_regular_and_consistent(wrist):
    """The dynamics' inputs: s is the whole machine's (p, theta), every kernel answers OK there, the rates
    and accelerations have the stated sizes, and tau moves the machine with s_ddot (forward gives it back)."""
    from derive.bench import run

    inp, py = wrist["inputs"], wrist["py"]
    assert np.array_equal(inp["s"], np.concatenate([inp["p"], inp["theta"]], axis=1))
    s_ddot, status = py.forward_dynamics(inp["s"], inp["s_dot"], inp["tau"], return_status=True)
    assert np.all(np.asarray(status) == 0)
    # the round trip through an LDL^T solve of M: relative to the largest acceleration, a few hundred ulps
    assert max_difference([inp["s_ddot"]], [s_ddot]) < RELATIVE
    d = run.DYNAMICS_INPUTS
    # 20 normal draws per component: each component's largest is within 5 standard deviations
    for x, lin, ang in (
        (inp["s_dot"], d["rate_mm_s"], d["rate_rad_s"]),
        (inp["s_ddot"], d["accel_mm_s2"], d["accel_rad_s2"]),
    ):
        assert np.all(np.abs(x[:, :3]) < 5 * lin) and np.all(np.abs(x[:, 3:]) < 5 * ang)
        assert np.max(np.abs(x[:, :3])) > 0.5 * lin and np.max(np.abs(x[:, 3:])) > 0.5 * ang


@pytest.mark.parametrize("fn", DYNAMICS)
def test_dynamics_casadi_rivals_agree_with_our_kernel(fn, wrist):
    """CasADi's Lagrange's equations by AD (both forms of R(p)), built from the geometry and its
    [dynamics] data alone, and CasADi on our IR's and the model's expressions, equal ours at the bench's
    inputs (random workspace states of the shipped wrist, rates and accelerations of DYNAMICS_INPUTS), and
    so does CasADi on our IR's expressions (the dynamics' only derivation)."""
    from derive.bench import lagrange

    k, inp = wrist["ours"][fn], wrist["inputs"]
    expected = _ours_outputs(wrist["py"], k, inp)
    assert list(lagrange.VARIANTS) == ["casadi_lag", "casadi_lag_sc"]
    for key, form in lagrange.VARIANTS.items():
        f = lagrange.function(wrist["geo"], fn, form)
        assert f.name_in() == [a.name for a in k.inputs] and f.sparsity_out(0).is_dense()
        assert max_difference(expected, _casadi_outputs(f, k, inp)) < RELATIVE, key
    assert [rv.variant for rv in lagrange.rivals(wrist["geo"], k)] == list(lagrange.VARIANTS)
    assert max_difference(expected, _casadi_outputs(rivals.casadi_function(k), k, inp)) < RELATIVE


@pytest.mark.thorough
def test_dynamics_symforce_and_sympy_agree_with_our_kernel(wrist, tmp_path):
    """SymForce's Lagrange's equations (both forms of R(p), in its own process as in the bench) and SymPy's
    cse+ccode of our IR for inverse_dynamics (neither builds forward_dynamics in reasonable time: the
    page says so) equal ours at the bench's inputs."""
    if not (harness.EIGEN_INCLUDE / "Eigen" / "Core").exists():
        pytest.skip(f"Eigen's headers are missing ({harness.EIGEN_INCLUDE})")
    from derive.bench import symforce_rival

    ks = [wrist["ours"][fn] for fn in DYNAMICS if ("symforce", fn) not in formulations.NOT_BUILT]
    assert [k.name for k in ks] == ["inverse_dynamics"]
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(symforce_spec(WRIST, ks)))
    res = subprocess.run(
        [sys.executable, "-m", "derive.bench.symforce_rival", str(spec), str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    made = json.loads(res.stdout.strip().splitlines()[-1])
    obj = tmp_path / "symforce_kernels.o"
    harness.compile_unit(Path(made["unit"]), obj, ["-O2", "-fPIC"], [harness.EIGEN_INCLUDE], tmp_path)
    subprocess.run(["g++", "-shared", "-o", str(tmp_path / "libsf.so"), str(obj), "-lm"], check=True)
    lib = ctypes.CDLL(str(tmp_path / "libsf.so"))
    for k in ks:
        variants = [v["variant"] for v in made["functions"][k.name]]
        assert variants == list(symforce_rival.DYNAMICS_VARIANTS)
        expected = _ours_outputs(wrist["py"], k, wrist["inputs"])
        for v in variants:
            got = _plain_c_outputs(lib, f"{v}_{k.name}", k, wrist["inputs"])
            assert max_difference(expected, got) < RELATIVE, v
    assert ("sympy", "forward_dynamics") in formulations.NOT_BUILT
    k = wrist["ours"]["inverse_dynamics"]
    so = _build(tmp_path, "sympy", "#include <math.h>\n" + rivals.sympy_rival(k).source)
    assert (
        max_difference(
            _ours_outputs(wrist["py"], k, wrist["inputs"]),
            _plain_c_outputs(so, "sympy_inverse_dynamics", k, wrist["inputs"]),
        )
        < RELATIVE
    )


def _build(tmp_path, name, text, cxx=False):
    c = tmp_path / (name + (".cc" if cxx else ".c"))
    c.write_text(text)
    lib = tmp_path / f"lib{name}.so"
    subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Werror", "-O2", "-fPIC", "-shared", "-o", str(lib), str(c), "-lm"], check=True
    )
    return ctypes.CDLL(str(lib))


def test_machine_sympy_and_ours_without_checks_agree(wrist, tmp_path):
    """SymPy cse+ccode of the model's tool_pose and tool_jacobian and of tool_ik's steps, and ours without
    checks of all three, equal ours."""
    inp, py = wrist["inputs"], wrist["py"]
    made = [rivals.sympy_rival(wrist["reference"][fn]) for fn in ("tool_pose", "tool_jacobian")]
    made.append(rivals.sympy_steps_rival(wrist["reference"]["tool_ik"]))
    so = _build(tmp_path, "sympy", "#include <math.h>\n" + "\n".join(r.source for r in made))
    for fn in MACHINE:
        k = wrist["ours"][fn]
        assert max_difference(_ours_outputs(py, k, inp), _plain_c_outputs(so, f"sympy_{fn}", k, inp)) < RELATIVE
    ks = [wrist["ours"][fn] for fn in MACHINE]
    text, _ = rivals.ours_nochecks_source(ks, "tricept", harness.environment())
    assert "return TRICEPT" not in text and "isfinite" not in text and "if (" not in text
    so = _build(tmp_path, "nochecks", text)
    for k in ks:
        assert (
            max_difference(_ours_outputs(py, k, inp), _plain_c_outputs(so, f"ours_nochecks_{k.name}", k, inp))
            < RELATIVE
        ), k.name


@pytest.mark.thorough
def test_machine_symforce_agrees_with_our_kernel(wrist, tmp_path):
    """SymForce's products of exponentials (sf.Matrix33 Rodrigues, sf.Rot3.from_angle_axis) for tool_pose,
    its jacobian for tool_jacobian, and tool_ik's closed form with symforce.logic blends, equal ours
    (SymForce in its own process, as in the bench)."""
    if not (harness.EIGEN_INCLUDE / "Eigen" / "Core").exists():
        pytest.skip(f"Eigen's headers are missing ({harness.EIGEN_INCLUDE})")
    ks = [wrist["ours"][fn] for fn in MACHINE]
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(symforce_spec(WRIST, ks)))
    res = subprocess.run(
        [sys.executable, "-m", "derive.bench.symforce_rival", str(spec), str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    made = json.loads(res.stdout.strip().splitlines()[-1])
    obj = tmp_path / "symforce_kernels.o"
    harness.compile_unit(Path(made["unit"]), obj, ["-O2", "-fPIC"], [harness.EIGEN_INCLUDE], tmp_path)
    subprocess.run(["g++", "-shared", "-o", str(tmp_path / "libsf.so"), str(obj), "-lm"], check=True)
    lib = ctypes.CDLL(str(tmp_path / "libsf.so"))
    for k in ks:
        variants = [v["variant"] for v in made["functions"][k.name]]
        assert variants == [v.key for v in formulations.variants(k.name, "symforce", plane=True)]
        expected = _ours_outputs(wrist["py"], k, wrist["inputs"])
        for v in variants:
            got = _plain_c_outputs(lib, f"{v}_{k.name}", k, wrist["inputs"])
            assert max_difference(expected, got) < RELATIVE, v


def test_machine_wrenfold_agrees_with_our_kernel(wrist, tmp_path):
    """wrenfold's products of exponentials for tool_pose, and tool_jacobian from them (J of the legs by
    the adjugate, q from the points and by the plane identity), each its own C++ unit, equal ours."""
    _need_wrenfold()
    from derive.bench import wrenfold_rival

    objs, made = [], {}
    for fn in ("tool_pose", "tool_jacobian"):
        made[fn] = wrenfold_rival.rivals(wrist["tf"], wrist["ours"][fn], wrist["wr"])
        assert [rv.variant for rv in made[fn]] == [v.key for v in formulations.variants(fn, "wrenfold", plane=True)]
        for rv in made[fn]:
            for rel, text in rv.headers.items():
                (tmp_path / "include" / rel).parent.mkdir(parents=True, exist_ok=True)
                (tmp_path / "include" / rel).write_text(text)
            src = tmp_path / f"{rv.variant}_{fn}{rv.suffix}"
            src.write_text(rv.source)
            objs.append(tmp_path / f"{rv.variant}_{fn}.o")
            harness.compile_unit(src, objs[-1], ["-O2", "-fPIC"], [tmp_path / "include"], tmp_path)
    subprocess.run(["g++", "-shared", "-o", str(tmp_path / "libwf.so"), *map(str, objs), "-lm"], check=True)
    lib = ctypes.CDLL(str(tmp_path / "libwf.so"))
    for fn, rvs in made.items():
        k = wrist["ours"][fn]
        expected = _ours_outputs(wrist["py"], k, wrist["inputs"])
        for rv in rvs:
            got = _plain_c_outputs(lib, f"{rv.variant}_{fn}", k, wrist["inputs"])
            assert max_difference(expected, got) < RELATIVE, rv.variant


def test_page_renders_the_whole_machine_section_only_when_present():
    """An older results file (no whole_machine) renders as before; a section's rows, titles and
    MISSED/met come from its own results."""
    results = json.loads((ROOT / "docs" / "benchmarks.json").read_text())
    assert "whole_machine" not in results or "## The whole machine" in report.render(results, "docs")
    older = {k: v for k, v in results.items() if k != "whole_machine"}
    assert "## The whole machine" not in report.render(older, "docs")
    tf, fn = results["target_flags"], results["functions"][0]
    t = results["timing"][tf][fn]
    section = {
        "geometry": "derive/geometries/tricept_hp1_wrist.toml",
        "functions": ["tool_pose"],
        "variants": {"tool_pose": results["variants"][fn]},
        "timing": {flags: {"tool_pose": results["timing"][flags][fn]} for flags in results["timing"]},
        "ops": results["ops"],
        "lower_bound": {f: {"tool_pose": lb[fn]} for f, lb in results["lower_bound"].items()},
        "ir_ops": {"tool_pose": results["ir_ops"][fn]},
        "object_ops": {
            f: {k.replace(fn, "tool_pose"): v for k, v in o.items() if k.endswith("/" + fn)}
            for f, o in results["object_ops"].items()
        },
        "generation_s": {
            k.replace(fn, "tool_pose"): v for k, v in results["generation_s"].items() if k.endswith("/" + fn)
        },
        "agreement": {k.replace(fn, "tool_pose"): v for k, v in results["agreement"].items() if k.endswith("/" + fn)},
        "not_built": {"symforce/tool_ik": "not built"},  # how a rival not built would read
        "wrist_inputs": {"margin": 0.05, "min_s2": 0.05, "ref_noise_rad": 0.1},
    }
    page = report.render({**older, "whole_machine": section}, "docs")
    assert "## The whole machine: `tool_pose`" in page and "Not timed, `symforce/tool_ik`" in page
    met = "met" if t["ratio"]["ours"] <= results["targets"]["tool_pose"] else "**MISSED**"
    row = next(line for line in page.splitlines() if line.startswith("| `tool_pose` (whole machine"))
    assert f"| {t['ratio']['ours']:.2f} | <= 0.8 | {met} |" in row


def _an_earlier_run(results: dict) -> dict:
    """The committed results as a run without wrenfold, the plane identity, the dynamics and
    regenerate's phases: those variants left out (each function's fastest rival and ratios
    summarised again from the passes kept, as the bench does), no whole-machine section, and
    regenerate timed one way only."""

    def kept(key: str) -> bool:
        return not key.startswith("wrenfold") and not report.is_plane(key.split("/")[0])

    r = json.loads(json.dumps(results))
    r["variants"] = {fn: [v for v in vs if kept(v["key"])] for fn, vs in r["variants"].items()}
    for flags, timing in r["timing"].items():
        benches = [
            {"function": fn, "variant": k, "ns": p}
            for fn, d in timing.items()
            for k, p in d["passes"].items()
            if kept(k)
        ]
        r["timing"][flags] = summarise({"benches": benches})
    r["object_ops"] = {f: {k: v for k, v in o.items() if kept(k)} for f, o in r["object_ops"].items()}
    for part in ("generation_s", "agreement", "rival_options"):
        if part in r:
            r[part] = {k: v for k, v in r[part].items() if kept(k)}
    r["machine"].pop("wrenfold", None)
    r.pop("whole_machine", None)
    r["regenerate_s"].pop("phases", None)
    r.pop("regenerate_over_s", None)
    return r


def test_page_renders_the_dynamics_rows_when_present():
    """A run whose whole-machine section holds inverse_dynamics (the default geometry has no [dynamics])
    says what the dynamics' rivals are, its inputs and the rivals not built, and its target row says
    MISSED or met from its own ratio; a run without them renders without them."""
    results = _an_earlier_run(json.loads((ROOT / "docs" / "benchmarks.json").read_text()))
    assert "The dynamics" not in report.render(results, "docs")
    tf, fn = results["target_flags"], results["functions"][0]
    new = "inverse_dynamics"

    def renamed(d):
        return {k.replace(fn, new): v for k, v in d.items() if k.endswith("/" + fn)}

    section = {
        "geometry": "derive/geometries/tricept_hp1_wrist.toml",
        "functions": [new],
        "variants": {new: results["variants"][fn]},
        "timing": {flags: {new: results["timing"][flags][fn]} for flags in results["timing"]},
        "ops": results["ops"],
        "lower_bound": {f: {new: lb[fn]} for f, lb in results["lower_bound"].items()},
        "ir_ops": {new: results["ir_ops"][fn]},
        "object_ops": {f: renamed(o) for f, o in results["object_ops"].items()},
        "generation_s": renamed(results["generation_s"]),
        "agreement": renamed(results["agreement"]),
        "not_built": {"sympy/forward_dynamics": "not built"},
        "wrist_inputs": {"margin": 0.05, "min_s2": 0.05, "ref_noise_rad": 0.1},
        "dynamics_inputs": {"rate_mm_s": 200.0, "rate_rad_s": 1.0, "accel_mm_s2": 2000.0, "accel_rad_s2": 10.0},
    }
    for ratio in (0.3, 0.9):
        r = json.loads(json.dumps(results))
        r["targets"][new] = 0.5
        section["timing"][tf][new] = {
            **results["timing"][tf][fn],
            "ratio": {**results["timing"][tf][fn]["ratio"], "ours": ratio},
        }
        page = report.render({**r, "whole_machine": section}, "docs")
        assert "## The whole machine: `inverse_dynamics`" in page and "has no `[dynamics]`, so" in page
        assert "- **The dynamics**" in page and "200.0 mm/s and\n  1.0 rad/s" in page
        assert "*CasADi AD, Lagrange's equations*" in page and "Not timed, `sympy/forward_dynamics`" in page
        row = next(line for line in page.splitlines() if line.startswith("| `inverse_dynamics` (whole machine"))
        assert f"| {ratio:.2f} | <= 0.5 | {'met' if ratio <= 0.5 else '**MISSED**'} |" in row


def test_page_renders_where_regenerate_spends_its_time_when_measured():
    """A run that timed regenerate both ways has a row for each, MISSED or met from its own CPU
    seconds, and the table of its phases; a run without them renders without them."""
    results = _an_earlier_run(json.loads((ROOT / "docs" / "benchmarks.json").read_text()))
    assert "Where `make regenerate`" not in report.render(results, "docs")
    r = json.loads(json.dumps(results))
    drawn = {"start-up (Python, imports, the geometry file)": 0.5, "figures": 7.25, "backend c": 0.25}
    r["regenerate_s"] = {"cpu": 11.5, "wall": 12.0, "all": [], "figures": "drawn", "phases": drawn}
    carried = {**drawn, "figures": 0.03}
    r["regenerate_over_s"] = {"cpu": 3.5, "wall": 4.0, "all": [], "figures": "carried over", "phases": carried}
    page = report.render(r, "docs")
    lines = page.splitlines()
    drawn_row = next(line for line in lines if line.startswith("| `make regenerate`, the figures drawn"))
    over_row = next(line for line in lines if line.startswith("| `make regenerate` over its own output"))
    assert "| 11.5 |" in drawn_row and "**MISSED**" in drawn_row
    assert "| 3.5 |" in over_row and "| met |" in over_row
    assert "## Where `make regenerate`'s CPU time goes" in page
    assert "| figures | 7.25 | 0.03 |" in lines and "| the whole `make regenerate` | 11.50 | 3.50 |" in lines


def _with_variant(results: dict, fn: str, key: str, like: str) -> dict:
    """A copy of a results file with variant ``key`` of ``fn`` added, its numbers those of ``like``."""
    r = json.loads(json.dumps(results))
    r["variants"][fn].append({"key": key, "conv": "plain"})
    for flags, t in r["timing"].items():
        for part in ("ns", "ratio", "passes"):
            t[fn][part][key] = t[fn][part][like]
        r["object_ops"][flags][f"{key}/{fn}"] = r["object_ops"][flags][f"{like}/{fn}"]
    r["generation_s"][f"{key}/{fn}"] = r["generation_s"][f"{like}/{fn}"]
    r["agreement"][f"{key}/{fn}"] = r["agreement"][f"{like}/{fn}"]
    return r


def test_page_lists_wrenfold_and_the_plane_identity_only_when_a_run_has_them():
    """A run without wrenfold and the plane identity renders without their bullets; a run with a
    wrenfold variant by the identity names both, its version, its row and the options it kept."""
    results = _an_earlier_run(json.loads((ROOT / "docs" / "benchmarks.json").read_text()))
    old = report.render(results, "docs")
    assert "**wrenfold**" not in old and "**p . R b_i = 0**" not in old and "wrenfold" not in old
    r = _with_variant(results, "jinv", "wrenfold_pl", "casadi_ir")
    r["machine"]["wrenfold"] = "0.5.3"
    r["rival_options"] = {"wrenfold_pl/jinv": {"factorization_passes": 3, "binarize_operations": True}}
    page = report.render(r, "docs")
    assert "**wrenfold**" in page and "**p . R b_i = 0**" in page and ", wrenfold 0.5.3, Eigen" in page
    assert "| `jinv` | wrenfold, R expanded, p . R b_i = 0 |" in page
    assert "Kept 3 factorisation passes, binary operations: `jinv` (R expanded, p . R b_i = 0)." in page
    r = _with_variant(results, "jinv", "casadi_ad_sc_pl", "casadi_ir")  # the identity without wrenfold
    page = report.render(r, "docs")
    assert "**p . R b_i = 0**" in page and "**wrenfold**" not in page
    assert "| `jinv` | CasADi AD, R from sin/cos, p . R b_i = 0 |" in page


def test_variant_titles():
    assert report.title("casadi_ad_sc_pl_adj") == "CasADi AD, R from sin/cos, p . R b_i = 0, J by adjugate"
    assert (
        report.title("symforce_poe_pl_inv")
        == "SymForce, product of exponentials, R expanded, p . R b_i = 0, J by inv()"
    )
    assert report.title("wrenfold_sc") == "wrenfold, R from sin/cos"
    assert report.title("sympy_pl") == "SymPy cse+ccode, trig-free, p . R b_i = 0"
    assert report.title("casadi_ad_sc_adj") == "CasADi AD, R from sin/cos, J by adjugate"  # as before
    assert report.title("casadi_lag_sc") == "CasADi AD, Lagrange's equations, R from sin/cos"
    assert report.title("symforce_lag") == "SymForce, Lagrange's equations, R expanded"


def test_machine_needs_a_wrist(tmp_path):
    """--machine with a rigid [tool] (no wrist angles to draw) is refused before any work."""
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "derive.bench",
            "--quick",
            "--machine",
            "tests/geometries/rigid_tool.toml",
            "--out",
            str(tmp_path / "bench"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert res.returncode == 2 and "has no [wrist]" in res.stderr and not (tmp_path / "bench").exists()


def test_docs_page_is_the_rendering_of_its_results_file():
    results = json.loads((ROOT / "docs" / "benchmarks.json").read_text())
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    assert report.is_ours_page(page.encode()) and report.is_ours_json((ROOT / "docs" / "benchmarks.json").read_bytes())
    assert report.render(results, "docs") == page
    # a full run: every default function that exists, both flag sets, the Python side
    assert not results["c_only"] and not results["quick"] and set(results["timing"]) == set(harness.FLAG_SETS)
    # every target's function is timed or listed absent (forward_dynamics, absent too, has no target)
    assert [f for f in results["absent"] if f in results["targets"]] == [
        f for f in results["targets"] if f not in results["functions"]
    ]


@pytest.mark.thorough
def test_a_quick_run_end_to_end(tmp_path):
    """`--quick` on one function: every variant is timed and checked against ours, the lower bound
    and the page are there, and the build folder is ours (manifest) and holds only what it lists."""
    out = tmp_path / "bench"
    res = subprocess.run(
        [sys.executable, "-m", "derive.bench", "--quick", "--functions", "ik_p", "tool_ik", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr
    r = json.loads((out / "results.json").read_text())
    assert r["functions"] == ["ik_p"] and r["absent"] == ["tool_ik"]
    # tool_ik, absent from the default geometry, timed on the shipped wrist in the whole-machine section
    w = r["whole_machine"]
    assert w["functions"] == ["tool_ik"] and w["geometry"] == "derive/geometries/tricept_hp1_wrist.toml"
    assert {"casadi", "casadi_ir"} <= set(w["timing"]["-O2"]["tool_ik"]["ns"])
    assert all(v < RELATIVE for v in w["agreement"].values())
    assert "## The whole machine: `tool_ik`" in (out / "results.md").read_text()
    t = r["timing"]["-O2"]["ik_p"]
    keys = [v["key"] for v in r["variants"]["ik_p"]]
    assert set(t["ns"]) == set(keys) and t["fastest"] not in ("ours", "ours_nochecks", "empty", "empty_casadi")
    assert {
        "casadi",
        "casadi_ir",
        "casadi_ad",
        "casadi_ad_sc",
        "symforce",
        "symforce_sc",
        "sympy",
        "wrenfold",
        "wrenfold_sc",
        "casadi_ad_pl",
        "symforce_pl",
        "wrenfold_pl",
        "sympy_pl",
    } <= set(keys)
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
    res = subprocess.run(
        [sys.executable, "-m", "derive.bench", "--quick", "--out", str(foreign)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert res.returncode != 0 and "not made by this generator" in res.stderr
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
