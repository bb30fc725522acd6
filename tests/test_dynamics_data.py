"""The [dynamics] section of a geometry file: what it reads, and every kind of bad data refused with
exit status 2 and one line naming the key, the output folder untouched."""

import pytest

from derive import geometry
from tests.conftest import HP1_TOML, run_cli

PARALLEL = HP1_TOML
WRIST = (
    PARALLEL
    + """[wrist]
axes = [
  { point = [0.0, 0.0, 150.0], direction = [0.0, 0.0, 1.0], limits_deg = [-180.0, 180.0] },
  { point = [0.0, 0.0, 150.0], direction = [0.0, 1.0, 0.0], limits_deg = [-110.0, 110.0] },
]
[tool]
position = [0.0, 0.0, 400.0]
"""
)
BODIES = """[dynamics.moving]
mass = 95.0
com = [0.0, 0.0, -140.0]
inertia = [[2.1, 0.0, 0.0], [0.0, 2.3, 0.0], [0.0, 0.0, 1.4]]
[dynamics.tube]
mass = 40.0
com = [0.0, 0.0, 450.0]
inertia = [[3.5, 0.0, 0.0], [0.0, 3.5, 0.0], [0.0, 0.0, 0.2]]
[dynamics.cylinder]
mass = 18.0
com = 350.0
inertia = 0.9
[dynamics.piston]
mass = 9.0
com = 400.0
inertia = 0.5
"""
WRIST_BODY = """[[dynamics.wrist]]
mass = 12.0
com = [0.0, 0.0, 150.0]
inertia = [[0.10, 0.0, 0.0], [0.0, 0.12, 0.0], [0.0, 0.0, 0.05]]
"""
GOOD_WRIST = (
    WRIST
    + "[dynamics]\n"
    + BODIES
    + WRIST_BODY * 2
    + """[dynamics.friction]
viscous = [900.0, 900.0, 900.0, 0.8, 0.6]
coulomb = [40.0, 40.0, 40.0, 1.5, 1.2]
"""
)


def _load(tmp_path, text):
    path = tmp_path / "g.toml"
    path.write_text(text)
    return geometry.load(path)


def test_the_section_is_read(tmp_path):
    geo = _load(tmp_path, GOOD_WRIST)
    d = geo.dynamics
    assert d.gravity == (0.0, 0.0, -9.81)  # the default
    assert d.moving.mass == 95.0 and d.moving.com == (0.0, 0.0, -140.0)
    assert d.cylinder.com == 350.0 and d.piston.inertia == 0.5
    assert len(d.wrist) == 2 and d.viscous[3] == 0.8 and d.coulomb == (40.0, 40.0, 40.0, 1.5, 1.2)


def test_without_the_section_nothing_changes(tmp_path):
    """No [dynamics]: no dynamics, and the hash is the one every such file had."""
    plain = _load(tmp_path, PARALLEL)
    assert plain.dynamics is None and "dynamics" not in plain.canonical()
    with_dyn = _load(tmp_path, PARALLEL + "[dynamics]\n" + BODIES)
    assert with_dyn.dynamics.wrist == () and with_dyn.sha256 != plain.sha256
    assert with_dyn.dynamics.viscous == (0.0, 0.0, 0.0) and not with_dyn.dynamics.friction


def _swap(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


# the last: principal moments (0.1, 0.1, 0.3) turned 45 deg about y: its diagonal (0.2, 0.1, 0.2) passes
# the triangle inequality, its principal moments do not
BAD = [
    ("negative mass", _swap(GOOD_WRIST, "mass = 95.0", "mass = -1.0"), "dynamics.moving.mass", ">= 0"),
    ("non-finite mass", _swap(GOOD_WRIST, "mass = 40.0", "mass = nan"), "dynamics.tube.mass", "finite"),
    ("infinite leg mass", _swap(GOOD_WRIST, "mass = 18.0", "mass = inf"), "dynamics.cylinder.mass", "finite"),
    ("negative leg inertia", _swap(GOOD_WRIST, "inertia = 0.5", "inertia = -0.5"), "dynamics.piston.inertia", ">= 0"),
    (
        "not symmetric",
        _swap(GOOD_WRIST, "[[2.1, 0.0, 0.0], [0.0, 2.3", "[[2.1, 0.3, 0.0], [0.0, 2.3"),
        "dynamics.moving.inertia",
        "not symmetric",
    ),
    (
        "not PSD",
        _swap(
            GOOD_WRIST,
            "[[3.5, 0.0, 0.0], [0.0, 3.5, 0.0], [0.0, 0.0, 0.2]]",
            "[[3.5, 0.0, 0.0], [0.0, 3.5, 0.0], [0.0, 0.0, -0.2]]",
        ),
        "dynamics.tube.inertia",
        "positive semi-definite",
    ),
    (
        "triangle",
        _swap(
            GOOD_WRIST,
            "[[2.1, 0.0, 0.0], [0.0, 2.3, 0.0], [0.0, 0.0, 1.4]]",
            "[[0.5, 0.0, 0.0], [0.0, 0.6, 0.0], [0.0, 0.0, 1.4]]",
        ),
        "dynamics.moving.inertia",
        "triangle inequality",
    ),
    (
        "triangle off-diagonal",
        _swap(
            GOOD_WRIST,
            "[[0.10, 0.0, 0.0], [0.0, 0.12, 0.0], [0.0, 0.0, 0.05]]",
            "[[0.2, 0.0, -0.1], [0.0, 0.1, 0.0], [-0.1, 0.0, 0.2]]",
        ),
        "dynamics.wrist[0].inertia",
        "triangle inequality",
    ),
    ("wrist count", WRIST + "[dynamics]\n" + BODIES + WRIST_BODY, "dynamics.wrist", "one [[dynamics.wrist]] per"),
    ("wrist bodies without a wrist", PARALLEL + "[dynamics]\n" + BODIES + WRIST_BODY, "dynamics.wrist", "(0), got 1"),
    (
        "friction length",
        _swap(GOOD_WRIST, "viscous = [900.0, 900.0, 900.0, 0.8, 0.6]", "viscous = [900.0, 0.8]"),
        "dynamics.friction.viscous",
        "list of 5",
    ),
    (
        "negative friction",
        _swap(GOOD_WRIST, "coulomb = [40.0, 40.0, 40.0, 1.5, 1.2]", "coulomb = [40.0, 40.0, 40.0, -1.5, 1.2]"),
        "dynamics.friction.coulomb[3]",
        ">= 0",
    ),
    ("missing body", _swap(GOOD_WRIST, "[dynamics.tube]", "[dynamics.tubes]"), "dynamics.tubes", "unknown key"),
    ("missing key", _swap(GOOD_WRIST, "com = 350.0\n", ""), "dynamics.cylinder.com", "missing"),
    (
        "gravity",
        _swap(GOOD_WRIST, "[dynamics]\n", "[dynamics]\ngravity = [0.0, -9.81]\n"),
        "dynamics.gravity",
        "three numbers",
    ),
]


@pytest.mark.parametrize("case, text, key, problem", BAD, ids=[b[0] for b in BAD])
def test_bad_data_is_refused_naming_the_key(tmp_path, case, text, key, problem):
    with pytest.raises(geometry.GeometryError) as exc:
        _load(tmp_path, text)
    assert exc.value.key == key and problem in exc.value.problem, str(exc.value)


def test_the_command_exits_2_and_leaves_the_output_untouched(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD[0][1])
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    res = run_cli("regenerate", "--geometry", bad, "--out", out)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "dynamics.moving.mass" in res.stderr and "Traceback" not in res.stderr
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"] and (out / "mine.txt").read_text() == "keep"
