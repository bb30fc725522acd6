"""The paper check: every printed entry is judged, the zero test can fail, errata are stable."""

import json
import re

import pytest
import sympy as sp

from derive.model import algebra
from derive.model import parallel as M
from derive.paper import check
from derive.paper import equations as paper
from tests import docs_facts
from tests.conftest import GENERATED, SKEWED, run_cli

NOT_CONSISTENT = {("3", (1, 3)): "inconsistent", ("6", (2, 3)): "unreadable", ("10", (3, 1)): "inconsistent"}


@pytest.fixture(scope="module")
def findings():
    return check.compare_paper()


def test_every_transcribed_entry_is_judged(findings):
    expected = sum(len(v) for v in paper.EQUATIONS.values())
    assert len(findings) == expected == 3 + 9 + 3 + 9 + 9 + 6
    assert {f.status for f in findings} <= {"consistent", "inconsistent", "unreadable"}


def test_the_errata_found(findings):
    """Which entries disagree is a finding of the check; this pins it so that a regression shows."""
    found = {(f.equation, f.entry): f.status for f in findings if f.status != "consistent"}
    assert found == NOT_CONSISTENT


def test_eq3_entry_13_witness_shows_the_missing_cos_beta(findings):
    f = next(f for f in findings if (f.equation, f.entry) == ("3", (1, 3)))
    w = f.witness
    # the derived entry is the printed one times cos(beta), evaluated at the witness point
    assert w["derived"] == pytest.approx(w["printed"] * sp.cos(w["at"]["beta"]), rel=1e-12)


def test_unreadable_entry_agrees_under_its_plausible_reading(findings):
    f = next(f for f in findings if (f.equation, f.entry) == ("6", (2, 3)))
    assert "agrees with the derivation" in f.note


def test_eq10_true_minimum_of_z(findings):
    f = next(f for f in findings if (f.equation, f.entry) == ("10", (3, 1)))
    # z = r cos(alpha) cos(beta) is least at r_min and the largest |alpha|, |beta|
    assert f.witness["at"]["r"] == 930.0
    assert abs(f.witness["at"]["alpha_deg"]) == 60.0 and abs(f.witness["at"]["beta_deg"]) == 60.0
    assert f.witness["derived"] == pytest.approx(930.0 * 0.5 * 0.5)


_MUTANTS = [pe for eq in paper.EQUATIONS.values() for pe in eq if pe.expr is not None]


@pytest.mark.parametrize("pe", _MUTANTS, ids=lambda pe: f"eq{pe.equation}-{pe.entry}")
def test_zero_test_rejects_a_perturbed_entry(pe):
    """The check is not vacuous: a small change to any printed entry is found."""
    model = M.symbolic_equilateral()
    derived, radicals = check._derived_entry(model, pe)
    bump = {
        "2": M.b * sp.sin(M.beta) / 7,
        "3": sp.sin(M.alpha) * sp.sin(M.beta) / 3,
        "4": M.a * M.b / 5,
        "6": sp.cos(M.alpha) / (3 * paper.q1),
        "9": M.px / (M.px**2 + M.py**2 + M.pz**2),
        "10": sp.Rational(1, 2),
    }[pe.equation]
    assert algebra.is_zero(pe.expr - derived, radicals) == ((pe.equation, pe.entry) not in NOT_CONSISTENT)
    assert not algebra.is_zero(pe.expr + bump - derived, radicals)


def test_zero_test_on_known_identities():
    s, c = sp.sin(M.alpha), sp.cos(M.alpha)
    assert algebra.is_zero(s**2 + c**2 - 1)
    assert algebra.is_zero(sp.sin(2 * M.alpha) - 2 * s * c)
    assert not algebra.is_zero(s**2 - c**2)
    R = sp.Symbol("R", positive=True)
    rad = M.px**2 + M.pz**2
    assert algebra.is_zero(sp.sqrt(rad) ** 3 - rad * sp.sqrt(rad), [(R, rad)])
    assert not algebra.is_zero(sp.sqrt(rad) - M.px, [(R, rad)])


def test_identities_hold(hp1_generated):
    assert all(i.passed for i in hp1_generated.identities)
    assert len(hp1_generated.identities) == 5


def test_report_lists_errata_and_every_equation():
    text = (GENERATED / "REPORT.md").read_text()
    assert "## Errata found" in text and "DO NOT EDIT" in text
    for number in paper.EQUATIONS:
        assert f"## Eq. ({number})" in text
    assert "2 inconsistent, 1 unreadable" in text


@pytest.fixture(scope="module")
def check_json(tmp_path_factory):
    path = tmp_path_factory.mktemp("check") / "check.json"
    res = run_cli("check", "--json", path)
    return res, json.loads(path.read_text())


@pytest.mark.thorough
def test_check_passes_and_writes_the_json_contract(check_json):
    res, data = check_json
    assert res.returncode == 0, res.stdout + res.stderr
    assert set(data) >= {"paper", "identities", "kernels", "fresh"} and data["fresh"] is True
    e = next(d for d in data["paper"] if d["equation"] == "3" and d["entry"] == [1, 3])
    assert e["status"] == "inconsistent" and e["printed"] == r"s_{\alpha}" and r"c_{\beta}" in e["derived"]
    assert all(set(d) >= {"equation", "entry", "status", "printed", "derived"} for d in data["paper"])
    assert all(d["status"] == "pass" for d in data["identities"] + data["kernels"])
    assert {k["language"] for k in data["kernels"]} == {"c", "python"}
    assert {k["precision"] for k in data["kernels"]} == {"double", "float"}
    assert all(k["points"] >= 1000 for k in data["kernels"])
    # the saved CasADi functions, under their own key
    assert {k["function"] for k in data["casadi"]} == {
        "ik_x",
        "ik_p",
        "ta",
        "jinv",
        "jacobian",
        "cldk_step_inverse",
        "cldk_step_transpose",
        "ratios",
    }
    assert all(k["status"] == "pass" and k["points"] >= 1000 for k in data["casadi"])
    _docs_quote_the_check(data)


def _docs_quote_the_check(data):
    """docs/derivation.md, docs/direct-kinematics.md and docs/firmware.md quote what this check
    printed (deterministic: fixed points, the installed compilers)."""
    err = {
        (k["function"], k["language"], k["precision"]): k["max_error_ulps"] for k in data["kernels"] + data["casadi"]
    }
    functions = list(dict.fromkeys(k["function"] for k in data["kernels"]))

    def cell(key):
        return f"{err[key]:.2f}" if key in err else "–"

    docs_facts.check_table(
        "accuracy",
        [
            [
                f"`{fn}`",
                *(
                    cell((fn, lang, prec))
                    for lang, prec in (("c", "double"), ("c", "float"), ("python", "double"), ("casadi", "double"))
                ),
            ]
            for fn in functions
        ],
    )
    relative = next(
        k["max_relative_error"]
        for k in data["kernels"]
        if (k["function"], k["language"], k["precision"]) == ("ik_p", "c", "float")
    )
    docs_facts.check("firmware.ik_p.float_relative", relative, ".1e")
    rows = []
    for lang, label in (("c double", "C double"), ("c float", "C float"), ("python", "Python twin")):
        i = next(i for i in data["identities"] if i["name"].startswith(f"dk_newton ({lang}) converges"))
        assert i["status"] == "pass", i
        poses, tol = re.fullmatch(r"(\d+) poses, tol (\S+) mm", i["method"]).groups()
        worst, mean, dp = re.search(
            r"worst (\d+) iterations, mean (\S+), .*max \|p - p_true\| (\S+) mm", i["detail"]
        ).groups()
        rows.append([label, poses, tol, worst, mean, dp])
    docs_facts.check_table("dk_newton.grid", rows)


# --- the paper's robot, and its poses in another workspace ---------------------------------------


def _geo(**change):
    from derive import geometry

    data = {
        "name": "g",
        "base": {"side": 600.0},
        "platform": {"side": 173.0},
        "workspace": {"r": [930.0, 1530.0], "alpha_deg": [-60.0, 60.0], "beta_deg": [-60.0, 60.0]},
    }
    for key, value in change.items():
        section, field = key.split("__")
        data[section] = {**data[section], field: value} if field != "points" else {"points": value}
    return geometry.from_dict(data)


def test_is_paper_geometry_decides_in_one_place(hp1):
    from derive import geometry

    assert paper.is_paper_geometry(hp1) and paper.is_paper_geometry(_geo())
    assert not paper.is_paper_geometry(geometry.load(SKEWED))
    for change in (
        {"base__side": 601.0},
        {"platform__side": 172.0},
        {"workspace__r": [930.0, 1500.0]},
        {"workspace__alpha_deg": [-60.0, 55.0]},
        {"workspace__beta_deg": [-59.0, 60.0]},
        {"base__points": [list(v) for v in geometry.equilateral_points(600.0)]},
    ):
        assert not paper.is_paper_geometry(_geo(**change)), change


def test_the_mapping_keeps_places_in_the_box(hp1):
    """On the paper's box the map is the identity; on another its corners, middle and r range go
    to that box's, and every pose of the paper's box lands inside it."""
    import math

    import numpy as np

    rng = np.random.default_rng(2)
    deg = np.radians
    x = np.stack([rng.uniform(930, 1530, 200), deg(rng.uniform(-60, 60, 200)), deg(rng.uniform(-60, 60, 200))], -1)
    for xi in x:
        np.testing.assert_allclose(paper.map_x(hp1, xi), xi, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(paper.x_of(paper.p_of(xi)), xi, rtol=1e-12, atol=1e-12)
    other = _geo(
        base__side=800.0,
        workspace__r=[1100.0, 1900.0],
        workspace__alpha_deg=[-20.0, 50.0],
        workspace__beta_deg=[-45.0, 15.0],
    )
    lo = np.array([1100.0, deg(-20.0), deg(-45.0)])
    hi = np.array([1900.0, deg(50.0), deg(15.0)])
    np.testing.assert_allclose(paper.map_x(other, (930.0, -math.pi / 3, -math.pi / 3)), lo, rtol=1e-8)
    np.testing.assert_allclose(paper.map_x(other, (1530.0, math.pi / 3, math.pi / 3)), hi, rtol=1e-8)
    np.testing.assert_allclose(paper.map_x(other, (1230.0, 0.0, 0.0)), (lo + hi) / 2, rtol=1e-12)
    assert [paper.map_radius(other, r) for r in (930.0, 1230.0, 1530.0)] == [1100.0, 1500.0, 1900.0]
    mapped = np.array([paper.map_x(other, xi) for xi in x] + [paper.map_x(other, (2000.0, 1.2, -1.2))])
    assert np.all(mapped > lo) and np.all(mapped < hi)  # strictly inside, also from outside (clamped)


def test_report_says_the_errata_concern_the_paper_on_another_robot(skewed_out):
    own = (skewed_out / "REPORT.md").read_text()
    assert "The errata below concern the printed paper, not the robot `skewed`" in own
    assert "concern the printed paper" not in (GENERATED / "REPORT.md").read_text()


def test_check_paper_section_says_whose_errata_they_are(findings, hp1):
    from derive import geometry
    from derive.commands.check import paper_section

    ours = paper_section(hp1, findings)
    assert ours[0] == "Paper (printed beside derived):" and "36 of 39 entries consistent" in ours[-1]
    other = paper_section(geometry.load(SKEWED), findings)
    assert other[:-1] == ours
    assert (
        other[-1].startswith("  These concern the printed paper, not 'skewed'")
        and "not faults of 'skewed'" in other[-1]
    )
