"""Generated kernels: against mpmath at 10,000 points, against an independent numpy model, and
under invalid, outside-workspace and singular inputs."""

import math
import subprocess

import numpy as np
import pytest

from derive import runtime, verification
from tests.conftest import GENERATED

OK, OUTSIDE, SINGULAR, INVALID = 0, 1, 2, 3
P0 = np.array([0.0, 0.0, 1479.6])  # the case study's start pose


# --- against the symbolic model in high precision -----------------------------------------------


@pytest.fixture(scope="module")
def ten_thousand(hp1_generated):
    return verification.verify(GENERATED, hp1_generated.derivation, hp1_generated.kernels, n=10_000, seed=99)


@pytest.mark.thorough
def test_every_kernel_matches_mpmath_at_10000_points(ten_thousand):
    report = verification.main_report(ten_thousand)
    print("\n" + report)
    assert {(r.language, r.precision) for r in ten_thousand} == {("c", "double"), ("c", "float"), ("python", "double")}
    assert all(r.points == 10_000 for r in ten_thousand)
    assert all(r.passed for r in ten_thousand), report


def test_tolerance_is_not_vacuous(hp1_generated, c_kernels):
    """A kernel that is off by a few ulps in one output entry is caught by the normwise bound."""
    k = next(k for k in hp1_generated.kernels if k.name == "ik_p")
    ref = verification.Reference(hp1_generated.derivation.numeric, hp1_generated.derivation.geometry)
    refs, scales, kappa, _ = ref.evaluate("ik_p", {"p": P0})
    status, got = c_kernels["double"].call("ik_p", {"p": P0})
    err = np.max(np.abs(got[0] - np.array([float(c) for c in refs[0]]))) / float(scales[0])
    assert status == OK and err / verification.UNIT_ROUNDOFF["double"] <= verification.ERROR_GROWTH
    bumped = got[0] * (1 + 300 * verification.UNIT_ROUNDOFF["double"])
    err = np.max(np.abs(bumped - np.array([float(c) for c in refs[0]]))) / float(scales[0])
    assert err / verification.UNIT_ROUNDOFF["double"] > verification.ERROR_GROWTH
    assert k.inputs[0].name == "p"


# --- an independent numpy model, straight from the attachment points -------------------------------


def _rot(al, be):
    ca, sa, cb, sb = np.cos(al), np.sin(al), np.cos(be), np.sin(be)
    Ry = np.array([[ca, 0, sa], [0, 1, 0], [-sa, 0, ca]])
    Rx = np.array([[1, 0, 0], [0, cb, sb], [0, -sb, cb]])  # R_x(-beta)
    return Ry @ Rx


def _x_of_p(p):
    return np.array([np.linalg.norm(p), math.atan2(p[0], p[2]), math.atan2(p[1], math.hypot(p[0], p[2]))])


def _legs(geo, p):
    r, al, be = _x_of_p(p)
    R = _rot(al, be)
    return np.array(
        [np.linalg.norm(p + R @ np.array(b) - np.array(a)) for a, b in zip(geo.base_points, geo.platform_points)]
    )


def _central(f, v, h):
    cols = []
    for j in range(3):
        dv = np.zeros(3)
        dv[j] = h
        cols.append((f(v + dv) - f(v - dv)) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.fixture(scope="module")
def poses(hp1):
    rng = np.random.default_rng(5)
    x = np.stack(
        [rng.uniform(*hp1.r_range, 200), rng.uniform(*hp1.alpha_range, 200), rng.uniform(*hp1.beta_range, 200)], axis=-1
    )
    p = np.stack(
        [
            x[:, 0] * np.sin(x[:, 1]) * np.cos(x[:, 2]),
            x[:, 0] * np.sin(x[:, 2]),
            x[:, 0] * np.cos(x[:, 1]) * np.cos(x[:, 2]),
        ],
        axis=-1,
    )
    return x, p


def test_case_study_start_pose(hp1, py_kernels, c_kernels):
    """q(p0) from the attachment points directly; the paper prints 1500 mm (integers)."""
    q_direct = _legs(hp1, P0)
    q_py, status = py_kernels.ik_p(P0, return_status=True)
    st, (q_c,) = c_kernels["double"].call("ik_p", {"p": P0})
    assert status == OK and st == OK
    np.testing.assert_allclose(q_py, q_direct, rtol=1e-13)
    np.testing.assert_allclose(q_c, q_direct, rtol=1e-13)
    assert np.all(np.abs(q_py - 1500.0) < 0.5)  # the paper's claim, to its printed precision


def test_against_independent_numpy_model(hp1, py_kernels, poses):
    """Leg lengths from |p + R b - a|; Jacobians against central differences.  With h = 1e-3 mm
    the truncation error is h^2/6 |q'''| ~ 1e-10 (|q'''| < 1e-3 /mm^2 here) and the rounding
    error eps |q| / h ~ 3e-10, so 1e-8 absolute on entries of order one is a safe bound."""
    x, p = poses
    q = py_kernels.ik_p(p)
    np.testing.assert_allclose(q, np.array([_legs(hp1, pi) for pi in p]), rtol=1e-13)
    np.testing.assert_allclose(py_kernels.ik_x(x), q, rtol=1e-13)
    np.testing.assert_allclose(py_kernels.p_of_x(x), p, rtol=1e-13, atol=1e-10)
    np.testing.assert_allclose(py_kernels.x_of_p(p), x, rtol=1e-13, atol=1e-13)
    jinv = py_kernels.jinv(p)
    ja = py_kernels.jinv_analytic(x)
    ta = py_kernels.ta(p)
    for i in range(len(p)):
        np.testing.assert_allclose(jinv[i], _central(lambda v: _legs(hp1, v), p[i], 1e-3), atol=1e-8)
        np.testing.assert_allclose(ta[i], _central(_x_of_p, p[i], 1e-3), atol=1e-8)
        np.testing.assert_allclose(ja[i] @ ta[i], jinv[i], atol=1e-13)
        R = py_kernels.rotation(x[i])
        np.testing.assert_allclose(R, _rot(x[i, 1], x[i, 2]), atol=1e-15)


def test_analytic_jacobian_against_differences(hp1, py_kernels, poses):
    """dq/dx by central differences in each coordinate: steps 1e-3 mm for r, 1e-6 rad for angles."""
    x, _ = poses
    steps = np.array([1e-3, 1e-6, 1e-6])
    ja = py_kernels.jinv_analytic(x)
    for i in range(len(x)):
        cols = []
        for j in range(3):
            dv = np.zeros(3)
            dv[j] = steps[j]
            cols.append((py_kernels.ik_x(x[i] + dv) - py_kernels.ik_x(x[i] - dv)) / (2 * steps[j]))
        fd = np.stack(cols, axis=-1)
        # rounding: eps |q| / h ~ 2e-16 * 1500 / 1e-6 = 3e-7 in the angle columns (entries ~ 1e3 mm/rad)
        np.testing.assert_allclose(ja[i], fd, rtol=1e-8, atol=1e-6)


def test_jacobian_statics_and_cldk_definitions(py_kernels, poses):
    _, p = poses
    jinv, jac = py_kernels.jinv(p), py_kernels.jacobian(p)
    np.testing.assert_allclose(jac @ jinv, np.broadcast_to(np.eye(3), jinv.shape), atol=1e-12)
    rng = np.random.default_rng(8)
    tau, v = rng.normal(size=p.shape) * 100, rng.normal(size=p.shape)
    f = py_kernels.statics(p, tau)
    # virtual work: f . v = tau . (J^-1 v)
    np.testing.assert_allclose(np.sum(f * v, -1), np.sum(tau * np.einsum("nij,nj->ni", jinv, v), -1), rtol=1e-11)
    K = np.diag([500.0, 400.0, 300.0])
    qd = py_kernels.ik_p(p) + rng.normal(size=p.shape)
    qdd = rng.normal(size=p.shape) * 10
    pn, vv, e = py_kernels.cldk_step_inverse(p, qd, qdd, K, 1e-3)
    np.testing.assert_allclose(e, qd - py_kernels.ik_p(p), atol=1e-12)
    np.testing.assert_allclose(vv, np.einsum("nij,nj->ni", jac, qdd + e @ K.T), rtol=1e-11)
    np.testing.assert_allclose(pn, p + 1e-3 * vv, rtol=1e-15)
    pn, vv, e = py_kernels.cldk_step_transpose(p, qd, qdd, K, 1e-3)
    np.testing.assert_allclose(vv, np.einsum("nji,nj->ni", jinv, e @ K.T), rtol=1e-11)


def test_c_and_python_agree(hp1_generated, py_kernels, c_kernels, poses):
    x, p = poses
    for name in ("ik_p", "jinv", "jacobian", "ta"):
        py = getattr(py_kernels, name)(p)
        for i in range(0, len(p), 10):
            st, (c,) = c_kernels["double"].call(name, {"p": p[i]})
            assert st == OK
            np.testing.assert_allclose(c, np.ravel(py[i]), rtol=1e-14, atol=1e-15)


# --- statuses ---------------------------------------------------------------------------------------

SENTINEL = 12345.0


def _call_all(ck, args):
    out = {}
    for name, k in ck.kernels.items():
        kargs = {a.name: args[a.name] for a in k.inputs}
        out[name] = ck.call(name, kargs, sentinel=SENTINEL)
    return out


def _good_args():
    return {
        "p": P0.copy(),
        "x": np.array([1200.0, 0.2, -0.1]),
        "tau": np.ones(3),
        "qd": np.full(3, 1500.0),
        "qd_dot": np.zeros(3),
        "K": 500 * np.eye(3).ravel(),
        "dt": 1e-3,
        "u": np.array([0.3, -0.2, 1.0]),
    }


@pytest.mark.parametrize("precision", ["double", "float"])
def test_good_inputs_are_ok(c_kernels, precision):
    for name, (st, outs) in _call_all(c_kernels[precision], _good_args()).items():
        assert st == OK, name
        assert all(np.all(np.isfinite(o)) and not np.any(o == SENTINEL) for o in outs), name


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize(
    "key,bad",
    [
        ("p", [np.nan, 0, 1000]),
        ("p", [0, np.inf, 1000]),
        ("p", [0, 1000, 0]),
        ("x", [np.nan, 0, 0]),
        ("x", [-1000, 0, 0]),
        ("x", [1000, 0, math.pi / 2 + 0.1]),
        ("tau", [np.nan, 0, 0]),
        ("qd", [1500, np.inf, 0]),
        ("K", [np.nan] * 9),
        ("dt", 0.0),
        ("dt", -1e-3),
        ("dt", np.nan),
        ("u", [0, 0, 0]),
        ("u", [np.nan, 0, 1]),
    ],
)
def test_invalid_input_leaves_outputs_untouched(c_kernels, precision, key, bad):
    args = _good_args()
    args[key] = np.array(bad, dtype=float) if key != "dt" else bad
    hit = 0
    for name, k in c_kernels[precision].kernels.items():
        if key not in [a.name for a in k.inputs]:
            continue
        st, outs = c_kernels[precision].call(name, {a.name: args[a.name] for a in k.inputs}, sentinel=SENTINEL)
        assert st == INVALID, (name, st)
        assert all(np.all(o == SENTINEL) for o in outs), name
        hit += 1
    assert hit > 0


def test_outside_workspace_still_computes(c_kernels, py_kernels):
    p = np.array([0.0, 0.0, 1700.0])  # r beyond r_max = 1530
    for name in ("ik_p", "jinv", "jacobian", "ta"):
        st, (out,) = c_kernels["double"].call(name, {"p": p}, sentinel=SENTINEL)
        assert st == OUTSIDE and np.all(np.isfinite(out)), name
        py, status = getattr(py_kernels, name)(p, return_status=True)
        assert status == OUTSIDE
        np.testing.assert_allclose(np.ravel(py), out, rtol=1e-14)
    x = np.array([1200.0, 1.2, 0.0])  # alpha beyond 60 deg
    st, (out,) = c_kernels["double"].call("ik_x", {"x": x}, sentinel=SENTINEL)
    assert st == OUTSIDE and np.all(np.isfinite(out))


def test_python_reports_status_and_nan(py_kernels):
    p = np.array([[0.0, 0.0, 1479.6], [np.nan, 0.0, 1000.0], [0.0, 1000.0, 0.0], [0.0, 0.0, 1700.0]])
    jinv, status = py_kernels.jinv(p, return_status=True)
    assert status.tolist() == [OK, INVALID, INVALID, OUTSIDE]
    assert np.all(np.isfinite(jinv[[0, 3]])) and np.all(np.isnan(jinv[[1, 2]]))
    pn, v, e, status = py_kernels.cldk_step_transpose(
        p[0], [1500.0] * 3, [0.0] * 3, 500 * np.eye(3), -1.0, return_status=True
    )
    assert status == INVALID and np.all(np.isnan(pn))
    with pytest.raises(ValueError, match=r"p must have shape \(\.\.\., 3\)"):
        py_kernels.ik_p([1.0, 2.0])
    assert py_kernels.GEOMETRY["name"] == "tricept" and py_kernels.Status.SINGULAR == SINGULAR


def _everything_singular(hp1_generated, tmp_path):
    """The C with the tolerance set to 2 (above the Hadamard bound of 1): every J^-1 counts as
    singular."""
    lib = tmp_path / "libtricept_sing.so"
    subprocess.run(
        [
            "gcc",
            *runtime.STRICT_FLAGS,
            "-O2",
            "-fPIC",
            "-shared",
            "-DTRICEPT_SINGULAR_TOL=2.0",
            "-o",
            str(lib),
            str(GENERATED / "c" / "tricept.c"),
            "-lm",
        ],
        check=True,
    )
    return runtime.CLibrary(lib, "tricept", hp1_generated.kernels, "double")


def test_singular_status_leaves_outputs_untouched(hp1_generated, tmp_path):
    """Where every J^-1 counts as singular the functions that invert it must return SINGULAR and
    leave their outputs alone."""
    ck = _everything_singular(hp1_generated, tmp_path)
    res = _call_all(ck, _good_args())
    for name, (st, outs) in res.items():
        inverts = name in ("jacobian", "cldk_step_inverse", "ratios", "manipulability")
        assert st == (SINGULAR if inverts else OK), name
        if inverts:
            assert all(np.all(o == SENTINEL) for o in outs)


def test_invalid_input_keeps_its_precedence_where_the_finiteness_test_is_deferred(
    hp1_generated, py_kernels, tmp_path, monkeypatch
):
    """cldk_step_inverse tests qd, qd_dot, K and dt for NaN and inf only where a check fails or on
    its outputs (derive.lowering.defer_finiteness): where J^-1 is singular as well, a non-finite
    entry of each still gives INVALID_INPUT, not SINGULAR (INVALID_INPUT > SINGULAR), in C and in
    Python, the outputs untouched."""
    ck = _everything_singular(hp1_generated, tmp_path)
    monkeypatch.setattr(py_kernels, "SINGULAR_TOL2", 4.0)  # the Python twin's tolerance, squared
    k = next(k for k in hp1_generated.kernels if k.name == "cldk_step_inverse")
    good = {a.name: _good_args()[a.name] for a in k.inputs}
    assert ck.call(k.name, good)[0] == SINGULAR
    py_good = {**good, "K": np.reshape(good["K"], (3, 3))}
    assert py_kernels.cldk_step_inverse(*py_good.values(), return_status=True)[-1] == SINGULAR
    for name in ("qd", "qd_dot", "K", "dt"):
        for j in range(np.size(good[name])):
            for bad in (math.nan, math.inf, -math.inf):
                args = {n: np.array(v, dtype=np.float64, copy=True) for n, v in good.items()}
                args[name].reshape(-1)[j] = bad
                st, outs = ck.call(k.name, args, sentinel=SENTINEL)
                assert st == INVALID and all(np.all(o == SENTINEL) for o in outs), (name, j, bad, st)
                py = {**args, "K": np.reshape(args["K"], (3, 3))}
                assert py_kernels.cldk_step_inverse(*py.values(), return_status=True)[-1] == INVALID, (name, j, bad)


# --- the C as firmware C -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "flags", [["-O0"], ["-O2"], ["-O3"], ["-O2", "-DTRICEPT_USE_FLOAT"], ["-Os", "-DTRICEPT_USE_FLOAT"]]
)
def test_c_builds_warning_free(tmp_path, flags):
    subprocess.run(
        ["gcc", *runtime.STRICT_FLAGS, *flags, "-c", str(GENERATED / "c" / "tricept.c"), "-o", str(tmp_path / "t.o")],
        check=True,
    )


def test_header_is_self_contained(tmp_path):
    src = tmp_path / "use.c"
    src.write_text(
        '#include "tricept.h"\n'
        "int main(void) { tricept_real q[3]; const tricept_real p[3] = {0, 0, 1479.6};\n"
        "  return tricept_ik_p(p, q) == TRICEPT_OK ? 0 : 1; }\n"
    )
    subprocess.run(
        [
            "gcc",
            *runtime.STRICT_FLAGS,
            "-I",
            str(GENERATED / "c"),
            str(src),
            str(GENERATED / "c" / "tricept.c"),
            "-lm",
            "-o",
            str(tmp_path / "use"),
        ],
        check=True,
    )
    subprocess.run([str(tmp_path / "use")], check=True)


def _function_bodies(text):
    bodies, name, depth, buf = {}, None, 0, []
    for line in text.splitlines():
        if line.startswith("tricept_status tricept_") and not line.endswith(";"):
            name = line.split("tricept_status tricept_")[1].split("(")[0]
        if name:
            buf.append(line)
            depth += line.count("{") - line.count("}")
            if depth == 0 and "}" in line:
                bodies[name], name, buf = "\n".join(buf), None, []
    return bodies


def test_c_is_pow_free_and_trig_free_in_p(hp1_generated):
    bodies = _function_bodies((GENERATED / "c" / "tricept.c").read_text())
    assert set(bodies) == {k.name for k in hp1_generated.kernels} | {"dk_newton"}  # dk_newton: templates/c
    for name, body in bodies.items():
        assert "pow(" not in body and "malloc" not in body and "static " not in body, name
        trig = any(f"TRICEPT_{f}(" in body for f in ("SIN", "COS", "ATAN2"))
        takes_x = "const tricept_real x[3]" in body.splitlines()[0]
        assert trig == (takes_x or name == "x_of_p"), name


def test_generated_files_have_the_banner():
    for rel in ("c/tricept.h", "c/tricept.c", "python/tricept.py", "REPORT.md"):
        head = "\n".join((GENERATED / rel).read_text().splitlines()[:12])
        assert "DO NOT EDIT" in head and "tricept_hp1.toml" in head and "sha256" in head, rel
        assert "Operations per call" in head, rel


@pytest.mark.parametrize("flags", [[], ["-DTRICEPT_USE_FLOAT"]])
def test_firmware_docs_embedding_example_compiles(tmp_path, flags):
    """The first C listing of docs/firmware.md, the one-tick example."""
    from tests.conftest import ROOT

    text = (ROOT / "docs" / "firmware.md").read_text()
    example = text.split("```c\n", 1)[1].split("```", 1)[0]
    (tmp_path / "example.c").write_text(example)
    subprocess.run(
        [
            "gcc",
            *runtime.STRICT_FLAGS,
            *flags,
            "-I",
            str(GENERATED / "c"),
            "-c",
            str(tmp_path / "example.c"),
            "-o",
            str(tmp_path / "example.o"),
        ],
        check=True,
    )


def test_c_loads_each_input_from_its_own_index(hp1):
    """An input entry the kernel never reads leaves a gap: the entries after it are still loaded
    from their own index (tool_ik for a two-axis wrist reads only part of T)."""
    import sympy as sp

    from derive.backends import RenderContext, c
    from derive.kernels import Arg, Kernel
    from derive.lowering import lower

    v = sp.symbols("v0:3", real=True)
    k = Kernel("gap", "Reads v[2] only", "-", [Arg("v", v, "a vector")])
    k.output("w", [v[2] * 2], "twice v[2]", ())
    text = c.render(RenderContext(hp1, [lower(k)]))["c/tricept.c"]
    assert "const tricept_real v2 = v[2];" in text
    assert "v[0]" not in text and "v[1]" not in text
