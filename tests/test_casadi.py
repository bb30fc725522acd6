"""The exported CasADi functions: they load, agree with the C and Python kernels and with the
model in mpmath, their derivatives agree with SymPy's, and the geometry-input variants give
sensitivities that agree with finite differences."""

import casadi as ca
import mpmath
import numpy as np
import pytest
import sympy as sp

from derive import geometry, verification
from derive.autodiff import sx as casadi_export
from derive.backends import casadi as casadi_backend
from derive.model import parallel as M
from tests import docs_facts
from tests.conftest import GENERATED, SKEWED

U = verification.UNIT_ROUNDOFF["double"]
N_POINTS = 300


@pytest.fixture(scope="module")
def loaded():
    return {fn: ca.Function.load(str(GENERATED / "casadi" / f"tricept_{fn}.casadi")) for fn in casadi_export.EXPORTED}


@pytest.fixture(scope="module")
def inputs(hp1):
    return verification.random_inputs(hp1, N_POINTS, seed=606)


def _unit(rng, n):
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


_call = casadi_export.call_flat  # flat, row-major arguments and outputs, as the C API's


def test_every_file_loads_with_the_c_api_signature(loaded, hp1_generated):
    by_name = {k.name: k for k in hp1_generated.kernels}
    for fn, f in loaded.items():
        assert f.name() == f"tricept_{fn}"
        if fn == "ratios":
            assert (f.name_in(), f.name_out()) == (["p", "u"], ["nu", "phi"])
            continue
        k = by_name[fn]
        assert f.name_in() == [a.name for a in k.inputs] and f.name_out() == [a.name for a in k.outputs]
        for i, a in enumerate(k.inputs):
            assert f.size_in(i) == ((3, 3) if a.shape == (3, 3) else (a.size, 1))


def test_against_the_c_and_python_kernels_and_mpmath(loaded, hp1_generated, inputs, c_kernels, py_kernels):
    """At random points (5 % of them outside the workspace, where the kernels still compute), each
    CasADi output is within the kernels' own bound 2^7 u kappa (see derive.verification) of the model in
    mpmath, and so within twice that of the C (double) and Python kernels."""
    ref = verification.Reference(hp1_generated.derivation.numeric, hp1_generated.derivation.geometry)
    ik_q = np.array([_call(loaded["ik_p"], {"p": p})[0] for p in inputs["p"]])
    worst = {}
    for k in hp1_generated.kernels:
        if k.name not in loaded:
            continue
        py_fn = getattr(py_kernels, k.name)
        for i in range(N_POINTS):
            args = verification.kernel_inputs(k, inputs, i, ik_q)
            got = _call(loaded[k.name], args)
            status, c_out = c_kernels["double"].call(k.name, args)
            py_args = [np.reshape(args[a.name], (3, 3)) if a.name == "K" else args[a.name] for a in k.inputs]
            py_res = py_fn(*py_args)
            py_out = [np.ravel(o) for o in (py_res if isinstance(py_res, tuple) else (py_res,))]
            assert status in (0, 1)
            refs, scales, kappa, _ = ref.evaluate(k.name, args)
            for g, c, py, rv, sc in zip(got, c_out, py_out, refs, scales):
                sc = np.broadcast_to(np.array([float(s) for s in np.ravel([sc])]), g.shape)
                bound = verification.ERROR_GROWTH * U * kappa
                to_ref = np.max(np.abs(g - np.array([float(v) for v in rv])) / sc) / bound
                assert to_ref <= 1, (k.name, i, to_ref)
                assert np.max(np.abs(g - c) / sc) <= 2 * bound and np.max(np.abs(g - py) / sc) <= 2 * bound
                worst[k.name] = max(worst.get(k.name, 0.0), to_ref)
    assert set(worst) == set(casadi_export.EXPORTED)
    print({k: f"{v * verification.ERROR_GROWTH:.2f} u kappa" for k, v in worst.items()})


def test_ratios_against_mpmath(loaded, hp1_generated, inputs):
    """nu = |u|/|J^-1 u| and phi = |u|/|J^T u|.  Normwise, the computed J^-1 u is off by some
    u |J^-1| |u| and |J^-1 u| >= sigma_min |u|, so the relative error of nu is below ~u kappa; phi,
    through the inverse, likewise; the bound is the kernels' 2^7 u kappa."""
    ref = verification.Reference(hp1_generated.derivation.numeric, hp1_generated.derivation.geometry)
    rng = np.random.default_rng(3)
    us = _unit(rng, N_POINTS) * rng.uniform(0.1, 10.0, (N_POINTS, 1))
    worst = 0.0
    for p, u in zip(inputs["p"], us):
        nu, phi = _call(loaded["ratios"], {"p": p, "u": u})
        with mpmath.workdps(verification.DIGITS):
            B = ref.base(("p", tuple(float(c) for c in p)))
            um = mpmath.matrix([mpmath.mpf(float(c)) for c in u])
            kappa = float(mpmath.mnorm(B["Ji"], "inf") * mpmath.mnorm(B["J"], "inf"))
            nu_ref = mpmath.norm(um) / mpmath.norm(B["Ji"] * um)
            phi_ref = mpmath.norm(um) / mpmath.norm(B["J"].T * um)
        for got, want in ((nu, nu_ref), (phi, phi_ref)):
            err = abs(float(got[0]) - float(want)) / float(want) / (U * kappa)
            worst = max(worst, err)
    assert worst <= verification.ERROR_GROWTH, worst


# --- derivatives: CasADi's jacobian() against SymPy's ------------------------------------------


@pytest.fixture(scope="module")
def symbolic(hp1_generated):
    """SymPy's dq/dp, dq/dx, d^2q/dp^2, T_A(p) and dT_A/dp, lambdified for numpy."""
    m = hp1_generated.derivation.numeric

    def d_by_p(mat):
        return sp.Array([[[sp.diff(mat[i, j], M.P[k]) for k in range(3)] for j in range(3)] for i in range(3)])

    lam = lambda e, v: (lambda f: lambda a: np.array(f(*a), dtype=float))(sp.lambdify(v, e, "numpy", cse=True))  # noqa: E731
    return {
        "Jd": lam(m.jinv_direct, M.P),
        "JA": lam(m.jinv_analytic, M.X),
        "H": lam(d_by_p(m.jinv_direct), M.P),
        "TA": lam(m.ta_p, M.P),
        "dTA": lam(d_by_p(m.ta_p), M.P),
        "q": lam(m.q_p, M.P),
    }


def _reference_derivatives(fn, args, s):
    """{(output, input): d output / d input} in the natural shapes (output shape + input shape),
    from SymPy's first and second derivatives of q(p) by the chain rule."""
    if fn == "ik_x":
        return {("q", "x"): s["JA"](args["x"])}
    p = args["p"]
    Jd, H = s["Jd"](p), s["H"](p)  # H[i, j, k] = d Jd[i, j] / d p_k
    J = np.linalg.inv(Jd)
    dJ = -np.einsum("ia,abk,bj->ijk", J, H, J)  # d J / d p_k = -J (d Jd / d p_k) J
    if fn == "ik_p":
        return {("q", "p"): Jd}
    if fn == "jinv":
        return {("Jinv", "p"): H}
    if fn == "jacobian":
        return {("J", "p"): dJ}
    if fn == "ta":
        return {("TA", "p"): s["dTA"](p)}
    if fn == "ratios":
        u = args["u"]
        un = np.linalg.norm(u)
        out = {}
        for name, A, dA in (("nu", Jd, H), ("phi", J.T, np.transpose(dJ, (1, 0, 2)))):
            w = A @ u
            wn = np.linalg.norm(w)
            out[(name, "p")] = -un * np.einsum("i,ijk,j->k", w, dA, u) / wn**3
            out[(name, "u")] = u / (un * wn) - un * (A.T @ w) / wn**3
        return out
    qd, qdd, K, dt = args["qd"], args["qd_dot"], np.reshape(args["K"], (3, 3)), float(args["dt"])
    e = qd - s["q"](p).ravel()
    eye = np.eye(3)
    if fn == "cldk_step_inverse":
        w = qdd + K @ e
        v = J @ w
        dv = {
            "p": np.einsum("ijk,j->ik", dJ, w) - J @ K @ Jd,
            "qd": J @ K,
            "qd_dot": J,
            "K": np.einsum("ia,b->iab", J, e),
            "dt": np.zeros(3),
        }
    else:
        v = Jd.T @ K @ e
        dv = {
            "p": np.einsum("jik,j->ik", H, K @ e) - Jd.T @ K @ Jd,
            "qd": Jd.T @ K,
            "qd_dot": np.zeros((3, 3)),
            "K": np.einsum("ai,b->iab", Jd, e),
            "dt": np.zeros(3),
        }
    de = {"p": -Jd, "qd": eye, "qd_dot": np.zeros((3, 3)), "K": np.zeros((3, 3, 3)), "dt": np.zeros(3)}
    out = {}
    for name in dv:
        out[("v", name)] = dv[name]
        out[("e", name)] = de[name]
        out[("p_next", name)] = dt * dv[name] + (eye if name == "p" else 0)
    out[("p_next", "dt")] = v
    return out


def _casadi_jacobians(f, args):
    """{(output, input): block} from f.jacobian(), reshaped from CasADi's column-major vec()."""
    jf = f.jacobian()
    vals = {name: (np.reshape(v, (3, 3)) if name == "K" else v) for name, v in args.items()}
    res = jf(**vals)
    out = {}
    for i, oname in enumerate(f.name_out()):
        for j, iname in enumerate(f.name_in()):
            so = () if f.numel_out(i) == 1 else ((3, 3) if f.size_out(i) == (3, 3) else (f.numel_out(i),))
            si = () if f.numel_in(j) == 1 else ((3, 3) if f.size_in(j) == (3, 3) else (f.numel_in(j),))
            block = np.array(ca.densify(res[f"jac_{oname}_{iname}"]))
            out[(oname, iname)] = np.reshape(block, so + si, order="F")
    return out


def test_jacobian_of_every_function_matches_sympy(loaded, hp1_generated, inputs, symbolic):
    """Both sides are double evaluations of differentiated straight-line programs; second
    derivatives of q and the derivative of J = (J^-1)^-1 amplify rounding by up to kappa^2, so
    each block must agree to 2^7 u kappa^2 relative to its largest entry.  A wrong derivative is
    off by O(1)."""
    rng = np.random.default_rng(8)
    us = _unit(rng, N_POINTS)
    ik_q = np.array([_call(loaded["ik_p"], {"p": p})[0] for p in inputs["p"]])
    by_name = {k.name: k for k in hp1_generated.kernels}
    worst = {}
    for fn, f in loaded.items():
        for i in range(0, N_POINTS, 10):
            if fn == "ratios":
                args = {"p": inputs["p"][i], "u": us[i]}
            else:
                args = verification.kernel_inputs(by_name[fn], inputs, i, ik_q)
            kappa = np.linalg.cond(symbolic["Jd"](inputs["p"][i]), np.inf)
            got, want = _casadi_jacobians(f, args), _reference_derivatives(fn, args, symbolic)
            assert set(want) <= set(got)
            for key, ref_block in want.items():
                scale = max(np.max(np.abs(ref_block)), np.max(np.abs(got[key])), 1e-300)
                err = np.max(np.abs(got[key] - ref_block)) / scale / (U * kappa**2)
                assert err <= verification.ERROR_GROWTH, (fn, key, i, err)
                worst[fn] = max(worst.get(fn, 0.0), err)
    assert set(worst) == set(casadi_export.EXPORTED)
    print({k: f"{v:.3f} (limit {verification.ERROR_GROWTH:.0f}) u kappa^2" for k, v in worst.items()})
    docs_facts.check("casadi.jacobian_err", max(worst.values()), ".1f")  # docs/casadi.md quotes it


# --- the geometry as an input -------------------------------------------------------------------

PROBES = ("ik_p", "jinv", "ratios")


@pytest.fixture(scope="module")
def sides(hp1):
    return casadi_export.geometry_functions(hp1, "sides", PROBES)


@pytest.fixture(scope="module")
def points(hp1):
    return casadi_export.geometry_functions(hp1, "points", PROBES)


def _n_params(kind):
    return 2 if kind == "sides" else 18


def _geo_args(kind, theta):
    """The variant's geometry inputs from a parameter vector: (a, b), or the rows a_1..a_3 then
    b_1..b_3 (18 numbers, row-major); theta may be numeric or SX."""
    if kind == "sides":
        return [theta[0], theta[1]]
    return [ca.reshape(theta[9 * k : 9 * k + 9], 3, 3).T for k in range(2)]


def _probe(kind, fns, p, u):
    """theta -> (q, J^-1 row-major, nu, phi) and its AD Jacobian, as one CasADi function."""
    theta = ca.SX.sym("theta", _n_params(kind))
    geo = _geo_args(kind, theta)
    nu, phi = fns["ratios"](p, u, *geo)
    vals = ca.vertcat(fns["ik_p"](p, *geo), ca.vec(fns["jinv"](p, *geo).T), nu, phi)
    return ca.Function("probe", [theta], [vals, ca.jacobian(vals, theta)])


def _param_vector(kind, geo):
    if kind == "sides":
        return np.array([geo.base_side, geo.platform_side])
    return np.concatenate([np.ravel(geo.base_points), np.ravel(geo.platform_points)])


@pytest.mark.parametrize("kind", ["sides", "points"])
def test_geometry_variants_equal_the_exported_functions(kind, sides, points, loaded, hp1, inputs):
    """At HP1's parameters the variant is the same function as the export (both are the model;
    they differ only by CSE order), to a few ulps of the values' size."""
    fns = sides if kind == "sides" else points
    geo = _geo_args(kind, _param_vector(kind, hp1))
    rng = np.random.default_rng(12)
    for p, u in zip(inputs["p"][:50], _unit(rng, 50)):
        for name in PROBES:
            args = (p, u) if name == "ratios" else (p,)
            for got, want in (
                zip(fns[name](*args, *geo), loaded[name](*args))
                if name == "ratios"
                else [(fns[name](*args, *geo), loaded[name](*args))]
            ):
                got, want = np.array(got), np.array(want)
                assert np.max(np.abs(got - want)) <= 1e-12 * max(np.max(np.abs(want)), 1.0), name


def test_points_variant_equals_a_non_equilateral_geometry():
    skewed = geometry.load(SKEWED)
    numeric = casadi_export.functions(M.derive(skewed))
    pts = casadi_export.geometry_functions(skewed, "points", ("ik_p", "jinv"))
    base, plat = np.array(skewed.base_points), np.array(skewed.platform_points)
    for p in verification.random_inputs(skewed, 30, seed=4)["p"]:
        for name in ("ik_p", "jinv"):
            want, got = np.array(numeric[name](p)), np.array(pts[name](p, base, plat))
            assert np.max(np.abs(got - want)) <= 1e-12 * max(np.max(np.abs(want)), 1.0)


@pytest.mark.parametrize("kind", ["sides", "points"])
def test_sensitivities_to_the_geometry_match_finite_differences(kind, sides, points, hp1, inputs):
    """d(q, J^-1, nu, phi)/d(parameter) by AD against central differences of the same outputs.
    With h = 1e-3 mm on parameters of some 100 mm the truncation error is ~(h/100)^2 ~ 1e-10 and
    the rounding error ~u |f| / h ~ 1e-12 relative; 1e-6 of each row's largest entry is far above
    both and far below the O(1) error of a wrong derivative."""
    fns = sides if kind == "sides" else points
    theta = _param_vector(kind, hp1)
    h = 1e-3
    rng = np.random.default_rng(21)
    for p, u in zip(inputs["p"][:5], _unit(rng, 5)):
        probe = _probe(kind, fns, p, u)
        ad = np.array(probe(theta)[1])
        fd = np.empty_like(ad)
        for j in range(theta.size):
            dt = np.zeros(theta.size)
            dt[j] = h
            fd[:, j] = np.ravel(np.array(probe(theta + dt)[0]) - np.array(probe(theta - dt)[0])) / (2 * h)
        scale = np.maximum(np.max(np.abs(fd), axis=1, keepdims=True), 1e-12)
        err = np.max(np.abs(ad - fd) / scale)
        print(f"{kind}: AD vs FD {err:.2e}")
        assert err <= 1e-6
        assert np.max(np.abs(fd)) > 1e-4  # the geometry does move these outputs


def test_side_sensitivities_match_differences_of_rebuilt_geometries(sides, hp1, inputs):
    """The same sensitivities against central differences of functions built afresh from geometry
    files with a +- h and b +- h (the numeric pipeline, not the symbolic-parameter one)."""
    h = 1e-2
    data = {
        "name": "probe",
        "base": {"side": hp1.base_side},
        "platform": {"side": hp1.platform_side},
        "workspace": {"r": list(hp1.r_range), "alpha_deg": list(hp1.alpha_deg), "beta_deg": list(hp1.beta_deg)},
    }
    u = np.array([0.3, -0.5, 0.81])
    u /= np.linalg.norm(u)
    pts = inputs["p"][:5]
    theta = _param_vector("sides", hp1)
    probes = [_probe("sides", sides, p, u) for p in pts]
    for j, key in enumerate(("base", "platform")):
        vals = []
        for sign in (1, -1):
            geo = geometry.from_dict({**data, key: {"side": theta[j] + sign * h}})
            fns = casadi_export.functions(M.derive(geo))
            vals.append(
                [
                    np.concatenate(
                        [
                            np.ravel(np.array(fns["ik_p"](p))),
                            np.ravel(np.array(fns["jinv"](p))),
                            [float(v) for v in fns["ratios"](p, u)],
                        ]
                    )
                    for p in pts
                ]
            )
        for probe, plus, minus in zip(probes, *vals):
            ad = np.ravel(np.array(probe(theta)[1])[:, j])
            fd = (plus - minus) / (2 * h)
            assert np.max(np.abs(ad - fd)) <= 1e-6 * np.max(np.abs(fd)), (key, ad, fd)


# --- the examples of docs/casadi.md ----------------------------------------------------------------


def _docs_casadi_block(fence: str) -> str:
    """The first listing of that language in docs/casadi.md."""
    from tests.conftest import ROOT

    page = (ROOT / "docs" / "casadi.md").read_text()
    return page.split(f"```{fence}\n", 1)[1].split("```", 1)[0]


def test_docs_python_example_runs(monkeypatch):
    from tests.conftest import ROOT

    monkeypatch.chdir(ROOT)
    scope = {}
    exec(compile(_docs_casadi_block("python"), "docs/casadi.md", "exec"), scope)
    docs_facts.check("casadi.nu", float(scope["nu"]), ".6f")
    docs_facts.check("casadi.phi", float(scope["phi"]), ".6g")
    assert scope["dJ_dp"].size_out(0) == (9, 3) and isinstance(scope["q"], ca.MX)


def test_docs_cpp_example_builds_and_runs(tmp_path):
    """Against the pip wheel's libcasadi (g++ is installed by .ci/run)."""
    import os
    import shutil
    import subprocess

    from tests.conftest import ROOT

    if shutil.which("g++") is None:
        pytest.skip("g++ not installed (.ci/run installs it)")
    casadi_dir = os.path.dirname(ca.__file__)
    (tmp_path / "main.cpp").write_text(_docs_casadi_block("cpp"))
    subprocess.run(
        [
            "g++",
            "-std=c++17",
            f"-I{casadi_dir}/include",
            str(tmp_path / "main.cpp"),
            f"-L{casadi_dir}",
            "-lcasadi",
            f"-Wl,-rpath,{casadi_dir}",
            "-o",
            str(tmp_path / "main"),
        ],
        check=True,
    )
    out = subprocess.run([str(tmp_path / "main")], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert f"nu = {docs_facts.fact('casadi.nu')}, phi = {docs_facts.fact('casadi.phi')}" in out and "dJ/dp" in out


def test_saved_bytes_do_not_depend_on_earlier_casadi_use(hp1_generated):
    """Function.save numbers nodes within the function, not by process-wide counters: the files
    made after unrelated SX work equal the committed ones byte for byte."""
    noise = [ca.SX.sym(f"z{i}", 4) for i in range(500)]
    ca.Function("noise", [noise[0], noise[1]], [ca.sin(noise[0]) * noise[1]])
    files = casadi_backend.files(hp1_generated.derivation)
    assert files == {rel: (GENERATED / rel).read_bytes() for rel in files}
    assert len(files) == len(casadi_export.EXPORTED)
