"""Calibration: the [legs] offset key, the measurement model and its derivatives, identification,
the solve on synthetic data (the issue's done-when criterion), the command line's bad-data cases,
--simulate and --suggest."""

import json
import tomllib

import numpy as np
import pytest

from derive import calibration, geometry, output, runtime
from derive.calibration import data as cdata
from derive.calibration import design, digits
from derive.calibration import measurement as ms
from derive.calibration import report as creport
from derive.calibration import run as crun
from derive.calibration import solve as sv
from derive.commands import cli
from derive.conventions.errors import UsageError
from tests import docs_facts
from tests.conftest import GENERATED, ROOT, SKEWED, run_cli

HP1_TEXT = geometry.DEFAULT_GEOMETRY.read_text()


# --- [legs] offset in the geometry file ------------------------------------------------------------


def test_offsets_default_to_zero_and_keep_every_hash(hp1):
    """No [legs] section, or zero offsets, leave canonical() and the sha256 as they were: the
    committed manifest's hash still matches, so nothing in generated/ changes."""
    man = json.loads((GENERATED / "manifest.json").read_text())
    assert hp1.leg_offsets == (0.0, 0.0, 0.0)
    assert hp1.sha256 == man["geometry"]["sha256"]
    assert "leg_offsets" not in hp1.canonical()
    for offset in ("[0.0, 0.0, 0.0]", "[0, -0.0, 0]"):
        zero = geometry.from_dict(tomllib.loads(HP1_TEXT + f"\n[legs]\noffset = {offset}\n"))
        assert zero.sha256 == hp1.sha256 and zero.canonical() == hp1.canonical()
    empty = geometry.from_dict(tomllib.loads(HP1_TEXT + "\n[legs]\n"))
    assert empty.sha256 == hp1.sha256
    skewed = geometry.load(SKEWED)
    with_zero_offsets = tomllib.loads(SKEWED.read_text() + "[legs]\noffset = [0, 0, 0]\n")
    assert geometry.from_dict(with_zero_offsets).sha256 == skewed.sha256


def test_nonzero_offsets_are_read_and_hashed(hp1):
    geo = geometry.from_dict(tomllib.loads(HP1_TEXT + "\n[legs]\noffset = [0.25, -1, 3]\n"))
    assert geo.leg_offsets == (0.25, -1.0, 3.0)
    assert geo.canonical()["leg_offsets"] == [0.25, -1.0, 3.0]
    assert geo.sha256 != hp1.sha256


@pytest.mark.parametrize(
    "legs, key, problem",
    [
        ("[legs]\noffset = [1, 2]\n", "legs.offset", "three numbers"),
        ("[legs]\noffset = 1.0\n", "legs.offset", "three numbers"),
        ("[legs]\noffset = [1, nan, 2]\n", "legs.offset[1]", "finite"),
        ("[legs]\noffset = [1, 2, inf]\n", "legs.offset[2]", "finite"),
        ('[legs]\noffset = [1, "2", 3]\n', "legs.offset[1]", "must be a number"),
        ("[legs]\noffset = [1, true, 3]\n", "legs.offset[1]", "must be a number"),
        ("[legs]\nzero = [1, 2, 3]\n", "legs.zero", "unknown key"),
        ("legs = 3\n", "legs", "must be a table"),
    ],
)
def test_bad_offsets_name_the_key(legs, key, problem):
    text = (
        HP1_TEXT.replace('name = "tricept"', 'name = "tricept"\n' + legs)
        if legs.startswith("legs =")
        else HP1_TEXT + "\n" + legs
    )
    with pytest.raises(geometry.GeometryError) as exc:
        geometry.from_dict(tomllib.loads(text))
    assert exc.value.key == key and problem in exc.value.problem


# --- the measurement model ----------------------------------------------------------------------------


NOISE, PERTURB, N_POSES = 0.01, 0.5, 60
OFFSET_TARGET = (40.0, -60.0, 150.0)


@pytest.fixture(scope="module")
def model(hp1):
    return ms.MeasurementModel(hp1)


def _cli(args):
    """`python -m derive ARGS` in this process (exit status, output in capsys)."""
    return cli.main([str(a) for a in args])


def _poses(geo, n, seed):
    return cdata.random_poses(geo, n, np.random.default_rng(seed))


def test_model_matches_the_generated_kernels(model, hp1, py_kernels):
    """Readings with zero offsets are the generated ik_p; R(p) is the generated rotation(x_of_p(p))."""
    P = _poses(hp1, 50, 3)
    theta = ms.theta_of(hp1)
    assert np.allclose(model.readings(P, theta), py_kernels.ik_p(P), rtol=1e-13, atol=1e-10)
    t = np.array(OFFSET_TARGET)
    R = py_kernels.rotation(py_kernels.x_of_p(P))
    assert np.allclose(model.target(P, t), P + R @ t, rtol=0, atol=1e-10)
    shifted = theta.copy()
    shifted[18:] = [0.5, -1.0, 2.0]
    assert np.allclose(model.readings(P, shifted), py_kernels.ik_p(P) - [0.5, -1.0, 2.0], atol=1e-10)


def test_target_inversion_and_direct_kinematics(model, hp1):
    P = _poses(hp1, 40, 4)
    t = np.array(OFFSET_TARGET)
    p, ok = model.inverse_target(model.target(P, t), t)
    assert ok.all() and np.max(np.abs(p - P)) < 1e-9
    theta = ms.theta_of(hp1) + np.random.default_rng(5).normal(0, 0.5, 21)
    q = model.readings(P, theta)
    p, ok = model.direct(q, theta, P + 30.0)
    assert ok.all() and np.max(np.abs(p - P)) < 1e-8


@pytest.mark.parametrize("target", [(0.0, 0.0, 0.0), OFFSET_TARGET])
def test_identification_jacobian_matches_finite_differences(model, hp1, target):
    """de/dtheta by AD and the implicit function theorem against central differences of the
    residual itself (direct kinematics solved by Newton at each perturbed theta)."""
    rng = np.random.default_rng(6)
    theta = ms.theta_of(hp1) + rng.normal(0, 0.5, 21)
    P = _poses(hp1, 8, 7)
    t = np.array(target)
    d = ms.Data(model.readings(P, theta), model.target(P, t) + rng.normal(0, 0.1, (8, 3)), t)
    _, J, _, ok = ms.residuals(model, d, theta, P)
    assert ok.all()
    h = 1e-3
    fd = np.zeros_like(J)
    for j in range(21):
        step = np.zeros(21)
        step[j] = h
        ep, _, _, okp = ms.residuals(model, d, theta + step, P, jacobian=False)
        em, _, _, okm = ms.residuals(model, d, theta - step, P, jacobian=False)
        assert okp.all() and okm.all()
        fd[:, :, j] = (ep - em) / (2 * h)
    assert np.max(np.abs(J - fd)) <= 1e-6 * np.max(np.abs(J))
    assert np.max(np.abs(J[:, :, 18:] - fd[:, :, 18:])) < 1e-7  # offsets: exactly the IFT's J^-1 columns


# --- identifiability -----------------------------------------------------------------------------------


def test_identifiability_of_this_structure(model, hp1):
    """Poses spread over the workspace: all 21 parameters are structurally identifiable (every
    singular value far above rounding), but three combinations -- platform point i along the
    radial link (b_iz) with encoder offset i -- lie below the threshold and are kept at nominal.
    Poses on one line (fixed alpha, beta) see 3 numbers per leg: 12 combinations are lost."""
    t = np.zeros(3)
    weak = {"b1z", "b2z", "b3z", "o1", "o2", "o3"}
    for seed in range(10):
        idn = sv.identify(design.blocks(model, _poses(hp1, 60, 8 + seed), t))
        assert idn.relative[-1] > 1e-5  # rank 21: nothing is exactly unobservable
        assert idn.k == 18 and idn.relative[17] > 2 * sv.TAU and idn.relative[18] < sv.TAU / 1.5  # in the gap
        for j in idn.unidentified():
            w = idn.direction(j)
            big = {n for n, c in zip(ms.NAMES, w) if abs(c) >= 0.3}
            assert big <= weak and any(n.startswith("o") for n in big) and any(n.startswith("b") for n in big)
        assert all(share > 0.99 for share in crun.named_shares(idn).values())  # b_iz + o_i: unseen
    line = crun.spherical_to_p(np.stack([np.linspace(*hp1.r_range, 30), np.full(30, 0.3), np.full(30, -0.2)], 1))
    idl = sv.identify(design.blocks(model, line, t))
    assert np.sum(idl.relative > 1e-12) == 9 and idl.k <= 9  # rank 3 per leg, 12 exact nulls


# --- the done-when criterion -----------------------------------------------------------------------------

SEEDS = {1: None, 2: None, 3: OFFSET_TARGET}  # seed: target (None: O_3)


@pytest.fixture(scope="module")
def recovered(tmp_path_factory, hp1):
    """Per seed: --simulate 60 poses (perturbation 0.5 mm, noise 0.01 mm), calibrate, and
    regenerate the calibrated geometry (the regenerations run in parallel)."""
    import subprocess
    import sys

    root = tmp_path_factory.mktemp("recovery")
    runs, procs = {}, []
    for seed, target in SEEDS.items():
        folder = root / f"seed{seed}"
        tgt = [] if target is None else ["--target", ",".join(map(str, target))]
        assert (
            _cli(
                [
                    "calibrate",
                    "--simulate",
                    N_POSES,
                    "--perturb",
                    PERTURB,
                    "--noise",
                    NOISE,
                    "--seed",
                    seed,
                    "--out",
                    folder / "data",
                    *tgt,
                ]
            )
            == 0
        )
        toml, js = folder / "calibrated.toml", folder / "result.json"
        assert _cli(["calibrate", "--data", folder / "data" / "measured.csv", "--out", toml, "--json", js, *tgt]) == 0
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "derive",
                    "regenerate",
                    "--geometry",
                    str(toml),
                    "--out",
                    str(folder / "gen"),
                    "--no-figures",
                ],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
        runs[seed] = {
            "folder": folder,
            "toml": toml,
            "json": json.loads(js.read_text()),
            "target": np.zeros(3) if target is None else np.array(target),
        }
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    return runs


@pytest.mark.parametrize("seed", sorted(SEEDS))
def test_calibrated_kernels_predict_held_out_poses(recovered, seed, model, hp1):
    """The issue's criterion: held-out poses of the true machine, p from the readings through the
    regenerated kernels' dk_newton, then the target: RMS error within 3 x the noise against the
    measured positions, while the nominal geometry's is far larger."""
    run = recovered[seed]
    truth = geometry.load(run["folder"] / "data" / "truth.toml")
    theta_true = ms.theta_of(truth)
    rng = np.random.default_rng(1000 + seed)
    q, m, p_true = cdata.synthesise(model, theta_true, 40, NOISE, run["target"], rng)
    mod = runtime.import_python(run["folder"] / "gen" / "python" / "tricept.py")
    calibrated = geometry.load(run["toml"])
    assert calibrated.canonical() == mod.GEOMETRY
    p, _, status = mod.dk_newton(q, return_status=True)  # the kernels take the readings
    assert np.all((status == 0) | (status == 1))
    pred = p + mod.rotation(mod.x_of_p(p)) @ run["target"]
    held_out = sv.rms(pred - m)
    m_true = model.evaluate(p_true, theta_true, run["target"])["m"]
    assert held_out <= 3 * NOISE
    against_truth = sv.rms(pred - m_true)
    assert against_truth <= NOISE  # against the noise-free truth
    nominal = runtime.import_python(GENERATED / "python" / "tricept.py")
    pn, _, sn = nominal.dk_newton(q, return_status=True)
    nominal_rms = sv.rms(pn + nominal.rotation(nominal.x_of_p(pn)) @ run["target"] - m)
    assert nominal_rms >= 30 * NOISE
    res = run["json"]
    assert res["residuals"]["after"]["rms"] <= 3 * NOISE < res["residuals"]["before"]["rms"] / 10
    assert res["cross_validation"]["rms"] <= 3 * NOISE
    assert res["identifiability"]["identified"] == 18 and not res["outliers"]
    print(
        f"seed {seed}: held-out RMS {held_out:.4f} mm (against the truth {against_truth:.4f} mm; nominal "
        f"{nominal_rms:.3f} mm), "
        f"fit {res['residuals']['after']['rms']:.4f} mm, CV {res['cross_validation']['rms']:.4f} mm"
    )


def test_the_regenerated_kernels_take_the_calibrated_offsets(recovered):
    run = recovered[1]
    mod = runtime.import_python(run["folder"] / "gen" / "python" / "tricept.py")
    calibrated = geometry.load(run["toml"])
    assert any(calibrated.leg_offsets) and tuple(mod.LEG_OFFSETS) == calibrated.leg_offsets
    p = np.array([50.0, -30.0, 1250.0])
    d = (
        p[:, None]
        + mod.rotation(mod.x_of_p(p)) @ np.array(calibrated.platform_points).T
        - np.array(calibrated.base_points).T
    )
    np.testing.assert_allclose(mod.ik_p(p), np.linalg.norm(d, axis=0) - calibrated.leg_offsets, rtol=0, atol=1e-9)


def test_calibrated_file_is_explicit_and_ours(recovered):
    text = recovered[2]["toml"].read_text()
    assert text.startswith(creport.TOML_HEADER) and creport.ours_toml(text.encode())
    raw = tomllib.loads(text)
    assert set(raw) == {"name", "base", "platform", "legs", "workspace"}
    assert "points" in raw["base"] and "points" in raw["platform"] and len(raw["legs"]["offset"]) == 3
    assert raw["name"] == "tricept" and raw["workspace"]["r"] == [930.0, 1530.0]
    assert "from tricept_hp1.toml and measured.csv" in text and "residual RMS" in text


# --- bad data: exit 2, one line, nothing written ------------------------------------------------------


@pytest.fixture(scope="module")
def good_csv(tmp_path_factory):
    folder = tmp_path_factory.mktemp("good") / "data"
    assert (
        _cli(["calibrate", "--simulate", 30, "--perturb", PERTURB, "--noise", NOISE, "--seed", 9, "--out", folder]) == 0
    )
    return (folder / "measured.csv").read_text()


def _edit(text, line, column, value):
    rows = text.splitlines()
    cells = rows[line - 1].split(",")
    cells[cdata.COLUMNS.index(column)] = value
    rows[line - 1] = ",".join(cells)
    return "\n".join(rows) + "\n"


BAD_DATA = [
    ("missing column", lambda t: t.replace("q1,q2,q3,x,y,z", "q1,q2,q3,x,y,w"), [], "missing column z"),
    ("no header", lambda t: "\n".join(t.splitlines()[1:]) + "\n", [], "missing columns"),
    (
        "unknown column",
        lambda t: (
            t.replace("q1,q2,q3,x,y,z", "q1,q2,q3,x,y,z,w")
            .replace("\n", ",0\n")
            .replace("q1,q2,q3,x,y,z,w,0", "q1,q2,q3,x,y,z,w")
        ),
        [],
        "unknown column 'w'",
    ),
    ("short row", lambda t: t + "1,2,3\n", [], "line 32: expected 6 values, got 3"),
    ("non-numeric", lambda t: _edit(t, 5, "y", "12,5".replace(",", ";")), [], "line 5, column y: not a number"),
    ("empty cell", lambda t: _edit(t, 7, "q2", ""), [], "line 7, column q2: not a number"),
    ("nan", lambda t: _edit(t, 3, "x", "nan"), [], "line 3, column x: not finite"),
    ("inf", lambda t: _edit(t, 4, "q3", "-inf"), [], "line 4, column q3: not finite"),
    ("empty file", lambda t: "", [], "empty"),
    ("header only", lambda t: t.splitlines()[0] + "\n", [], "no poses"),
    (
        "fewer poses than the minimum",
        lambda t: "\n".join(t.splitlines()[:11]) + "\n",
        [],
        "10 distinct poses, fewer than the 21 that calibrate needs; `calibrate --suggest 21` proposes poses",
    ),
    (
        "ten copied rows",
        lambda t: t + "\n".join(t.splitlines()[1:11]) + "\n",
        [],
        "10 rows repeat an earlier pose (all three readings within 0.01 mm): line 32 repeats line 2, line 33 repeats "
        "line 3, line 34 repeats line 4 and 7 more; keep one row per pose",
    ),
    (
        "one pose thirty times",
        lambda t: t.splitlines()[0] + "\n" + (t.splitlines()[1] + "\n") * 30,
        [],
        "29 rows repeat an earlier pose",
    ),
    (
        "a pose measured again",
        lambda t: t + _edit(t, 8, "x", "0").splitlines()[7] + "\n",
        [],
        "1 row repeats an earlier pose (all three readings within 0.01 mm): line 32 repeats line 8;",
    ),
    (
        "readings within 0.01 mm",
        lambda t: (
            t
            + ",".join(
                f"{float(c) + (0.006 if i < 3 else 0.0):.6f}" for i, c in enumerate(t.splitlines()[4].split(","))
            )
            + "\n"
        ),
        [],
        "line 32 repeats line 5",
    ),
    (
        "unreachable readings",
        lambda t: t + "100,100,100,0,0,1200\n",
        [],
        "1 pose outside the reach of the nominal geometry",
    ),
    ("position out of reach", lambda t: _edit(t, 9, "z", "4000"), [], "line 9 (the measured position is at r ="),
    ("target not finite", lambda t: t, ["--target", "0,nan,0"], "--target: must be finite"),
    ("target infinite", lambda t: t, ["--target", "-1e999,0,0"], "--target: must be finite"),
    ("target malformed", lambda t: t, ["--target", "1,2"], "--target: expected three"),
]


@pytest.mark.parametrize("case, edit, extra, message", BAD_DATA, ids=[c[0] for c in BAD_DATA])
def test_bad_data_exits_2_with_one_line_and_writes_nothing(case, edit, extra, message, good_csv, tmp_path, capsys):
    csv_file = tmp_path / "measured.csv"
    csv_file.write_text(edit(good_csv))
    outs = [tmp_path / "calibrated.toml", tmp_path / "result.json", tmp_path / "report.md"]
    code = _cli(["calibrate", "--data", csv_file, "--out", outs[0], "--json", outs[1], "--report", outs[2], *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["measured.csv"]


def _line_csv(model, hp1, n=30):
    """n distinct poses on one line (alpha, beta fixed): they identify only 3 numbers per leg."""
    P = crun.spherical_to_p(np.stack([np.linspace(950.0, 1500.0, n), np.full(n, 0.3), np.full(n, -0.2)], 1))
    theta = ms.theta_of(hp1)
    theta[18:] = [0.2, -0.1, 0.3]
    m = model.target(P, np.zeros(3)) + np.random.default_rng(11).normal(0.0, NOISE, (n, 3))
    return cdata.to_csv(model.readings(P, theta), m)


def test_data_that_identify_less_than_the_target_can_exit_1(model, hp1, tmp_path, capsys):
    """Distinct poses on one line identify 6 of the 18 combinations a tracked position identifies on
    the HP1: exit 1, the one line the docs quote, nothing written; --allow-partial writes the
    calibration and says that it is partial and what stayed nominal."""
    csv_file = _write(tmp_path / "line.csv", _line_csv(model, hp1))
    outs = [tmp_path / "c.toml", tmp_path / "r.json", tmp_path / "r.md"]
    args = ["calibrate", "--data", csv_file, "--out", outs[0], "--json", outs[1], "--report", outs[2]]
    assert _cli(args) == 1
    err = capsys.readouterr().err
    message = "30 distinct poses identify 6 of 18 combinations; `calibrate --suggest` proposes poses"
    assert err.count("\n") == 1 and err.startswith(f"error: --data {csv_file}: {message}"), err
    assert message in DOCS.read_text().replace("\n  ", " ")  # the docs quote this line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["line.csv"]
    assert crun.identifiable(model, np.zeros(3)) == 18
    docs_facts.check("calibration.identifiable", crun.identifiable(model, np.zeros(3)), "d")
    assert _cli([*args, "--allow-partial"]) == 0
    out = capsys.readouterr().out
    assert "PARTIAL (--allow-partial): 6 of the 18 combinations this target can identify; 15 kept" in out
    res = json.loads(outs[1].read_text())
    idn = res["identifiability"]
    assert idn["partial"] and idn["identified"] == 6 and idn["identifiable"] == 18 and len(idn["unidentified"]) == 15
    assert "# PARTIAL (--allow-partial): 6 of the 18" in outs[0].read_text()
    assert "**Partial calibration**" in outs[2].read_text()
    assert _cli(["calibrate", "--suggest", 30, "--allow-partial"]) == 2
    assert "--allow-partial: not an option of calibrate --suggest" in capsys.readouterr().err


def test_the_minimum_and_the_tolerances_are_the_docs(good_csv, hp1, tmp_path):
    """One minimum number of poses, stated once in code and quoted by the docs; the library
    refuses copies as the command line does, so no cross-validation fold holds a copy of a pose
    of its fit."""
    docs_facts.check("calibration.min_poses", calibration.MIN_POSES, "d")
    docs_facts.check("calibration.same_pose_mm", calibration.SAME_POSE_MM, "g")
    docs_facts.check("calibration.length_decimals", digits.LENGTH_DECIMALS, "d")
    docs_facts.check("calibration.report_digits", digits.REPORT_DIGITS, "d")
    data = cdata.read_csv(_write(tmp_path / "c.csv", good_csv + good_csv.splitlines()[3] + "\n"), np.zeros(3))
    with pytest.raises(UsageError, match="line 32 repeats line 4"):
        crun.calibrate(hp1, data)
    tol = calibration.SAME_POSE_MM
    q = np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0 + 0.99 * tol], [1.0, 2.0, 3.0 + 2 * tol], [1.0, 2.0, 3.0]])
    assert crun.repeated_poses(q) == [(1, 0), (3, 0)]


def test_bad_data_through_the_real_command_line(good_csv, tmp_path):
    csv_file = tmp_path / "measured.csv"
    csv_file.write_text(_edit(good_csv, 2, "q1", "abc"))
    res = run_cli("calibrate", "--data", csv_file, "--out", tmp_path / "c.toml")
    assert res.returncode == 2 and res.stderr == f"error: --data {csv_file}: line 2, column q1: not a number: 'abc'\n"
    assert not (tmp_path / "c.toml").exists()


def test_outputs_are_only_new_or_ours(good_csv, tmp_path, capsys):
    csv_file = tmp_path / "measured.csv"
    csv_file.write_text(good_csv)
    foreign = tmp_path / "notes.toml"
    foreign.write_text("# my notes\n")
    assert _cli(["calibrate", "--data", csv_file, "--out", foreign]) == 2
    assert "was not written by this command" in capsys.readouterr().err and foreign.read_text() == "# my notes\n"
    assert _cli(["calibrate", "--data", csv_file, "--out", csv_file]) == 2
    assert "is the --data file" in capsys.readouterr().err
    toml = tmp_path / "c.toml"
    assert _cli(["calibrate", "--data", csv_file, "--out", toml, "--json", toml]) == 2
    assert "the same file as --out" in capsys.readouterr().err and not toml.exists()
    args = [
        "calibrate",
        "--data",
        csv_file,
        "--out",
        toml,
        "--json",
        tmp_path / "r.json",
        "--report",
        tmp_path / "r.md",
    ]
    assert _cli(args) == 0 and _cli(args) == 0  # a second run replaces its own files
    capsys.readouterr()
    assert _cli(["calibrate", "--data", csv_file, "--out", tmp_path / "x.toml", "--report", foreign]) == 2
    assert not (tmp_path / "x.toml").exists()


def test_outliers_are_flagged_and_do_not_move_the_fit(good_csv, tmp_path, hp1):
    text = _edit(good_csv, 6, "x", str(float(good_csv.splitlines()[5].split(",")[3]) + 0.8))
    data = cdata.read_csv(_write(tmp_path / "o.csv", text), np.zeros(3))
    clean = crun.calibrate(hp1, cdata.read_csv(_write(tmp_path / "c.csv", good_csv), np.zeros(3)), folds=2)
    res = crun.calibrate(hp1, data, folds=2)
    assert [o["line"] for o in res["outliers"]] == [6] and res["outliers"][0]["sigmas"] > sv.K_OUTLIER
    assert res["poses_used"] == 29 and not clean["outliers"]
    assert np.max(np.abs(np.array(res["theta"]) - clean["theta"])) < 0.05


def _write(path, text):
    path.write_text(text)
    return path


# --- --simulate and --suggest --------------------------------------------------------------------------


def test_simulate_writes_truth_and_measurements(tmp_path, capsys):
    out = tmp_path / "sim"
    args = [
        "calibrate",
        "--simulate",
        25,
        "--perturb",
        0.3,
        "--noise",
        0.02,
        "--seed",
        4,
        "--out",
        out,
        "--target",
        "-10,5,80",
    ]
    assert _cli(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "measured.csv", "truth.toml"]
    man = output.manifest_of(out)
    assert man["made_by"] == output.MARKER and set(man["files"]) == {"truth.toml", "measured.csv"}
    assert man["target"] == [-10.0, 5.0, 80.0] and man["seed"] == 4
    truth = geometry.load(out / "truth.toml")
    hp1 = geometry.load(geometry.DEFAULT_GEOMETRY)
    d = np.abs(ms.theta_of(truth) - ms.theta_of(hp1))
    assert 0 < d.max() < 5 * 0.3 and any(truth.leg_offsets)
    rows = (out / "measured.csv").read_text().splitlines()
    assert rows[0] == "q1,q2,q3,x,y,z" and len(rows) == 26
    first = (out / "measured.csv").read_bytes()
    assert _cli(args) == 0 and (out / "measured.csv").read_bytes() == first  # ours: replaced, same seed
    (out / "mine.txt").write_text("keep")
    assert _cli(args) == 2 and "did not make" in capsys.readouterr().err
    for bad, message in (
        (["--perturb", "-1"], "--perturb: must be a finite number >= 0"),
        (["--noise", "nan"], "--noise: must be a finite number >= 0"),
    ):
        a = list(map(str, args))
        a[a.index(bad[0]) + 1] = bad[1]
        assert _cli(a) == 2 and message in capsys.readouterr().err
    assert _cli(["calibrate", "--simulate", 5, "--perturb", 0.1, "--out", tmp_path / "n"]) == 2
    assert "--noise: required" in capsys.readouterr().err and not (tmp_path / "n").exists()


def test_suggest_prints_well_conditioned_poses_inside_the_workspace(hp1, model, capsys):
    n = 30
    assert _cli(["calibrate", "--suggest", n]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "x,y,z,q1,q2,q3" and len(out) == n + 1
    rows = np.array([[float(v) for v in line.split(",")] for line in out[1:]])
    P, q = rows[:, :3], rows[:, 3:]
    assert crun.in_reach(hp1, P, margin=0.0).all()
    assert np.allclose(q, model.readings(P, ms.theta_of(hp1)), atol=1e-5)
    assert len({tuple(p) for p in P}) == n
    idn = sv.identify(design.blocks(model, P, np.zeros(3)))
    assert idn.k == 18  # the b_iz + o_i combinations stay below the threshold
    cond = idn.condition_all
    random_conds = [
        sv.identify(design.blocks(model, _poses(hp1, n, 100 + s), np.zeros(3))).condition_all for s in range(10)
    ]
    assert cond < min(random_conds) and cond < np.median(random_conds) / 2
    assert _cli(["calibrate", "--suggest", calibration.MIN_POSES - 1]) == 2
    assert (
        f"--suggest: between {calibration.MIN_POSES} (the fewest distinct poses calibrate accepts)"
        in capsys.readouterr().err
    )


def test_modes_and_their_options(tmp_path, capsys):
    assert _cli(["calibrate", "--suggest", 30, "--out", tmp_path / "x"]) == 2
    assert "--out: not an option of calibrate --suggest" in capsys.readouterr().err
    assert _cli(["calibrate", "--data", tmp_path / "none.csv"]) == 2
    assert "--out: required with --data" in capsys.readouterr().err
    assert _cli(["calibrate", "--data", tmp_path / "none.csv", "--out", tmp_path / "c.toml"]) == 2
    assert "cannot read" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # argparse: exactly one mode
        _cli(["calibrate", "--suggest", "30", "--simulate", "3"])
    assert exc.value.code == 2


# --- the docs page's numbers ------------------------------------------------------------------------------

DOCS = ROOT / "docs" / "calibration.md"
EXAMPLE = "docs/calibration-example"


def _at(obj, key):
    for part in key.split("."):
        obj = obj[int(part)] if isinstance(obj, list) else obj[part]
    return obj


def _docs_table():
    import re

    rows = re.findall(r"^\| ([^|]+?) \| (-?[0-9][0-9.e+-]*) \| `([^`]+)`( \(count\))? \|$", DOCS.read_text(), re.M)
    assert len(rows) >= 30
    return rows


def _shown(value, count):
    if count:
        return str(len(value))
    return str(value) if isinstance(value, int) else f"{value:.4g}"


def test_docs_numbers_are_the_reports():
    """Every number of the worked example is report.json's, to the digits printed."""
    report = json.loads((ROOT / EXAMPLE / "report.json").read_text())
    for label, value, key, count in _docs_table():
        assert _shown(_at(report, key), count) == value, (label, key)


# Tolerances of a number written to its stated digits (derive.calibration.digits): the value
# computed on another CPU or BLAS kernel differs from this machine's in its last bits only (about
# 1e-12 mm for the parameters), but where it lies that close to a rounding boundary it rounds the
# other way, so two files agree to one unit of their last digit and no better.  The factor 1 + 1e-6
# absorbs the binary representation of that decimal unit.
LENGTH_UNIT = 10.0**-digits.LENGTH_DECIMALS * (1 + 1e-6)  # mm: 6 decimals
REPORT_UNIT = 10.0 ** (1 - digits.REPORT_DIGITS) * (1 + 1e-6)  # relative: 6 significant digits
CSV_UNIT = 1e-6 * (1 + 1e-6)  # mm: measured.csv's 6 decimals


def _numbers(obj, key="", length=False):
    """(path, value, is a length) of every number in a JSON value, lengths as digits.rounded has them."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numbers(v, f"{key}.{k}", length or k in digits.LENGTH_KEYS)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _numbers(v, f"{key}.{i}", length)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield key, obj, length


def _same_numbers(a, b, where):
    """Two results agree: integers exactly, lengths within one unit of the 6th decimal, every
    other number within one unit of its 6th significant digit."""
    na, nb = list(_numbers(a)), list(_numbers(b))
    assert [k for k, _, _ in na] == [k for k, _, _ in nb], where
    for (key, x, is_length), (_, y, _) in zip(na, nb):
        if isinstance(x, int) and isinstance(y, int):
            assert x == y, (where, key)
        elif is_length:
            assert abs(x - y) <= LENGTH_UNIT, (where, key, x, y)
        else:
            assert abs(x - y) <= REPORT_UNIT * max(abs(x), abs(y)), (where, key, x, y)


def _masked(text):
    """A file's text with every number replaced: what must agree exactly between two machines."""
    import re

    return re.sub(r"-?\d+(\.\d+)?(e[-+]?\d+)?", "#", text)


def test_written_numbers_carry_the_stated_digits(recovered):
    """calibrated.toml's lengths are multiples of 1e-6 mm; report.json's other numbers have at most
    6 significant digits (so that another machine writes the same file)."""
    raw = tomllib.loads(recovered[1]["toml"].read_text())
    values = [*np.ravel(raw["base"]["points"]), *np.ravel(raw["platform"]["points"]), *raw["legs"]["offset"]]
    assert len(values) == 21 and all(digits.length(v) == v for v in values)
    numbers = list(_numbers(recovered[1]["json"]))
    assert sum(1 for _, v, _ in numbers if isinstance(v, float)) > 100
    for key, v, is_length in numbers:
        if isinstance(v, float):
            assert (digits.length(v) if is_length else digits.significant(v)) == v, key
    assert recovered[1]["json"]["theta"] == values


def test_documented_commands_reproduce_the_example(tmp_path, capsys):
    """The worked example's two commands, run again into a temporary folder, give the committed data
    and the same numbers, compared as numbers to the digits the files state (never as text: the
    last digit may differ on another CPU, see LENGTH_UNIT)."""
    import shlex

    block = DOCS.read_text().split("## Worked example")[1].split("```sh\n")[1].split("```")[0]
    commands = [shlex.split(c) for c in block.replace("\\\n", " ").strip().splitlines()]
    assert len(commands) == 2 and all(c[:3] == ["python", "-m", "derive"] for c in commands)
    for c in commands:
        assert _cli([a.replace(EXAMPLE, str(tmp_path)) for a in c[3:]]) == 0
    capsys.readouterr()
    committed, fresh = ROOT / EXAMPLE, tmp_path
    csv = [np.loadtxt(f / "data" / "measured.csv", delimiter=",", skiprows=1) for f in (committed, fresh)]
    assert csv[0].shape == csv[1].shape == (60, 6) and np.max(np.abs(csv[0] - csv[1])) <= CSV_UNIT
    for rel in ("data/truth.toml", "calibrated.toml"):
        texts = [(f / rel).read_text() for f in (committed, fresh)]
        assert _masked(texts[0]) == _masked(texts[1]), rel
        geos = [geometry.load(f / rel) for f in (committed, fresh)]
        assert np.max(np.abs(ms.theta_of(geos[0]) - ms.theta_of(geos[1]))) <= LENGTH_UNIT, rel
        assert [(g.r_range, g.alpha_range, g.beta_range, g.name) for g in geos] == [
            (geos[0].r_range, geos[0].alpha_range, geos[0].beta_range, geos[0].name)
        ] * 2, rel
    reports = [json.loads((f / "report.json").read_text()) for f in (committed, fresh)]
    for r in reports:
        del r["inputs"], r["files"]  # paths and the CSV's hash (its last digit may differ, above)
    _same_numbers(reports[0], reports[1], "report.json")  # the docs' table quotes these numbers
