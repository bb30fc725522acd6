"""The ratio and manipulability kernels, Table I, the workspace sweep and the data behind the figures.

The kernels are compared with an independent computation: J^-1 by central finite differences
of the inverse kinematics (``ik_p``), then numpy's linear algebra.  With a step of h = 1e-3 mm
the truncation error is h^2/6 |q'''| ~ 1e-13 (|q'''| ~ 1/q^2 ~ 1e-6 /mm^2) and the rounding
error u q / h ~ 2e-10, so the finite-difference J^-1 is good to ~1e-9 relative; the ratios,
through at most cond(J) ~ 30, to ~3e-8.  The tolerance 1e-6 leaves a thirtyfold margin and still
catches any wrong formula (which shows as an O(1) difference).  Never the paper's numbers.
"""

import json
import math

import numpy as np
import pytest

from derive.paper import equations as paper
from derive.paper import table1
from derive.studies import figures
from derive.studies import manipulability as analysis
from tests import docs_facts
from tests.conftest import GENERATED, run_cli
from tests.conftest import SKEWED as SKEWED_TOML

FD_STEP = 1e-3  # mm
FD_RTOL = 1e-6


def fd_jinv(kern, p):
    """dq/dp by central differences of the generated inverse kinematics, shape (..., 3, 3)."""
    cols = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = FD_STEP
        cols.append((kern.ik_p(p + e) - kern.ik_p(p - e)) / (2 * FD_STEP))
    return np.stack(cols, axis=-1)


def workspace_points(geo, n, seed, spill=0.0):
    rng = np.random.default_rng(seed)
    span = lambda lo, hi: rng.uniform(lo - spill * (hi - lo), hi + spill * (hi - lo), n)  # noqa: E731
    r, al, be = span(*geo.r_range), span(*geo.alpha_range), span(*geo.beta_range)
    return np.stack([r * np.sin(al) * np.cos(be), r * np.sin(be), r * np.cos(al) * np.cos(be)], axis=-1)


@pytest.fixture(scope="module")
def poses(hp1):
    return workspace_points(hp1, 300, seed=3)


def test_ratios_match_finite_differences(py_kernels, poses):
    rng = np.random.default_rng(4)
    u = rng.normal(size=poses.shape) * 10.0 ** rng.uniform(-2, 2, (len(poses), 1))  # not unit
    ji = fd_jinv(py_kernels, poses)
    j = np.linalg.inv(ji)
    un = np.linalg.norm(u, axis=-1)
    nu_fd = un / np.linalg.norm(np.einsum("nij,nj->ni", ji, u), axis=-1)
    phi_fd = un / np.linalg.norm(np.einsum("nji,nj->ni", j, u), axis=-1)
    # and eqs. (16), (17) as printed, with J J^T formed explicitly and a unit u
    uh = u / un[:, None]
    jjt = j @ np.swapaxes(j, 1, 2)
    nu_eq = np.einsum("ni,nij,nj->n", uh, np.linalg.inv(jjt), uh) ** -0.5
    phi_eq = np.einsum("ni,nij,nj->n", uh, jjt, uh) ** -0.5
    nu, phi, status = py_kernels.ratios(poses, u, return_status=True)
    assert np.all(status == 0)
    np.testing.assert_allclose(nu, nu_fd, rtol=FD_RTOL)
    np.testing.assert_allclose(phi, phi_fd, rtol=FD_RTOL)
    np.testing.assert_allclose(nu, nu_eq, rtol=FD_RTOL)
    np.testing.assert_allclose(phi, phi_eq, rtol=FD_RTOL)


def test_manipulability_matches_finite_differences(py_kernels, poses):
    ji = fd_jinv(py_kernels, poses)
    s = np.linalg.svd(ji, compute_uv=False)
    w, inv_cond = py_kernels.manipulability(poses)
    np.testing.assert_allclose(w, 1 / np.abs(np.linalg.det(ji)), rtol=FD_RTOL)
    np.testing.assert_allclose(inv_cond, s[:, -1] / s[:, 0], rtol=FD_RTOL)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_inv_cond_far_outside_the_workspace(py_kernels, c_kernels, hp1, precision):
    """The bounded Jacobi sweeps are exact for any symmetric 3x3, not only the workspace's: poses
    over a box three times as wide (angles to +-85 deg, r from 310 to 4590 mm), against numpy's
    SVD of the kernel's own J^-1.  Jacobi's eigenvalues are accurate to a few u |A|, so 1/cond
    to a few u cond absolutely; 2^7 u cond bounds it (cond here reaches ~1e3)."""
    wide = workspace_points(hp1, 400, seed=5, spill=1.0)
    wide = wide[np.abs(py_kernels.x_of_p(wide)[:, 1:]).max(axis=1) < math.radians(85)]
    u = 2.0**-53 if precision == "double" else 2.0**-24
    worst = 0.0
    for p in wide:
        status, (w, inv_cond) = c_kernels[precision].call("manipulability", {"p": p})
        ji = py_kernels.jinv(p)
        if status not in (0, 1) or not np.all(np.isfinite(ji)):
            continue
        s = np.linalg.svd(ji, compute_uv=False)
        worst = max(worst, abs(inv_cond[0] - s[-1] / s[0]) / (u * s[0] / s[-1]))
    assert 0 < worst <= 2.0**7


def test_ratios_reject_bad_directions(py_kernels, c_kernels):
    p = np.array([0.0, 0.0, 1200.0])
    for u in ([0.0, 0.0, 0.0], [np.nan, 0.0, 1.0], [np.inf, 0.0, 0.0]):
        nu, phi, status = py_kernels.ratios(p, u, return_status=True)
        assert status == 3 and np.isnan(nu) and np.isnan(phi)
        for prec in ("double", "float"):
            st, outs = c_kernels[prec].call("ratios", {"p": p, "u": np.array(u)})
            assert st == 3 and all(o[0] == 12345.0 for o in outs)  # outputs untouched


@pytest.mark.parametrize(
    "precision,scales", [("double", (1e-300, 1e-162, 1e160, 1e300)), ("float", (1e-35, 1e-20, 1e20, 1e35))]
)
def test_ratios_do_not_depend_on_the_length_of_u(c_kernels, precision, scales):
    """nu and phi are scale-invariant in u; the kernel scales u to max |u_i| = 1 before squaring,
    so lengths whose squares would underflow or overflow give the same ratios (review finding:
    |u| ~ 1e-162 used to return nu = inf with status OK)."""
    p, u = np.array([0.0, 0.0, 1200.0]), np.array([0.433, -0.866, 0.25])
    st, (nu, phi) = c_kernels[precision].call("ratios", {"p": p, "u": u})
    assert st == 0
    for s in scales:
        st, (nu_s, phi_s) = c_kernels[precision].call("ratios", {"p": p, "u": u * s})
        assert st == 0 and nu_s[0] == pytest.approx(nu[0], rel=1e-6) and phi_s[0] == pytest.approx(phi[0], rel=1e-6)
    # a subnormal direction: the reciprocal of max |u_i| overflows, and the status says so
    tiny = 1e-320 if precision == "double" else 1e-44
    st, outs = c_kernels[precision].call("ratios", {"p": p, "u": np.array([tiny, 0.0, 0.0])})
    assert st == 3 and all(o[0] == 12345.0 for o in outs)


def test_scalar_outputs_in_the_c_api():
    header = (GENERATED / "c" / "tricept.h").read_text()
    assert (
        "tricept_status tricept_ratios(const tricept_real p[3], const tricept_real u[3], "
        "tricept_real *nu, tricept_real *phi);"
    ) in header
    assert (
        "tricept_status tricept_manipulability(const tricept_real p[3], tricept_real *w, tricept_real *inv_cond);"
    ) in header


def test_ellipsoid_axes(py_kernels, poses):
    vel, force, axes = py_kernels.ellipsoids(poses)
    ji = py_kernels.jinv(poses)
    np.testing.assert_allclose(axes.swapaxes(1, 2) @ axes, np.broadcast_to(np.eye(3), axes.shape), atol=1e-12)
    np.testing.assert_allclose(vel * force, 1.0, rtol=1e-12)
    assert np.all(np.diff(vel, axis=-1) <= 0)
    for k in range(3):
        a = axes[..., k]
        # the end of each velocity semi-axis needs unit joint speed (13); each force semi-axis is
        # balanced by unit joint forces (15): |J^T f| = 1 with J^T = (J^-1)^-T
        np.testing.assert_allclose(
            np.linalg.norm(np.einsum("nij,nj->ni", ji, vel[:, k, None] * a), axis=-1), 1, rtol=1e-10
        )
        f = force[:, k, None] * a
        np.testing.assert_allclose(
            np.linalg.norm(np.linalg.solve(np.swapaxes(ji, 1, 2), f[..., None])[..., 0], axis=-1), 1, rtol=1e-10
        )
    # the ratios along the axes are the semi-axis lengths
    nu, phi = py_kernels.ratios(poses, axes[..., 0])
    np.testing.assert_allclose(nu, vel[:, 0], rtol=1e-10)
    np.testing.assert_allclose(phi, force[:, 0], rtol=1e-10)


# --- Table I ----------------------------------------------------------------------------------


def test_table1_cells_come_from_the_kernels(py_kernels, hp1):
    rows = table1.compute(py_kernels, hp1)
    assert len(rows) == len(paper.TABLE1)
    for row in rows:
        p, u = np.array(row["p"]), np.array(row["u"])
        ji = fd_jinv(py_kernels, p)
        assert row["nu"] == pytest.approx(np.linalg.norm(u) / np.linalg.norm(ji @ u), rel=FD_RTOL)
        assert row["phi"] == pytest.approx(np.linalg.norm(u) / np.linalg.norm(np.linalg.inv(ji).T @ u), rel=FD_RTOL)
        for name in ("nu", "phi"):
            cell = row["cells"][name]
            agrees = f"{row[name]:.3f}" == cell["printed"]
            assert (cell["verdict"] == "agrees") == agrees
            assert agrees or cell["cause"]


def test_table1_cli_json_shape():
    res = run_cli("table1", "--json")
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout)
    for row in rows:
        assert {"p", "u", "nu", "phi", "printed_nu", "printed_phi"} <= set(row)
        assert len(row["p"]) == 3 and len(row["u"]) == 3


def test_table1_cause_tests_are_honest():
    assert table1._rounds_to(0.58479, "0.585") and not table1._rounds_to(0.58479, "0.584")
    assert table1._truncates_to(0.58479, "0.584")
    assert table1._one_digit_off(1.66314, "1.633") and not table1._one_digit_off(0.58479, "0.584")


# --- the workspace sweep and the figures' data ------------------------------------------------


def test_small_sweep(py_kernels, hp1):
    res = analysis.sweep(py_kernels, hp1, 4, 9, 9, progress=False)
    assert res["grid"]["points"] == 4 * 9 * 9
    assert res["grid"]["statuses"]["OK"] == res["grid"]["points"]
    # T_A = dx/dp and det(dp/dx) = r^2 cos(beta): the smallest |det T_A| is at r max, beta = 0
    f = res["fields"]["det_TA"]
    assert f["min"] == pytest.approx(1 / hp1.r_range[1] ** 2, rel=1e-12)
    assert f["max"] == pytest.approx(1 / (hp1.r_range[0] ** 2 * math.cos(hp1.beta_range[1])), rel=1e-12)
    z = next(b for b in res["bounds"] if b["axis"] == "z")
    assert z["exact"][0] == pytest.approx(232.5) and z["grid"][0] == pytest.approx(232.5)
    q = py_kernels.ik_x(analysis.grid_x(hp1, np.linspace(*hp1.r_range, 4), 9, 9)[0])
    assert res["legs"]["q1"]["min"] == pytest.approx(q[..., 0].min())
    assert res["legs"]["q3"]["stroke"] == pytest.approx(q[..., 2].max() - q[..., 2].min())


@pytest.mark.thorough
def test_whole_workspace_sweep_as_the_docs_quote_it(py_kernels, hp1):
    """The default sweep (python -m derive workspace) on the HP1: what docs/manipulability.md and
    docs/errata.md quote of it."""
    res = analysis.sweep(py_kernels, hp1, progress=False)
    assert res["grid"]["statuses"]["OK"] == res["grid"]["points"]
    docs_facts.check("workspace.points", res["grid"]["points"], ",")
    f, claims = res["fields"], res["claims"]
    fmt = {"det_TA": ".2e", "det_JA_inv": ".2e", "phi_radial": ".3f"}
    labels = {
        "det_TA": "\\|det T_A\\| (1/mm^2)",
        "det_JA_inv": "\\|det J_A^-1\\| (mm^2)",
        "det_J_inv": "\\|det J^-1\\|",
        "w": "w = \\|det J\\|",
        "inv_cond": "1/cond(J)",
        "phi_radial": "phi along the radial link",
    }
    docs_facts.check_table(
        "workspace.extremes",
        [
            [label, format(f[k]["min"], fmt.get(k, ".3g")), format(f[k]["max"], fmt.get(k, ".3g"))]
            for k, label in labels.items()
        ],
    )
    assert claims["T_A nonsingular in the workspace"]["holds"]
    assert claims["J_A^-1 nonsingular in the workspace"]["holds"]
    z = next(b for b in res["bounds"] if b["axis"] == "z")
    assert z["grid"][0] == pytest.approx(z["exact"][0]) and z["printed_eq10"][0] == 382.5
    docs_facts.check("workspace.z_min", z["exact"][0], "g")
    docs_facts.check_table(
        "workspace.legs",
        [[k, f"{v['min']:.1f}", f"{v['max']:.1f}", f"{v['stroke']:.1f}"] for k, v in res["legs"].items()],
    )
    radial = claims["largest force along the radial link (phi_radial >= phi_x, phi_y, phi_z)"]
    docs_facts.check("workspace.force_axis_deg", radial["max_angle_force_axis_to_radial_deg"], ".2f")
    docs_facts.check("workspace.radial_best_pct", 100 * radial["fraction_of_poses"], ".0f")
    tilt = claims["radial force capability improves as the link turns vertical"]
    bins = tilt["tilt_bins_deg"]
    means = {f"{a}-{b}": m for a, b, m in zip(bins, bins[1:], tilt["phi_radial_mean_at_r_max"]) if m is not None}
    assert docs_facts.table("workspace.tilt").header[1:] == list(means)
    row = ["mean phi_radial at r = 1530 mm", *(f"{m:.4f}" for m in means.values())]
    docs_facts.check_table("workspace.tilt", [row])
    faster = claims["faster horizontally than vertically (nu_x, nu_y > nu_z)"]["fraction_of_poses"]
    docs_facts.check("workspace.faster_horizontally_pct", 100 * faster, ".0f")
    trend = claims["as z decreases nu_z increases and phi_z decreases (along each radial line, r decreasing)"]
    axis = trend["axis"]
    assert axis["z_mm"] == [930.0, 1530.0] and axis["nu_z_decreasing_in_z"] and axis["phi_z_increasing_in_z"]
    docs_facts.check("workspace.axis.nu_top", axis["nu_z"][1], ".4f")
    docs_facts.check("workspace.axis.nu_bottom", axis["nu_z"][0], ".4f")
    docs_facts.check("workspace.axis.phi_top", axis["phi_z"][1], ".4f")
    docs_facts.check("workspace.axis.phi_bottom", axis["phi_z"][0], ".4f")
    docs_facts.check("workspace.nu_z_up_pct", 100 * trend["fraction_nu_z_increases"], ".0f")
    docs_facts.check("workspace.phi_z_down_pct", 100 * trend["fraction_phi_z_decreases"], ".2f")


def test_workspace_cli_rejects_a_one_point_grid():
    res = run_cli("workspace", "--n-r", "1")
    assert res.returncode == 2 and "--n-r" in res.stderr


def test_fig5_data(py_kernels, hp1):
    d = analysis.fig5_dets(py_kernels, hp1, n=21)
    X, Y = np.meshgrid(d["x"], d["y"], indexing="ij")
    inside = np.isfinite(d["det_TA"])
    r2 = X**2 + Y**2 + d["z"] ** 2
    # det T_A = 1/(r^2 cos beta) with cos beta = sqrt(x^2 + z^2)/r
    np.testing.assert_allclose(
        d["det_TA"][inside], (1 / (np.sqrt(r2) * np.sqrt(X**2 + d["z"] ** 2)))[inside], rtol=1e-12
    )
    assert inside.any() and not inside.all()
    assert np.all(np.abs(d["det_JA_inv"]) > 0)


def test_fig6_sections_lie_on_the_ellipsoids(py_kernels, hp1):
    for e in analysis.fig6_ellipses(py_kernels, hp1):
        i, j = analysis.PLANES[e["plane"]]
        ji = fd_jinv(py_kernels, e["p"])
        for name, pts in (("velocity", e["velocity"]), ("force", e["force"])):
            v = np.zeros((len(pts), 3))
            v[:, i], v[:, j] = pts[:, 0], pts[:, 1]
            if name == "velocity":  # v^T (J J^T)^-1 v = |J^-1 v|^2 = 1
                val = np.linalg.norm(v @ ji.T, axis=-1)
            else:  # f^T J J^T f = |J^T f|^2 = 1
                val = np.linalg.norm(np.linalg.solve(ji.T, v.T).T, axis=-1)
            np.testing.assert_allclose(val, 1, rtol=FD_RTOL)


def test_maps_data(py_kernels, hp1):
    d = analysis.maps(py_kernels, hp1, n=7)
    assert d["inv_cond"].shape == (len(analysis.MAP_RADII), 7, 7)
    assert np.all((d["inv_cond"] > 0) & (d["inv_cond"] <= 1))
    x = analysis.grid_x(hp1, np.array(analysis.MAP_RADII), 7, 7)[0]
    ji = fd_jinv(py_kernels, py_kernels.p_of_x(x))
    np.testing.assert_allclose(d["w"], 1 / np.abs(np.linalg.det(ji)), rtol=FD_RTOL)


def test_committed_figures_belong_to_the_committed_kernels(hp1):
    module = (GENERATED / "python" / "tricept.py").read_text(encoding="utf-8")
    assert figures.stale(GENERATED, hp1, module) == []
    assert figures.stale(GENERATED, hp1, module + "# changed\n") != []


def test_regenerate_carries_over_only_the_figures_a_fresh_drawing_would_write(hp1, tmp_path):
    """up_to_date hands regenerate the folder's files only when they are the committed figures of
    exactly these kernels: another kernel module, a changed, missing or extra file, or a manifest
    not byte for byte the one drawing writes, and they are drawn again."""
    import shutil

    module = (GENERATED / "python" / "tricept.py").read_text(encoding="utf-8")
    folder = tmp_path / "figures"
    shutil.copytree(GENERATED / "figures", folder)
    kept = figures.up_to_date(tmp_path, hp1, module)
    assert kept is not None and kept == {p.name: p.read_bytes() for p in (GENERATED / "figures").iterdir()}
    assert figures.up_to_date(tmp_path, hp1, module + "# changed\n") is None
    png = folder / "fig2_workspace.png"
    (folder / "extra.png").write_bytes(png.read_bytes())
    assert figures.up_to_date(tmp_path, hp1, module) is None
    (folder / "extra.png").unlink()
    png.write_bytes(png.read_bytes() + b"\0")
    assert figures.up_to_date(tmp_path, hp1, module) is None
    shutil.copy(GENERATED / "figures" / png.name, png)
    man = folder / "manifest.json"
    man.write_text(json.dumps(json.loads(man.read_text(encoding="utf-8"))) + "\n", encoding="utf-8")
    assert figures.up_to_date(tmp_path, hp1, module) is None  # same content, other bytes
    man.unlink()
    assert figures.up_to_date(tmp_path, hp1, module) is None


def test_reference_inverse_condition_against_mpmath_svd(py_kernels):
    """verify's closed-form reference for 1/cond against mpmath's SVD, on the axis (two equal
    singular values), at a corner and at random matrices; both at 40 digits."""
    import mpmath

    from derive import verification

    rng = np.random.default_rng(8)
    mats = (
        [py_kernels.jinv([0.0, 0.0, 1530.0]), py_kernels.jinv([662.5, 1325.0, 382.5])]
        + list(rng.normal(size=(20, 3, 3)))
        + [np.diag([1.0, 1.0, 1.0]), np.diag([2.0, 1.0, 1.0])]
    )
    with mpmath.workdps(40):
        for m in mats:
            mm = mpmath.matrix(m.tolist())
            sv = mpmath.svd_r(mm, compute_uv=False)
            ref = min(sv) / max(sv)
            assert abs(verification.inverse_condition(mm) - ref) <= mpmath.mpf(10) ** -18 * ref


def test_fig2_data_spans_the_exact_extent(py_kernels, hp1):
    from derive.paper import check as paper_check

    d = analysis.fig2_workspace(py_kernels, hp1, n=13)
    exact = paper_check.workspace_extent({"r": hp1.r_range, "alpha": hp1.alpha_range, "beta": hp1.beta_range})
    for i in range(3):
        assert d["p"][:, i].min() == pytest.approx(float(exact[i][0]), abs=1e-9)
        assert d["p"][:, i].max() == pytest.approx(float(exact[i][1]), abs=1e-9)
    _, status = py_kernels.ik_x(d["x"], return_status=True)  # the box's own surface: inside (inclusive)
    assert np.all(status == 0)


# --- every analysis belongs to the geometry it was given ----------------------------------------


def _inside(kern, p):
    """The generated kernels' own verdict: status OK (0) for each pose."""
    _, status = kern.ik_p(np.atleast_2d(np.asarray(p, float)), return_status=True)
    return status == 0


def test_figure_records_of_the_paper_robot_are_the_papers(hp1):
    """On the HP1 the committed manifest records the printed slices and poses (byte-identical PNGs
    are checked by make check through the manifest's hashes)."""
    from derive.studies import simulate

    man = json.loads((GENERATED / "figures" / "manifest.json").read_text())
    rec = man["figures"]
    assert set(rec) == set(man["files"])
    assert rec["fig2_workspace.png"]["r_mm"] == list(hp1.r_range)
    assert rec["fig5_determinants.png"]["r_mm"] == [paper.FIG5_R] and rec["fig5_determinants.png"]["z_mm"] == [
        paper.FIG5_Z
    ]
    assert rec["fig6_ellipses.png"]["p_mm"] == [list(p) for p in paper.FIG6_POSES]
    for name in ("map_manipulability.png", "map_ratios.png"):
        assert rec[name]["r_mm"] == list(analysis.MAP_RADII)
    for name in ("cldk_inverse.png", "cldk_transpose.png"):
        assert rec[name]["p_mm"] == [list(simulate.CASE_P0)]
    assert rec == analysis.figure_records(hp1, [simulate.CASE_P0])


def test_figures_of_another_geometry_lie_inside_its_workspace(skewed, skewed_out, skewed_kernels):
    """Every radius, pose and plane recorded for the skewed geometry's figures lies in its own
    workspace (poses by its generated kernels' status); the figures are drawn at them."""
    from derive.paper import check as paper_check

    man = json.loads((skewed_out / "figures" / "manifest.json").read_text())
    rec = man["figures"]
    assert set(rec) == set(man["files"]) and "cldk_inverse.png" not in rec  # Figs. 9, 10: the paper's robot only
    lo, hi = skewed.r_range
    z_lo, z_hi = (
        float(v)
        for v in paper_check.workspace_extent(
            {"r": skewed.r_range, "alpha": skewed.alpha_range, "beta": skewed.beta_range}
        )[2]
    )
    poses = [p for r in rec.values() for p in r["p_mm"]]
    assert len(poses) == 2  # Fig. 6's
    assert np.all(_inside(skewed_kernels, poses))
    for name, r in rec.items():
        assert all(lo <= v <= hi for v in r["r_mm"]), name
        assert all(z_lo < v < z_hi for v in r["z_mm"]), name
    assert rec["fig2_workspace.png"]["r_mm"] == [lo, hi]
    assert rec["map_ratios.png"]["r_mm"] == [lo, (lo + hi) / 2, hi]
    # the data behind the figures are taken at the recorded places
    d5 = analysis.fig5_dets(skewed_kernels, skewed, n=21)
    assert [d5["r"]] == rec["fig5_determinants.png"]["r_mm"] and [d5["z"]] == rec["fig5_determinants.png"]["z_mm"]
    assert np.isfinite(d5["det_TA"]).sum() > 100  # the plane z cuts the workspace
    assert [list(e["p"]) for e in analysis.fig6_ellipses(skewed_kernels, skewed)[::2]] == rec["fig6_ellipses.png"][
        "p_mm"
    ]
    assert list(analysis.maps(skewed_kernels, skewed, n=5)["r"]) == rec["map_manipulability.png"]["r_mm"]


def test_table1_on_another_geometry_maps_the_configurations(skewed, skewed_out, skewed_kernels):
    """Table I on the skewed geometry: poses inside its box at the places the mapping rule gives,
    the printed values null, the ratios its kernels' (against finite differences)."""
    res = run_cli("table1", "--geometry", SKEWED_TOML, "--out", skewed_out, "--json")
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout)
    assert len(rows) == len(paper.TABLE1)
    assert all(r["printed_nu"] is None and r["printed_phi"] is None and r["cells"] is None for r in rows)
    p = np.array([r["p"] for r in rows])
    assert np.all(_inside(skewed_kernels, p)) and all(r["status"] == "OK" for r in rows)
    (_, r_hi), (a_lo, a_hi), (b_lo, b_hi) = skewed.r_range, skewed.alpha_deg, skewed.beta_deg
    x = [(r["x"]["r"], r["x"]["alpha_deg"], r["x"]["beta_deg"]) for r in rows]
    for row, xi in zip(paper.TABLE1, x):  # the rule, written out: each coordinate at the same fraction
        px, py, pz = row["p"]
        r = math.sqrt(px * px + py * py + pz * pz)
        frac = (
            (r - 930.0) / 600.0,
            (math.degrees(math.atan2(px, pz)) + 60.0) / 120.0,
            (math.degrees(math.asin(py / r)) + 60.0) / 120.0,
        )
        want = [
            lo + min(max(f, 0.0), 1.0) * (hi - lo)
            for f, (lo, hi) in zip(frac, (skewed.r_range, (a_lo, a_hi), (b_lo, b_hi)))
        ]
        np.testing.assert_allclose(xi, want, rtol=1e-8, atol=1e-6)
    mid = ((a_lo + a_hi) / 2, (b_lo + b_hi) / 2)
    np.testing.assert_allclose(x[0], (r_hi, *mid), atol=1e-5)  # the top of the workspace's axis
    np.testing.assert_allclose(x[3], (r_hi, a_hi, b_hi), rtol=1e-4)  # next to the corner
    assert x[0][0] < r_hi and x[3][0] < r_hi and x[3][1] < a_hi and x[3][2] < b_hi
    u = np.array([r["u"] for r in rows])
    assert np.array_equal(u[[0, 2, 3]], np.tile([0.0, 0.0, 1.0], (3, 1))) and np.array_equal(
        u[[1, 4]], np.tile([0.0, -1.0, 0.0], (2, 1))
    )
    np.testing.assert_allclose(u[5], p[5] / np.linalg.norm(p[5]), rtol=1e-15)
    for r, pi, ui in zip(rows, p, u):
        ji = fd_jinv(skewed_kernels, pi)
        assert r["nu"] == pytest.approx(1 / np.linalg.norm(ji @ ui), rel=FD_RTOL)
        assert r["phi"] == pytest.approx(1 / np.linalg.norm(np.linalg.inv(ji).T @ ui), rel=FD_RTOL)
    text = table1.text(rows, skewed)
    assert "belong to the paper's robot" in text and "not compared" in text and "agree" not in text
