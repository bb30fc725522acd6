"""Geometry files: the default, explicit points, and every kind of bad input."""

import math
from pathlib import Path

import pytest

from derive import geometry
from tests.conftest import HP1_TOML, run_cli

GOOD = HP1_TOML


def test_default_geometry_is_the_papers(hp1):
    assert hp1.name == "tricept" and hp1.equilateral
    assert hp1.base_side == 600.0 and hp1.platform_side == 173.0
    # side/sqrt(3) from the centre, point 1 on +x, 120 degrees apart
    for pts, side in ((hp1.base_points, 600.0), (hp1.platform_points, 173.0)):
        assert pts[0] == pytest.approx((side / math.sqrt(3), 0, 0))
        for i in range(3):
            assert math.hypot(*pts[i]) == pytest.approx(side / math.sqrt(3))
            assert math.dist(pts[i], pts[(i + 1) % 3]) == pytest.approx(side)
        assert math.atan2(pts[1][1], pts[1][0]) == pytest.approx(2 * math.pi / 3)


def test_hash_is_stable_and_covers_values(hp1):
    again = geometry.load(geometry.DEFAULT_GEOMETRY)
    assert again.sha256 == hp1.sha256
    other = geometry.from_dict(_parse(GOOD.replace("173.0", "174.0")))
    assert other.sha256 != hp1.sha256


def _parse(text):
    import tomllib

    return tomllib.loads(text)


BAD = [
    ("malformed", 'name = "tricept"\n[base\nside = 600.0\n', "(file)", "malformed TOML"),
    ("missing key", GOOD.replace("beta_deg = [-60.0, 60.0]\n", ""), "workspace.beta_deg", "missing"),
    ("missing table", GOOD.split("[platform]")[0] + GOOD.split("side = 173.0\n")[1], "platform", "missing"),
    ("unknown key", GOOD.replace("[base]\n", "[base]\ncolour = 1\n"), "base.colour", "unknown key"),
    ("unknown top key", "mass = 3.0\n" + GOOD, "mass", "unknown key"),
    ("wrong type side", GOOD.replace("side = 600.0", 'side = "600"'), "base.side", "must be a number"),
    ("bool side", GOOD.replace("side = 600.0", "side = true"), "base.side", "must be a number"),
    ("wrong type name", GOOD.replace('name = "tricept"', "name = 3"), "name", "must be a string"),
    ("wrong type interval", GOOD.replace("r = [930.0, 1530.0]", "r = 930.0"), "workspace.r", "two numbers"),
    ("nan", GOOD.replace("side = 173.0", "side = nan"), "platform.side", "finite"),
    ("inf", GOOD.replace("r = [930.0, 1530.0]", "r = [930.0, inf]"), "workspace.r[1]", "finite"),
    ("side zero", GOOD.replace("side = 600.0", "side = 0.0"), "base.side", "> 0"),
    ("side negative", GOOD.replace("side = 173.0", "side = -173.0"), "platform.side", "> 0"),
    (
        "both side and points",
        GOOD.replace("side = 600.0", "side = 600.0\npoints = [[1,0,0],[0,1,0],[0,0,1]]"),
        "base",
        "exactly one",
    ),
    ("coincident", GOOD.replace("side = 600.0", "points = [[1.0,0,0],[1.0,0,0],[0,1,0]]"), "base.points", "coincide"),
    ("collinear", GOOD.replace("side = 173.0", "points = [[0,0,0],[1,1,1],[2,2,2]]"), "platform.points", "collinear"),
    ("two points", GOOD.replace("side = 173.0", "points = [[0,0,0],[1,1,1]]"), "platform.points", "three points"),
    (
        "short point",
        GOOD.replace("side = 173.0", "points = [[0,0],[1,0,0],[0,1,0]]"),
        "platform.points[0]",
        "[x, y, z]",
    ),
    ("reversed r", GOOD.replace("r = [930.0, 1530.0]", "r = [1530.0, 930.0]"), "workspace.r", "reversed"),
    (
        "reversed alpha",
        GOOD.replace("alpha_deg = [-60.0, 60.0]", "alpha_deg = [60.0, -60.0]"),
        "workspace.alpha_deg",
        "reversed",
    ),
    ("r_min zero", GOOD.replace("r = [930.0, 1530.0]", "r = [0.0, 1530.0]"), "workspace.r", "r_min must be > 0"),
    (
        "alpha 90",
        GOOD.replace("alpha_deg = [-60.0, 60.0]", "alpha_deg = [-90.0, 60.0]"),
        "workspace.alpha_deg",
        "< 90 deg",
    ),
    ("beta 90", GOOD.replace("beta_deg = [-60.0, 60.0]", "beta_deg = [-60.0, 95.0]"), "workspace.beta_deg", "< 90 deg"),
    ("name not identifier", GOOD.replace('name = "tricept"', 'name = "tri-cept"'), "name", "not a C identifier"),
    ("name keyword", GOOD.replace('name = "tricept"', 'name = "double"'), "name", "not a C identifier"),
    ("name digit", GOOD.replace('name = "tricept"', 'name = "3d"'), "name", "not a C identifier"),
    # the ranges where double is meaningful (derive/conventions/ranges.py): the error states the range
    ("r huge", GOOD.replace("r = [930.0, 1530.0]", "r = [1000.0, 1e300]"), "workspace.r[1]", "1e-06 .. 1e+06 mm"),
    (
        "point far",
        GOOD.replace("side = 600.0", "points = [[1e12,0,0],[-300,519.6,0],[-300,-519.6,0]]"),
        "base.points[0][0]",
        "1e-12 <= |value| <= 1e+06 mm",
    ),
    ("offset tiny", GOOD + "[legs]\noffset = [1e-300, 0.0, 0.0]\n", "legs.offset[0]", "0 or 1e-12"),
    ("side tiny", GOOD.replace("side = 173.0", "side = 1e-9"), "platform.side", "1e-06 .. 1e+06 mm"),
    ("integer beyond double", GOOD.replace("side = 600.0", "side = 9" + "9" * 400), "base.side", "finite"),
    ("sliver", GOOD.replace("side = 173.0", "side = 1e-3"), "platform.side", "10 significant digits"),
    # leg 1 of zero length at r = 1200, alpha = beta = 0: the base joint sits where the platform joint arrives
    (
        "vanishing leg",
        GOOD.replace("side = 600.0", "points = [[0.0,0.0,1200.0],[400.0,0.0,0.0],[-200.0,300.0,0.0]]").replace(
            "side = 173.0", "points = [[0.0,0.0,0.0],[100.0,0.0,0.0],[0.0,100.0,0.0]]"
        ),
        "base.points",
        "zero length",
    ),
]


@pytest.mark.parametrize("case,text,key,problem", BAD, ids=[b[0] for b in BAD])
def test_bad_geometry_is_refused(tmp_path, case, text, key, problem):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(geometry.GeometryError) as info:
        geometry.load(bad)
    assert info.value.key == key, str(info.value)
    assert problem in info.value.problem


def test_vanishing_leg_is_found_exactly():
    """The exact solver finds the pose; a tiny shift of the joint out of reach passes."""
    data = _parse(BAD[-1][1])
    with pytest.raises(geometry.GeometryError) as info:
        geometry.from_dict(data)
    assert "r = 1200 mm, alpha = 0 deg, beta = 0 deg" in str(info.value)
    data["base"]["points"][0] = [0.0, 0.0, 2000.0]  # beyond r_max = 1530: no zero inside
    geometry.from_dict(data)


@pytest.mark.parametrize("case,text,key,problem", BAD, ids=[b[0] for b in BAD])
def test_cli_refuses_bad_geometry_and_leaves_output_untouched(tmp_path, capsys, case, text, key, problem):
    """Every kind of bad geometry through the command line (in process, for speed): exit 2, one
    line naming the key, and the output folder as it was."""
    from derive.commands import cli

    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("previous output")
    assert cli.main(["regenerate", "--geometry", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert key in err and problem in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "previous output"


def test_cli_exit_status_in_a_real_process(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD[11][1])
    res = run_cli("regenerate", "--geometry", bad, "--out", tmp_path / "out")
    assert res.returncode == 2 and "base.side" in res.stderr and not (tmp_path / "out").exists()


def test_unreadable_file(tmp_path):
    res = run_cli("check", "--geometry", tmp_path / "nope.toml")
    assert res.returncode == 2 and "(file)" in res.stderr and "cannot read" in res.stderr


def test_explicit_points_equal_to_sides_give_the_same_points(tmp_path, hp1):
    pts = lambda ps: "[" + ", ".join("[" + ", ".join(repr(c) for c in p) + "]" for p in ps) + "]"  # noqa: E731
    text = GOOD.replace("side = 600.0", f"points = {pts(hp1.base_points)}").replace(
        "side = 173.0", f"points = {pts(hp1.platform_points)}"
    )
    (tmp_path / "g.toml").write_text(text)
    g = geometry.load(tmp_path / "g.toml")
    assert not g.equilateral and g.base_points == hp1.base_points


def test_skewed_geometry_loads():
    from tests.conftest import SKEWED

    g = geometry.load(SKEWED)
    assert g.name == "skewed" and not g.equilateral
    assert Path(g.source).name == "skewed.toml"
