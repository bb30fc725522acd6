"""Direct kinematics: dk_newton (C in double and float, and its Python twin), the CLDK
simulation on both backends, every solution by elimination, and branch safety."""
import ctypes
import json
import math

import numpy as np
import pytest

from derive import allsolutions, runtime, simulate
from tests import docs_facts
from tests.conftest import GENERATED, SKEWED, run_cli

OK, OUTSIDE, SINGULAR, INVALID, NOT_CONVERGED = range(5)
# Worst Newton iterations from the default seed on a 41^3 grid, measured; the test grid is
# coarser, so it must not need more.
WORST_ITERATIONS = 10


@pytest.fixture(scope="session")
def cb(tmp_path_factory):
    """The generated C with the simulation driver, built through the cache (a fresh one here)."""
    return {prec: runtime.load_c(GENERATED, "tricept", prec, cache=tmp_path_factory.mktemp("cache"))
            for prec in ("double", "float")}


def grid(py, n=17, inset=1e-6):
    """Poses on an n^3 grid over the workspace box, a hair inside so that the status is OK."""
    g = py.GEOMETRY
    span = lambda lo, hi: np.linspace(lo + inset * (hi - lo), hi - inset * (hi - lo), n)  # noqa: E731
    x = np.stack(np.meshgrid(span(*g["r"]), np.radians(span(*g["alpha_deg"])), np.radians(span(*g["beta_deg"])),
                             indexing="ij"), axis=-1).reshape(-1, 3)
    return x, py.p_of_x(x)


# --- dk_newton --------------------------------------------------------------------------

def test_dk_newton_python_converges_on_the_workspace_grid(py_kernels):
    x, p = grid(py_kernels)
    q = py_kernels.ik_p(p)
    got, iters, status = py_kernels.dk_newton(q, return_status=True)
    assert np.all(status == OK)
    assert iters.max() <= WORST_ITERATIONS
    # tol 1e-9 mm on q; the pose error is at most cond-amplified: |J| |dq| with |J| < 10 here
    assert np.max(np.abs(got - p)) < 1e-7
    assert np.max(np.abs(py_kernels.ik_p(got) - q)) <= 1e-9


@pytest.mark.parametrize("prec", ["double", "float"])
def test_dk_newton_c_converges_and_matches_the_twin(py_kernels, cb, prec):
    x, p = grid(py_kernels, n=9)
    q = py_kernels.ik_p(p)
    tol = 1e-9 if prec == "double" else 1e-3
    py_p, py_it, py_st = py_kernels.dk_newton(q, return_status=True)
    for i in range(len(q)):
        qi = q[i].astype(np.float32) if prec == "float" else q[i]
        status, got, iters = cb[prec].dk_newton(qi, None, 50, tol)
        # the grid is 1e-6 inside the box: float's pose error may land on either side of it
        assert status == OK or (prec == "float" and status == OUTSIDE), (prec, x[i])
        assert iters <= WORST_ITERATIONS
        if prec == "double":
            assert iters == py_it[i] and status == py_st[i]
            assert np.max(np.abs(got - py_p[i])) < 1e-9
        else:
            # float: |dq| <= tol = 1e-3 mm, plus the rounding of q to float (1e-4 mm), times |J| < 10
            assert np.max(np.abs(got - p[i])) < 2e-2


def test_dk_newton_from_many_seeds(py_kernels, hp1):
    """Seeds anywhere in the workspace box lead to the one workspace solution, or fail honestly."""
    rng = np.random.default_rng(3)
    n = 400
    g = hp1
    def box(m):
        return np.stack([rng.uniform(*g.r_range, m), rng.uniform(*g.alpha_range, m), rng.uniform(*g.beta_range, m)], -1)
    x_true, x_seed = box(n), box(n)
    p_true, p_seed = py_kernels.p_of_x(x_true), py_kernels.p_of_x(x_seed)
    q = py_kernels.ik_p(p_true)
    got, iters, status = py_kernels.dk_newton(q, p_seed, return_status=True)
    converged = (status == OK) | (status == OUTSIDE)
    # a converged answer always meets tol, whichever solution it is
    assert np.all(np.abs(py_kernels.ik_p(got[converged]) - q[converged]) <= 1e-9)
    assert np.all(np.isnan(got[~converged]))
    on_true = converged & np.all(np.abs(got - p_true) < 1e-6, axis=-1)
    assert on_true.mean() == 1.0, f"{(~on_true).sum()} of {n} seeds went elsewhere"
    assert iters.max() <= 25
    docs_facts.check("dk_newton.seeds.worst", int(iters.max()), "d")
    docs_facts.check("dk_newton.seeds.mean", float(iters.mean()), ".2f")


@pytest.mark.parametrize("q, expect", [
    ([1500.0, 1500.0, float("nan")], INVALID),
    ([1500.0, float("inf"), 1500.0], INVALID),
    ([1500.0, -1500.0, 1500.0], INVALID),
    ([0.0, 1500.0, 1500.0], INVALID),
    ([100.0, 100.0, 100.0], NOT_CONVERGED),      # shorter than any pose allows
    ([3000.0, 500.0, 500.0], NOT_CONVERGED),     # no triangle of legs reaches
])
def test_dk_newton_statuses(py_kernels, cb, q, expect):
    for prec in ("double", "float"):
        status, p, _ = cb[prec].dk_newton(q, None, 50, 1e-9 if prec == "double" else 1e-3)
        assert status == expect and p is None
    p, _, status = py_kernels.dk_newton(q, return_status=True)
    assert status == expect and np.all(np.isnan(p))


def test_dk_newton_leaves_p_untouched_and_checks_its_arguments(cb):
    c = cb["double"]
    real = ctypes.c_double
    q = (real * 3)(1500.0, 1500.0, 1500.0)
    p = (real * 3)(7.0, 7.0, 7.0)
    it = ctypes.c_int(-1)
    f = c._dk
    assert f(q, None, 0, 1e-9, p, ctypes.byref(it)) == INVALID and list(p) == [7.0] * 3 and it.value == 0
    assert f(q, None, 50, 0.0, p, ctypes.byref(it)) == INVALID
    assert f(q, None, 50, float("nan"), p, ctypes.byref(it)) == INVALID
    assert f(q, None, 50, 1e-9, None, ctypes.byref(it)) == INVALID
    seed_on_y_axis = (real * 3)(0.0, 1000.0, 0.0)
    assert f(q, seed_on_y_axis, 50, 1e-9, p, ctypes.byref(it)) == INVALID and list(p) == [7.0] * 3
    # one step is not enough from the centre: NOT_CONVERGED, p untouched, iterations = 1
    far = (real * 3)(891.0, 838.0, 1337.0)
    assert f(far, None, 1, 1e-9, p, ctypes.byref(it)) == NOT_CONVERGED and it.value == 1 and list(p) == [7.0] * 3
    # iterations may be NULL; a converged pose outside the box says so
    assert f(far, None, 50, 1e-9, p, None) == OUTSIDE


# --- simulation -------------------------------------------------------------------------

@pytest.fixture(scope="session")
def case_runs(py_kernels, cb):
    traj = simulate.case_study(simulate.sample_times(simulate.CASE_DT, simulate.CASE_T_END))
    out = {}
    for law in ("inverse", "transpose"):
        for backend in ("c", "python"):
            out[law, backend] = simulate.simulate(traj, simulate.CASE_P0, simulate.CASE_GAIN, law, backend,
                                                  GENERATED, "tricept", module=py_kernels, c=cb["double"])
    return out


@pytest.mark.parametrize("law", ["inverse", "transpose"])
def test_c_and_python_backends_agree_over_the_whole_run(case_runs, law):
    c, py = case_runs[law, "c"], case_runs[law, "python"]
    assert c.complete and py.complete and c.rows == 4001
    for key in ("p", "v", "e"):
        assert np.max(np.abs(getattr(c, key) - getattr(py, key))) <= 1e-9
    assert np.array_equal(c.status, py.status)


@pytest.mark.parametrize("law", ["inverse", "transpose"])
def test_rows_are_the_steps_from_p_k(case_runs, py_kernels, law):
    run = case_runs[law, "c"]
    t = run.t
    assert np.allclose(t, np.arange(4001) * 1e-3, atol=0, rtol=0)
    # p_{k+1} = p_k + dt v_k and e_k = q_d(t_k) - q(p_k): both computed from p_k
    assert np.max(np.abs(run.p[1:] - (run.p[:-1] + run.dt * run.v[:-1]))) < 1e-9
    assert np.max(np.abs(run.e - (run.trajectory.qd - py_kernels.ik_p(run.p)))) < 1e-9
    s = simulate.summary(run)
    assert s["steps"] == 4001 and s["e_final"] == pytest.approx(np.linalg.norm(run.e[-1]))


def test_case_study_outcomes(case_runs):
    """(20) tracks to rounding before the jump of q_d at t = 2 s; (22) lags by millimetres while
    q_d moves; both converge once it stops."""
    inv, tr = simulate.summary(case_runs["inverse", "c"]), simulate.summary(case_runs["transpose", "c"])
    en = case_runs["inverse", "c"].e_norm
    # while q_d is smooth, what is left is Euler's O(dt) lag: below 2 um
    assert en[5:2001].max() < 2e-3
    assert inv["t_e_max"] == pytest.approx(2.001)    # the printed q_d jumps by [-1, -2, 1] mm there
    assert inv["e_max"] == pytest.approx(math.sqrt(6), rel=1e-3)
    assert inv["e_final"] < 1e-9 and tr["e_final"] < 1e-2
    assert 1.0 < tr["e_max"] < 20.0


def test_case_study_figures_in_the_docs(case_runs, py_kernels, cb):
    """docs/direct-kinematics.md and docs/errata.md quote these runs (C backend, double)."""
    runs = {law: case_runs[law, "c"] for law in ("inverse", "transpose")}
    s = {law: simulate.summary(run) for law, run in runs.items()}
    traj30 = simulate.case_study(simulate.sample_times(simulate.CASE_DT, 30.0))
    tr30 = simulate.summary(simulate.simulate(traj30, simulate.CASE_P0, simulate.CASE_GAIN, "transpose", "c",
                                              GENERATED, "tricept", c=cb["double"]))
    smooth = {law: float(run.e_norm[5:2001].max()) for law, run in runs.items()}

    def both(fmt, key):
        return [fmt(s["inverse"][key]), fmt(s["transpose"][key])]
    vec = lambda v: docs_facts.render(v, ".3f")   # noqa: E731
    mm = lambda v: "0" if v == 0 else f"{v:.3g}" if v < 0.01 else f"{v:.3f}"   # noqa: E731
    docs_facts.check_table("cldk.case", [
        ["p at 2 s (mm)", *both(vec, "p_at_2s")],
        ["p at 4 s (mm)", *both(vec, "p_at_4s")],
        ["largest \\|e\\| (mm), at t (s)", *(f"{s[law]['e_max']:.3f} at {s[law]['t_e_max']:g}" for law in runs)],
        ["largest \\|e\\| while q_d is smooth, 5 ms to 2 s (mm)", mm(smooth["inverse"]), mm(smooth["transpose"])],
        ["\\|e\\| at 2 s (mm)", *both(mm, "e_at_2s")],
        ["\\|e\\| at 4 s (mm)", *both(mm, "e_at_4s")],
        ["\\|e\\| below 1 µm from t (s) on", f"{s['inverse']['t_settled_below_1um']:g}",
         f"{tr30['t_settled_below_1um']:g} (run to 30 s)"]])
    docs_facts.check("cldk.inverse.e_smooth_um", smooth["inverse"] * 1e3, ".2f")
    docs_facts.check("cldk.transpose.e_max", s["transpose"]["e_max"], ".3f")
    lag = np.linalg.norm(runs["transpose"].p - runs["inverse"].p, axis=-1)
    docs_facts.check("cldk.lag_max", float(lag.max()), ".1f")
    docs_facts.check("cldk.lag_max_t", float(runs["inverse"].t[np.argmax(lag)]), ".3f")
    docs_facts.check("cldk.e0_um", float(runs["inverse"].e_norm[0]) * 1e3, ".2f")
    first_outside = {law: float(run.t[np.flatnonzero(run.status == OUTSIDE)[0]]) for law, run in runs.items()}
    docs_facts.check("cldk.inverse.t_outside", first_outside["inverse"], ".3f")
    docs_facts.check("cldk.transpose.t_outside", first_outside["transpose"], ".3f")
    cond = np.concatenate([simulate.conditioning(py_kernels, run.p) for run in runs.values()])
    docs_facts.check("cldk.cond_min", float(cond.min()), ".1f")
    docs_facts.check("cldk.cond_max", float(cond.max()), ".1f")
    docs_facts.check("cldk.cond_workspace", simulate.workspace_worst_conditioning(py_kernels), ".1f")


def test_simulate_cli_csv_and_warnings(tmp_path):
    out = tmp_path / "out.csv"
    res = run_cli("simulate", "--law", "inverse", "--csv", out, "--plot", tmp_path / "f.png")
    assert res.returncode == 0, res.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "t,x,y,z,vx,vy,vz,e1,e2,e3,e_norm" and len(lines) == 4002
    first = [float(v) for v in lines[1].split(",")]
    assert first[:4] == [0.0, 0.0, 0.0, 1479.6]
    assert "q_d jumps by [-1, -2, 1] mm" in res.stderr
    assert "outside the workspace" in res.stderr
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = run_cli("simulate", "--law", "transpose", "--backend", "python", "--t-end", "0.5", "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["steps"] == 501


def test_simulate_p0_dk_and_replayed_trajectory(tmp_path, py_kernels, cb):
    traj = simulate.case_study(simulate.sample_times(1e-3, 1.0))
    log = tmp_path / "log.csv"
    np.savetxt(log, np.column_stack([traj.t, traj.qd, traj.qd_dot]), delimiter=",", fmt="%.17g",
               header="t,q1,q2,q3,qd1,qd2,qd3", comments="")
    res = run_cli("simulate", "--trajectory", log, "--p0", "dk", "--json")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["p0_dk_newton_iterations"] == 3 and s["p0"][2] == pytest.approx(1479.6025367, abs=1e-6)
    docs_facts.check("cldk.p0_dk_iterations", s["p0_dk_newton_iterations"], "d")
    assert s["steps"] == 1001 and s["e_max"] < 2e-3          # starts on the exact pose; Euler's lag
    replay = simulate.load_trajectory(log, 1e-3, None)
    assert np.max(np.abs(replay.qd - traj.qd)) < 1e-9 and np.max(np.abs(replay.qd_dot - traj.qd_dot)) < 1e-9
    # without velocities they are differentiated: second-order accurate on the cubic
    np.savetxt(log, np.column_stack([traj.t, traj.qd]), delimiter=",", fmt="%.17g", header="t,q1,q2,q3", comments="")
    replay = simulate.load_trajectory(log, 1e-3, None)
    assert np.max(np.abs(replay.qd_dot - traj.qd_dot)[1:-1]) < 1e-2


@pytest.mark.parametrize("args, key", [
    (["--dt", "0"], "--dt"),
    (["--t-end", "0.0005"], "--t-end"),
    (["--gain", "-1"], "--gain"),
    (["--p0", "1,2"], "--p0"),
    (["--trajectory", "/nonexistent.csv"], "--trajectory"),
])
def test_simulate_bad_input(args, key):
    res = run_cli("simulate", *args)
    assert res.returncode == 2 and key in res.stderr and res.stdout == ""


def test_simulate_reports_a_jump_in_a_replayed_log(tmp_path):
    t = np.arange(0, 0.2001, 1e-3)
    q = np.column_stack([1500 - 10 * t, 1500 + 5 * t, 1500 + 0 * t])
    q[100:, 0] += 0.5
    log = tmp_path / "jump.csv"
    np.savetxt(log, np.column_stack([t, q]), delimiter=",", fmt="%.17g", header="t,q1,q2,q3", comments="")
    res = run_cli("simulate", "--trajectory", log, "--p0", "dk")
    assert res.returncode == 0 and "q_d jumps" in res.stderr and "t = 0.099 s" in res.stderr


# --- every solution ---------------------------------------------------------------------

@pytest.fixture(scope="session")
def hp1_solutions(hp1):
    allsolutions.solve(hp1, (1500.0, 1500.0, 1500.0))      # build the elimination once
    return lambda q: allsolutions.solve(hp1, q)


def test_dk_finds_the_true_pose_and_only_solutions(hp1, hp1_solutions, py_kernels):
    rng = np.random.default_rng(11)
    x = np.stack([rng.uniform(*hp1.r_range, 8), rng.uniform(*hp1.alpha_range, 8), rng.uniform(*hp1.beta_range, 8)], -1)
    q = py_kernels.ik_x(x)
    el = allsolutions.elimination(hp1)
    for xi, qi in zip(x, q):
        res = hp1_solutions(qi)
        assert res.resultant_degree == 48 and res.eliminant_degree == 28
        docs_facts.check("dk.resultant_degree", res.resultant_degree, "d")
        docs_facts.check("dk.eliminant_degree", res.eliminant_degree, "d")
        docs_facts.check("dk.spurious_degree", sum(d * m for d, m, _n, spurious in res.factors if spurious), "d")
        assert any(np.allclose(s.x, xi, atol=1e-7) for s in res.solutions)
        for s in res.solutions:
            # ik(dk(q)) = q, with the model's equations over the whole configuration space
            assert np.max(np.abs(np.sqrt(el.Q(np.array(s.x))) - qi)) < 1e-8
            if math.cos(s.x[2]) > 0 and s.x[0] > 0:
                assert np.max(np.abs(py_kernels.ik_p(np.array(s.p)) - qi)) < 1e-8
        # exactly one solution in the workspace, the true one
        inside = [s for s in res.solutions if s.in_workspace]
        assert len(inside) == 1 and np.allclose(inside[0].x, xi, atol=1e-7)


def test_dk_solutions_come_in_mirror_pairs(hp1_solutions):
    """a_i and b_i lie in z = 0, so mirroring every point through the base plane, x -> -x,
    keeps every leg length: each solution's mirror must be in the list too (a completeness test
    independent of the elimination)."""
    for q in ((1500.0, 1500.0, 1500.0), (891.0, 838.0, 1337.0), (1200.0, 1100.0, 1000.0)):
        sols = hp1_solutions(q).solutions
        for s in sols:
            mirror = (-s.x[0], -s.x[1], -s.x[2])
            assert any(allsolutions._same(mirror, t.x) for t in sols), (q, s.x)


def test_dk_agrees_with_a_dense_multistart(hp1, hp1_solutions):
    """A random multi-start Newton (not a proof, a cross-check) finds nothing the elimination missed."""
    el = allsolutions.elimination(hp1)
    q = np.array([1200.0, 1100.0, 1000.0])
    sols = hp1_solutions(q).solutions
    rng = np.random.default_rng(2)
    for _ in range(300):
        x0 = (rng.uniform(-1600, 1600), rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi))
        x = allsolutions._newton(el, x0, q * q)
        if x is None or not np.all(np.isfinite(x)):
            continue
        x = (x[0], allsolutions._wrap(x[1]), allsolutions._wrap(x[2]))
        if np.max(np.abs(np.array(el.Q(np.array(x))) - q * q)) < 1e-6:
            assert any(allsolutions._same(x, s.x) for s in sols), x


@pytest.mark.parametrize("q, counts", [
    # measured with this tool and asserted as regressions (the README explains them)
    ((1500.0, 1500.0, 1500.0), {"real": 8, "r_positive": 4, "physical_branch": 4,
                                "r_positive_and_physical_branch": 2, "in_workspace": 1}),
    ((891.0, 838.0, 1337.0), {"real": 4, "r_positive": 2, "physical_branch": 4,
                              "r_positive_and_physical_branch": 2, "in_workspace": 0}),
])
def test_dk_counts_on_fixed_cases(hp1_solutions, q, counts):
    assert hp1_solutions(q).counts() == counts


def test_dk_counts_in_the_docs(hp1_solutions):
    rows = []
    for q, note in (((1500.0, 1500.0, 1500.0), ""), ((891.0, 838.0, 1337.0), " (the case study's hold)")):
        c = hp1_solutions(q).counts()
        rows.append([docs_facts.render(q, "g") + note, *(c[k] for k in (
            "real", "r_positive", "physical_branch", "r_positive_and_physical_branch", "in_workspace"))])
    docs_facts.check_table("dk.counts", rows)


def test_dk_cli_json_shape():
    res = run_cli("dk", "--q", "1500,1500,1500", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert set(data) == {"count", "solutions"} and data["count"] == len(data["solutions"]) == 8
    for s in data["solutions"]:
        assert set(s) == {"p", "x", "in_workspace", "residual"}
        assert len(s["p"]) == len(s["x"]) == 3 and isinstance(s["in_workspace"], bool) and s["residual"] < 1e-6
    assert sum(s["in_workspace"] for s in data["solutions"]) == 1
    assert run_cli("dk", "--q", "1500,-1,1500").returncode == 2
    assert run_cli("dk", "--q", "abc").returncode == 2


# --- branch safety ----------------------------------------------------------------------

def _branch(s):
    """A solution's branch: the signs of r, cos(beta) and z (each solution set has one of each here)."""
    return (s.x[0] > 0, math.cos(s.x[2]) > 0, s.p[2] > 0)


def _check_branch(run, hp1_solutions, samples):
    """At the sampled steps the estimate is within a quarter of the gap to the next solution it could
    jump to, and that solution is always on the branch the run started on, which no other
    solution shares.  The estimate is a p, and the kernels read p with r = |p| > 0 and
    cos(beta) > 0, so the solutions it can jump to are those with r > 0 and cos(beta) > 0
    (the other branches can lie close in p: at t = 0.25 s of the case study, the one with the
    platform turned half a turn about its axis is 48 mm from the true p)."""
    start, closest = None, None
    for k in samples:
        sols = [s for s in hp1_solutions(run.trajectory.qd[k]).solutions if s.x[0] > 0 and math.cos(s.x[2]) > 0]
        d = np.array([np.linalg.norm(np.array(s.p) - run.p[k]) for s in sols])
        near = sols[int(np.argmin(d))]
        gap = min(np.linalg.norm(np.array(near.p) - np.array(s.p)) for s in sols if s is not near)
        assert d.min() < 0.25 * gap, (k, d.min(), gap)
        start = start or _branch(near)
        assert _branch(near) == start == (True, True, True)
        assert [_branch(s) for s in sols].count(start) == 1
        if closest is None or d.min() / gap > closest[1] / closest[2]:
            closest = (k, float(d.min()), float(gap))
    return closest     # the sample nearest to a jump: (step, distance to its solution, gap)


def test_case_study_stays_on_its_branch(case_runs, hp1_solutions):
    closest = {law: _check_branch(case_runs[law, "c"], hp1_solutions, range(0, 4001, 250))
               for law in ("inverse", "transpose")}
    # the docs name the closest call: law (22) at t = 2 s
    law, (k, d, gap) = max(closest.items(), key=lambda item: item[1][1] / item[1][2])
    assert law == "transpose" and k == 2000, closest
    docs_facts.check("branch.closest_d", d, ".0f")
    docs_facts.check("branch.closest_gap", gap, ".0f")


def test_random_smooth_trajectories_stay_on_their_branch(hp1, py_kernels, cb, hp1_solutions):
    rng = np.random.default_rng(8)
    t = simulate.sample_times(1e-3, 1.0)
    s = 3 * t**2 - 2 * t**3              # smooth start and stop
    ds = 6 * t - 6 * t**2
    for _ in range(4):
        x = np.stack([rng.uniform(*hp1.r_range, 2), rng.uniform(*hp1.alpha_range, 2),
                      rng.uniform(*hp1.beta_range, 2)], -1)
        q0, q1 = py_kernels.ik_x(x)
        traj = simulate.Trajectory(t, q0 + s[:, None] * (q1 - q0), ds[:, None] * (q1 - q0), "random")
        run = simulate.simulate(traj, py_kernels.p_of_x(x[0]), 500.0, "inverse", "c", GENERATED, "tricept",
                                c=cb["double"])
        assert run.complete
        _check_branch(run, hp1_solutions, range(0, 1001, 200))


def test_c_build_cache_is_keyed_by_the_generated_files(tmp_path):
    gen = tmp_path / "gen"
    (gen / "c").mkdir(parents=True)
    for f in ("tricept.c", "tricept.h"):
        (gen / "c" / f).write_bytes((GENERATED / "c" / f).read_bytes())
    cache = tmp_path / "cache"
    first = runtime.cached_library(gen, "tricept", "double", cache)
    assert runtime.cached_library(gen, "tricept", "double", cache) == first        # reused, not rebuilt
    (gen / "c" / "tricept.c").write_text((gen / "c" / "tricept.c").read_text() + "\n/* changed */\n")
    second = runtime.cached_library(gen, "tricept", "double", cache)
    assert second != first and second.exists() and first.exists()
    assert not any(p.name.startswith(".build-") for p in second.parent.iterdir())


def test_simulate_failed_step_exits_1_with_the_rows_so_far(tmp_path):
    out = tmp_path / "x.csv"
    res = run_cli("simulate", "--p0", "0,1000,0", "--csv", out)      # p on the y axis: alpha undefined
    assert res.returncode == 1 and "status INVALID_INPUT" in res.stderr
    assert out.read_text().splitlines() == ["t,x,y,z,vx,vy,vz,e1,e2,e3,e_norm"]


def test_conditioning_warning(py_kernels):
    """A pose where J^-1 is worse conditioned than anywhere on the workspace box is reported."""
    x = np.array([[1200.0, 0.0, 0.0], [2000.0, 1.4, 1.4]])
    p = py_kernels.p_of_x(x)
    assert simulate.conditioning(py_kernels, p[1:])[0] > 10 * simulate.workspace_worst_conditioning(py_kernels)
    q = py_kernels.ik_p(p)
    traj = simulate.Trajectory(np.array([0.0, 1e-3]), q, np.zeros((2, 3)), "test")
    run = simulate.Run("inverse", "python", 500.0, 1e-3, traj, traj.t, p, np.zeros((2, 3)), np.zeros((2, 3)),
                       np.array([0, 1], dtype=np.int8), 2)
    warnings = simulate.diagnose(run, py_kernels)
    assert any("cond(J^-1) reaches" in w and "t = 0.001 s" in w for w in warnings)
    assert any("outside the workspace at 1 of 2 steps" in w for w in warnings)


def test_dk_on_a_skewed_geometry():
    """Nothing assumes the paper's layout: scalene triangles, joints off z = 0 (no mirror symmetry)."""
    import sympy as sp

    from derive import geometry
    from derive import model as M
    from tests.conftest import SKEWED

    geo = geometry.load(SKEWED)
    mod = M.Model(tuple(M.numeric_points(geo.base_points)), tuple(M.numeric_points(geo.platform_points)))
    q_of_x = sp.lambdify([M.X], list(mod.q), "numpy")
    el = allsolutions.elimination(geo)
    rng = np.random.default_rng(4)
    for _ in range(3):
        x = np.array([rng.uniform(*geo.r_range), rng.uniform(*geo.alpha_range), rng.uniform(*geo.beta_range)])
        q = np.array(q_of_x(x), dtype=float)
        res = allsolutions.solve(geo, q)
        assert res.eliminant_degree == 28
        assert any(np.allclose(s.x, x, atol=1e-7) for s in res.solutions)
        for s in res.solutions:
            assert np.max(np.abs(np.sqrt(el.Q(np.array(s.x))) - q)) < 1e-8


# --- the case study on another robot ----------------------------------------------------------

def test_case_end_x_is_where_the_printed_cubics_end(py_kernels):
    q_end = simulate.case_study(np.array([simulate.CASE_SWITCH])).qd[0]
    q, status = py_kernels.ik_x(np.array(simulate.CASE_END_X), return_status=True)
    assert status == OK and np.max(np.abs(q - q_end)) < 1e-9


def test_mapped_case_study_starts_and_ends_inside_the_workspace(skewed, skewed_kernels):
    """On another robot q_d runs between two poses of its own workspace: q_d(0) = q(p0) exactly,
    q_d(2 s) = q(p_end), rest to rest (no jump), held after."""
    t = simulate.sample_times(simulate.CASE_DT, simulate.CASE_T_END)
    traj, p0, p_end = simulate.mapped_case_study(skewed_kernels, skewed, t)
    q, status = skewed_kernels.ik_p(np.stack([p0, p_end]), return_status=True)
    assert np.all(status == OK)
    k2 = int(round(simulate.CASE_SWITCH / simulate.CASE_DT))
    assert np.array_equal(traj.qd[0], q[0]) and np.max(np.abs(traj.qd[k2:] - q[1])) < 1e-9
    assert np.all(traj.qd_dot[[0, k2]] == 0) and np.all(traj.qd_dot[k2:] == 0)
    assert simulate.jumps(traj) == []
    assert np.max(np.abs(q[1] - q[0])) > 100          # it moves


def test_mapped_case_study_figures_in_the_docs(skewed, skewed_out, skewed_kernels, tmp_path):
    """docs/direct-kinematics.md quotes both laws on the skewed geometry's mapped case study."""
    t = simulate.sample_times(simulate.CASE_DT, simulate.CASE_T_END)
    traj, p0, _ = simulate.mapped_case_study(skewed_kernels, skewed, t)
    c = runtime.load_c(skewed_out, "skewed", "double", cache=tmp_path)
    runs = {law: simulate.simulate(traj, p0, simulate.CASE_GAIN, law, "c", skewed_out, "skewed", c=c)
            for law in ("inverse", "transpose")}
    assert all(run.complete and np.all(run.status == OK) for run in runs.values())
    inv, tr = simulate.summary(runs["inverse"]), simulate.summary(runs["transpose"])
    docs_facts.check("mapped.inverse.e_max_um", inv["e_max"] * 1e3, ".2f")
    docs_facts.check("mapped.transpose.e_max", tr["e_max"], ".2f")
    docs_facts.check("mapped.transpose.t_e_max", tr["t_e_max"], "g")
    docs_facts.check("mapped.transpose.t_settled", tr["t_settled_below_1um"], "g")


def test_simulate_on_another_robot_runs_the_mapped_case_study(tmp_path, skewed_out, skewed_kernels):
    out = tmp_path / "run.csv"
    res = run_cli("simulate", "--geometry", SKEWED, "--out", skewed_out, "--backend", "python", "--t-end", "2.5",
                  "--csv", out, "--json")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert s["steps"] == len(rows) == 2501
    assert rows[0, -1] < 1e-9                          # starts on the pose of q_d(0): |e| = 0
    assert np.all(skewed_kernels.ik_p(rows[:, 1:4], return_status=True)[1] == OK)     # never leaves the box
    assert "outside the workspace" not in res.stderr and "jumps" not in res.stderr
    assert s["e_max"] < 2e-3                           # law (20): Euler's lag only
    res = run_cli("simulate", "--geometry", SKEWED, "--out", skewed_out, "--help")
    assert "mapped" in res.stdout


def test_simulate_stops_at_impossible_set_points_with_one_line(tmp_path):
    """Legs of 10 mm belong to no pose of the HP1 (legs 1 and 2 must sum to at least
    |a_1 - a_2| - |b_1 - b_2| = 600 - 173 mm): exit 1, one line with how many and where, no run."""
    t = np.arange(0, 1.0001, 1e-3)
    q = np.column_stack([1500 + 0 * t, 1500 + 0 * t, 1500 + 0 * t])
    q[500:] = 10.0
    log = tmp_path / "short.csv"
    out = tmp_path / "run.csv"
    np.savetxt(log, np.column_stack([t, q]), delimiter=",", fmt="%.17g", header="t,q1,q2,q3", comments="")
    res = run_cli("simulate", "--trajectory", log, "--csv", out)
    assert res.returncode == 1 and res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert "impossible at 501 of 1001 samples, first at t = 0.5 s" in lines[0] and "427 mm" in lines[0]
    assert not out.exists()


def test_many_q_d_jumps_are_one_warning(tmp_path):
    t = np.arange(0, 0.2001, 1e-3)
    q = np.column_stack([1500 + 0 * t, 1500 + 0 * t, 1500 + 0 * t])
    q[1::2, 0] += 0.5                     # a jump at every step
    v = np.zeros_like(q)
    log = tmp_path / "noisy.csv"
    np.savetxt(log, np.column_stack([t, q, v]), delimiter=",", fmt="%.17g", header="t,q1,q2,q3,qd1,qd2,qd3",
               comments="")
    res = run_cli("simulate", "--trajectory", log, "--p0", "dk")
    jumps = [line for line in res.stderr.splitlines() if "q_d jumps" in line]
    assert res.returncode == 0 and len(jumps) == 1 and "the largest of 200 such steps" in jumps[0], res.stderr
