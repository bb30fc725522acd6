"""The structure identities the kernels use (derive.verification.structure, derive.machine.mirror)
are found per geometry, and their zero tests fail where an identity does not hold."""

from pathlib import Path

import pytest

from derive import geometry
from derive.machine.mirror import SIGNS, Mirror, mirrored_angles
from derive.machine.model import Machine
from derive.model import parallel as M
from derive.verification.structure import (
    gradient_identity,
    leg_length_identity,
    lever_identity,
    mirror_identity,
    mirror_layout_identity,
    structure_identities,
)
from tests.conftest import HP1_TOML

ROOT = Path(__file__).resolve().parents[1]

# the HP1 wrist with its pitch axis tilted 30 deg towards the roll axis: a w_1 + b w_2 has b != 0,
# so theta_1 and theta_3 of the two regular branches are no mirror images (theta_2 still is: its
# subproblem turns u = w_1 about w_2, where the common part a w_1 drops out of Y and X alike)
SKEWED_WRIST = (
    HP1_TOML.replace('name = "tricept"', 'name = "skewed_wrist"')
    + """[wrist]
axes = [
  { point = [0.0, 0.0, 150.0], direction = [0.0, 0.0, 1.0], limits_deg = [-180.0, 180.0] },
  { point = [0.0, 0.0, 150.0], direction = [0.0, 0.8660254037844386, 0.5], limits_deg = [-110.0, 110.0] },
  { point = [0.0, 0.0, 150.0], direction = [0.0, 0.0, 1.0], limits_deg = [-180.0, 180.0] },
]
[tool]
position = [0.0, 0.0, 400.0]
"""
)


@pytest.fixture(scope="module")
def skewed_wrist(tmp_path_factory):
    path = tmp_path_factory.mktemp("skewed_wrist") / "skewed_wrist.toml"
    path.write_text(SKEWED_WRIST)
    return Machine(geometry.load(path))


def test_leg_length_form_holds_where_chosen_and_fails_planar_on_a_raised_platform():
    hp1 = M.derive(geometry.load(ROOT / "derive/geometries/tricept_hp1.toml")).numeric
    skewed = M.derive(geometry.load(ROOT / "tests/geometries/skewed.toml")).numeric
    assert any(b[2] != 0 for b in skewed.platform), "the test needs a platform point off z = 0"
    assert leg_length_identity(hp1).passed and "p . R b_i = 0" in leg_length_identity(hp1).name
    assert leg_length_identity(skewed).passed and "r b_iz" in leg_length_identity(skewed).name
    assert not leg_length_identity(skewed, planar=True).passed


def test_factored_half_dq_dp_holds_on_planar_and_raised_platforms_and_a_wrong_sign_fails():
    """M = (1/2) dQ/dp in the factored form the kernels take (Model.leg_turns): on the HP1 (every
    b_iz = 0) and on a platform with points off z = 0 (the b_iz R e_z term); with the sign of the
    beta term flipped the zero test says no."""
    hp1 = M.derive(geometry.load(ROOT / "derive/geometries/tricept_hp1.toml")).numeric
    skewed = M.derive(geometry.load(ROOT / "tests/geometries/skewed.toml")).numeric
    assert gradient_identity(hp1).passed and gradient_identity(skewed).passed
    broken = M.Model(hp1.base, hp1.platform)
    broken.__dict__["leg_turns"] = [(ga, -gb) for ga, gb in hp1.leg_turns]
    assert any(gb != 0 for _, gb in hp1.leg_turns)
    assert not gradient_identity(broken).passed


def test_equilateral_layout_mirrors_legs_2_and_3_only():
    """The HP1's legs 2 and 3 are mirror images in y (the kernels split their Q into E +- O);
    forced on legs 1 and 2 the zero test says no; the skewed layout mirrors no pair."""
    hp1 = M.derive(geometry.load(ROOT / "derive/geometries/tricept_hp1.toml")).numeric
    skewed = M.derive(geometry.load(ROOT / "tests/geometries/skewed.toml")).numeric
    assert hp1.mirrored_legs == (1, 2) and mirror_layout_identity(hp1, (1, 2)).passed
    assert not mirror_layout_identity(hp1, (0, 1)).passed
    assert skewed.mirrored_legs is None


def test_orthogonal_wrists_mirror_every_angle():
    """(theta_1 + pi, -theta_2, theta_3 + pi): the roll-pitch-roll wrist's two branches."""
    m = Machine(geometry.load(ROOT / "derive/geometries/tricept_hp1_wrist.toml"))
    assert m.mirrors == [Mirror(0, -1, -1), Mirror(1, -1, 1), Mirror(2, -1, -1)]
    found = structure_identities(M.derive(m.geo))
    assert len(found) == 5 and all(i.passed for i in found)


def test_skewed_wrist_mirrors_only_theta_2_and_a_forced_mirror_fails(skewed_wrist):
    ik = skewed_wrist.inverse_kinematics
    assert mirrored_angles(ik) == [Mirror(1, -1, 1)]
    assert mirror_identity(ik, [Mirror(1, -1, 1)]).passed
    for joint in (0, 2):
        for s_y, s_x in SIGNS:
            assert not mirror_identity(ik, [Mirror(joint, s_y, s_x)]).passed, (joint, s_y, s_x)


def test_tool_point_on_the_last_axis_found_per_geometry():
    """The three-axis wrist's tool point lies on its last axis (z); the A/C head's spindle does not
    lie on its last axis (A, along x): there the identity is not used, and forced it fails."""
    wrist = Machine(geometry.load(ROOT / "derive/geometries/tricept_hp1_wrist.toml"))
    head = Machine(geometry.load(ROOT / "derive/geometries/tricept_hp1_ac_head.toml"))
    assert wrist.lever_on_last_axis == 250 and lever_identity(wrist).passed
    assert head.lever_on_last_axis is None
    assert not lever_identity(head).passed
