"""`derive optimize`: the smooth formulation, a real run end to end (its geometry file regenerates
into kernels that pass the kernel check, and the generated kernels confirm the reported measures
and constraints), the checks, and bad input."""

import json
import math

import numpy as np
import pytest

from derive import geometry, output, pipeline, runtime, verification
from derive.optimize import problem, report, solve
from tests import docs_facts
from tests.conftest import COMPACT, LARGE, ROOT, SKEWED, run_cli


def test_principal_minors_characterise_semidefiniteness():
    """All seven principal minors >= 0 exactly when the smallest eigenvalue is >= 0, on random
    symmetric matrices with eigenvalues of both signs and of different sizes (so that a leading-
    minors-only test, which is not enough for semidefiniteness, would fail here)."""
    rng = np.random.default_rng(1)
    seen = {True: 0, False: 0}
    for _ in range(3000):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        lam = rng.uniform(-1, 1, 3) * rng.choice([1e-2, 1.0], 3)
        if np.min(np.abs(lam)) < 1e-6:
            continue
        A = Q @ np.diag(lam) @ Q.T
        psd = bool(lam.min() > 0)
        assert (min(float(m) for m in problem.psd_minors(A)) >= 0) == psd, lam
        seen[psd] += 1
    assert min(seen.values()) > 100


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("optimize")
    toml = tmp / "opt.toml"
    res = run_cli("optimize", "--json", "--toml", toml)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout), toml, tmp


def test_optimize_solves_and_its_checks_pass(cli_run):
    result, toml, _ = cli_run
    assert result["solver_status"] == "Solve_Succeeded" and result["success"] and result["passed"]
    assert 0 < result["iterations"] < 200
    c = result["checks"]
    assert c["passed"] and c["gradient_max_rel_error"] <= 1e-5 and c["stationarity"] <= 1e-6
    assert c["primal_infeasibility"] <= 1e-6 and c["complementarity"] <= 1e-6 and c["epigraph_gap"] <= 1e-6
    # the seed is feasible, so the optimum must beat it on the objective's own grid and the finer one
    assert result["seed_violations"] == [] and result["verdict"] == ""
    assert result["optimum_measures"]["worst_inverse_condition"] > result["seed_measures"]["worst_inverse_condition"]
    assert result["improvement"] > solve.IMPROVEMENT_TOL and result["validation_improvement"] > 0
    assert len(result["attempts"]) == 1 and result["attempts"][0]["chosen"]
    assert result["geometry_file"] == str(toml) and toml.exists()


def test_optimize_on_the_hp1_as_the_docs_quote_it(cli_run):
    result, _, _ = cli_run
    seed, opt = result["seed_measures"], result["optimum_measures"]
    seed_v, opt_v = result["seed_validation"], result["optimum_validation"]
    docs_facts.check("optimize.hp1.seed", seed["worst_inverse_condition"], ".6f")
    docs_facts.check("optimize.hp1.optimum", opt["worst_inverse_condition"], ".6f")

    def pair(a, b, fmt):
        return f"{a:{fmt}} / {b:{fmt}}"

    docs_facts.check_table(
        "optimize.hp1",
        [
            ["base side a (mm)", f"{result['seed']['a']:g}", f"{result['optimum']['a']:.3f}"],
            ["platform side b (mm)", f"{result['seed']['b']:g}", f"{result['optimum']['b']:.2f}"],
            [
                "worst 1/kappa (5x6x6 / 9x14x14)",
                *(
                    pair(m["worst_inverse_condition"], v["worst_inverse_condition"], ".5f")
                    for m, v in ((seed, seed_v), (opt, opt_v))
                ),
            ],
            [
                "mean 1/kappa (5x6x6 / 9x14x14)",
                *(
                    pair(m["mean_inverse_condition"], v["mean_inverse_condition"], ".5f")
                    for m, v in ((seed, seed_v), (opt, opt_v))
                ),
            ],
            [
                "min radial force ratio phi (5x6x6)",
                f"{seed['min_radial_force_ratio']:.4f}",
                f"{opt['min_radial_force_ratio']:.4f}",
            ],
            ["leg length range (mm)", *(f"{m['q_min']:.6g} to {m['q_max']:.6g}" for m in (seed, opt))],
        ],
    )
    assert any(a.startswith("b at its lower bound") for a in result["active"])
    assert any(a.startswith("shortest leg at the stroke's minimum") for a in result["active"])


@pytest.mark.thorough
def test_the_written_geometry_regenerates_into_working_kernels(cli_run):
    """The TOML loads, regenerates, and its C (double) passes the kernel check; the generated Python
    kernels, evaluated on the design grid, confirm the reported worst 1/kappa, the leg stroke and the
    radial force ratio, independently of the optimiser's CasADi model."""
    result, toml, tmp = cli_run
    geo = geometry.load(toml)
    assert geo.name == "tricept_opt" and geo.equilateral
    assert (geo.base_side, geo.platform_side) == (result["optimum"]["a"], result["optimum"]["b"])
    out = tmp / "generated"
    # what `make regenerate GEOMETRY=` runs, without the figures (drawn for another geometry by conftest.skewed_out)
    res = run_cli("regenerate", "--geometry", toml, "--out", out, "--no-figures")
    assert res.returncode == 0, res.stderr
    gen = pipeline.generate(geo)
    assert output.differences(gen.files, out, skip=("figures",)) == []
    checked = verification.verify(out, gen.derivation, gen.kernels, n=1000, languages=("c",), precisions=("double",))
    assert checked and all(r.passed for r in checked), verification.main_report(checked)

    py = runtime.import_python(out / "python" / "tricept_opt.py")
    grid = problem.Grid.over(geo, tuple(result["settings"]["grid"]))
    P = grid.points(geo.r_range)
    q, st = py.ik_p(P, return_status=True)
    assert np.all(st <= 1)  # OK, or OUTSIDE_WORKSPACE by rounding on the grid's boundary points
    sv = np.linalg.svd(py.jinv(P), compute_uv=False)
    worst = float(np.min(sv[:, -1] / sv[:, 0]))
    assert abs(worst - result["optimum_measures"]["worst_inverse_condition"]) <= 1e-9 * worst
    qmin, qmax = result["settings"]["stroke"]
    assert q.min() >= qmin * (1 - 1e-9) and q.max() <= qmax * (1 + 1e-9)
    u = P / np.linalg.norm(P, axis=1, keepdims=True)
    phi = 1.0 / np.linalg.norm(np.einsum("kji,kj->ki", py.jacobian(P), u), axis=1)  # |u| / |J^T u|
    assert phi.min() >= result["settings"]["min_radial_force_ratio"] * (1 - 1e-9)


@pytest.mark.thorough
def test_mean_objective_with_a_free_radial_range(hp1):
    settings = problem.Settings(objective="mean-inverse-condition", stroke=(450.0, 2000.0), free_radial_range=True)
    res = solve.optimise(hp1, settings)
    assert res.passed, report.report(res)
    assert res.optimum_measures.mean_inverse_condition > res.seed_measures.mean_inverse_condition
    lo, hi = res.optimum.r_range
    assert hi - lo >= (hp1.r_range[1] - hp1.r_range[0]) * (1 - 1e-9)
    assert res.optimum_validation.q_min >= 450.0 * (1 - 1e-9) and res.optimum_validation.q_max <= 2000.0 * (1 + 1e-9)
    assert "mean 1/kappa" in report.report(res)
    # docs/casadi.md quotes this run
    docs_facts.check("optimize.mean.seed", res.seed_measures.mean_inverse_condition, ".5f")
    docs_facts.check("optimize.mean.optimum", res.optimum_measures.mean_inverse_condition, ".5f")
    docs_facts.check("optimize.mean.a", res.optimum.a, ".1f")
    docs_facts.check("optimize.mean.r_range", res.optimum.r_range, ".1f")


def _optimize(capsys, *args):
    """`python -m derive optimize ARGS` in this process (its parsing, exit status and output)."""
    from derive.commands import cli

    status = cli.main(["optimize", *map(str, args)])
    out = capsys.readouterr()
    return status, out.out, out.err


def test_an_infeasible_stroke_fails_and_writes_nothing(tmp_path, capsys):
    """A stroke shorter than the radial travel needs: IPOPT says so, the command exits 1."""
    status, out, err = _optimize(capsys, "--stroke", "1000,1100", "--toml", tmp_path / "x.toml")
    assert status == 1, out + err
    assert "Infeasible_Problem_Detected" in out and "no geometry written: IPOPT did not succeed" in out
    assert not (tmp_path / "x.toml").exists()


@pytest.mark.thorough
def test_a_seed_that_is_already_optimal_is_not_reported_as_an_optimum(tmp_path, capsys):
    """Base 800 / platform 250 mm, r in [1100, 1900] mm, alpha, beta in [-45, 45] deg: with the seed's
    own stroke and force ratio the seed is a corner of the feasible set and a local maximum there,
    and IPOPT's default start converges to another, worse corner (measured: 0.080762 against the
    seed's 0.081190).  The command restarts from the seed, finds nothing better, says so, exits 1
    and writes nothing."""
    toml = tmp_path / "large_opt.toml"
    status, out, err = _optimize(capsys, "--geometry", LARGE, "--toml", toml, "--json")
    assert status == 1, out + err
    assert not toml.exists()
    r = json.loads(out)
    seed = r["seed_measures"]["worst_inverse_condition"]
    assert r["passed"] is False and r["geometry_file"] is None and r["seed_violations"] == []
    assert "no design better than the seed" in r["verdict"] and "local optimum" in r["verdict"]
    assert len(r["attempts"]) == 2 and all(a["success"] for a in r["attempts"])
    assert all(a["worst_inverse_condition"] <= seed * (1 + solve.IMPROVEMENT_TOL) for a in r["attempts"])
    taken = next(a for a in r["attempts"] if a["chosen"])
    assert taken["worst_inverse_condition"] == max(a["worst_inverse_condition"] for a in r["attempts"])
    assert r["optimum_measures"]["worst_inverse_condition"] == taken["worst_inverse_condition"]
    # docs/casadi.md: the default start ends worse, the restart at the seed
    default, restart = r["attempts"]
    assert "default" in default["start"] and "restarted" in restart["start"]
    # where the restart next to the seed ends depends on the machine's floating point (the seed
    # itself on an Intel Xeon, the default start's corner on an AMD EPYC): the contract is the
    # verdict above, neither attempt better than the seed and nothing written
    assert restart["worst_inverse_condition"] <= seed * (1 + solve.IMPROVEMENT_TOL)
    docs_facts.check("optimize.large.seed", seed, ".6f")
    docs_facts.check("optimize.large.default_start", default["worst_inverse_condition"], ".6f")


@pytest.fixture(scope="module")
def compact():
    return geometry.load(COMPACT)


def test_another_geometry_improves_on_its_seed(compact):
    """An asymmetric workspace box with a longer stroke than the seed's own: the optimum beats the
    seed on both grids and is accepted; were it worse on the validation grid, it would not be."""
    res = solve.optimise(compact, problem.Settings(stroke=(400.0, 2000.0)))
    assert res.passed, report.report(res)
    assert res.seed_violations == [] and res.improvement > 0.01 and res.validation_improvement > 0.01
    assert res.optimum_measures.worst_inverse_condition > res.seed_measures.worst_inverse_condition
    assert "Outcome: accepted" in report.report(res)
    docs_facts.check("optimize.compact.seed", res.seed_measures.worst_inverse_condition, ".6f")
    docs_facts.check("optimize.compact.optimum", res.optimum_measures.worst_inverse_condition, ".6f")
    # a worse result on the validation grid is refused too
    import dataclasses

    worse = dataclasses.replace(
        res,
        optimum_validation=dataclasses.replace(
            res.optimum_validation, worst_inverse_condition=0.999 * res.seed_validation.worst_inverse_condition
        ),
        validation_improvement=-1e-3,
    )
    assert not worse.passed and "worse on the validation grid" in worse.verdict
    assert "Outcome: not accepted: better than the seed on the design grid but worse" in report.report(worse)


def test_a_seed_outside_the_given_stroke_is_not_compared(compact):
    """--stroke 450,2000 excludes the seed (its shortest leg is 435 mm): the report says so, and the
    optimum, feasible, is accepted without a comparison with the infeasible seed."""
    res = solve.optimise(compact, problem.Settings(stroke=(450.0, 2000.0)))
    assert res.seed_violations and "shortest leg" in res.seed_violations[0]
    assert res.passed, report.report(res)
    assert res.optimum_validation.q_min >= 450.0 * (1 - 1e-9)
    assert "not compared, the seed violates the constraints" in report.report(res)
    docs_facts.check("optimize.compact.seed_q_min", res.seed_measures.q_min, ".1f")
    docs_facts.check("optimize.compact.stroke450", res.optimum_measures.worst_inverse_condition, ".6f")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--stroke", "600"], "--stroke"),
        (["--stroke", "2000,600"], "--stroke"),
        (["--grid", "5,5,5"], "--grid"),
        (["--side-bounds", "2,4"], "--side-bounds"),
        (["--min-radial-force-ratio", "-1"], "--min-radial-force-ratio"),
        (["--geometry", SKEWED], "side"),
    ],
)
def test_bad_input_exits_2_naming_the_option(args, message, tmp_path, capsys):
    status, _, err = _optimize(capsys, *args, "--toml", tmp_path / "x.toml")
    assert status == 2 and message in err, err
    assert not (tmp_path / "x.toml").exists()


def test_optimize_help():
    res = run_cli("optimize", "--help")
    assert res.returncode == 0
    for opt in ("--objective", "worst-inverse-condition", "mean-inverse-condition", "--stroke", "--json"):
        assert opt in res.stdout


def test_cli_lists_the_same_objectives():
    from derive.commands import optimize

    assert optimize.OBJECTIVES == problem.OBJECTIVES  # repeated there so that --help needs no CasADi


WRIST_SEED = ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml"


def test_the_written_geometry_keeps_every_section_optimize_does_not_change(tmp_path):
    """[legs] offset, [wrist] and [tool] come through unchanged: the file written from the seed's
    kept sections loads to the same offsets, axes and tool."""
    import tomllib

    text = WRIST_SEED.read_text().replace("[wrist]", "[legs]\noffset = [1.5, -2.25, 0.75]\n\n[wrist]")
    seed = geometry.from_dict(tomllib.loads(text))
    head = text.split("[wrist]")[0].split("[legs]")[0]
    again = geometry.from_dict(tomllib.loads(head + "\n".join(report.kept_sections(seed))))
    assert again.leg_offsets == seed.leg_offsets == (1.5, -2.25, 0.75)
    assert again.wrist == seed.wrist and again.tool == seed.tool
    assert report.kept_sections(geometry.load(geometry.DEFAULT_GEOMETRY)) == []


@pytest.mark.thorough
def test_optimize_writes_the_seeds_wrist_tool_and_offsets(tmp_path):
    text = WRIST_SEED.read_text().replace("[wrist]", "[legs]\noffset = [1.5, -2.25, 0.75]\n\n[wrist]")
    seed_file = tmp_path / "seed.toml"
    seed_file.write_text(text)
    res = run_cli("optimize", "--geometry", seed_file, "--toml", tmp_path / "opt.toml")
    assert res.returncode == 0, res.stderr
    seed, opt = geometry.load(seed_file), geometry.load(tmp_path / "opt.toml")
    assert opt.leg_offsets == seed.leg_offsets and opt.wrist == seed.wrist and opt.tool == seed.tool


def test_a_points_geometry_is_told_how_to_optimise(tmp_path, capsys):
    status, _, err = _optimize(capsys, "--geometry", SKEWED, "--toml", tmp_path / "x.toml")
    skewed = geometry.load(SKEWED)
    mean = sum(math.dist(skewed.base_points[i], skewed.base_points[j]) for i, j in ((0, 1), (0, 2), (1, 2))) / 3
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert "by 'points'" in err and f"side = {mean:.6g}" in err and "to optimise it" in err
    assert not (tmp_path / "x.toml").exists()
