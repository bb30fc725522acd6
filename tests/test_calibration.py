"""Calibration: the [legs] offset key, the measurement model and its derivatives, identification,
the solve on synthetic data (the issue's done-when criterion), the command line's bad-data cases,
--simulate and --suggest."""
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from derive import geometry
from tests.conftest import GENERATED, ROOT, SKEWED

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
    assert geometry.from_dict(tomllib.loads(SKEWED.read_text() + "[legs]\noffset = [0, 0, 0]\n")).sha256 == skewed.sha256


def test_nonzero_offsets_are_read_and_hashed(hp1):
    geo = geometry.from_dict(tomllib.loads(HP1_TEXT + "\n[legs]\noffset = [0.25, -1, 3]\n"))
    assert geo.leg_offsets == (0.25, -1.0, 3.0)
    assert geo.canonical()["leg_offsets"] == [0.25, -1.0, 3.0]
    assert geo.sha256 != hp1.sha256


@pytest.mark.parametrize("legs, key, problem", [
    ("[legs]\noffset = [1, 2]\n", "legs.offset", "three numbers"),
    ("[legs]\noffset = 1.0\n", "legs.offset", "three numbers"),
    ("[legs]\noffset = [1, nan, 2]\n", "legs.offset[1]", "finite"),
    ("[legs]\noffset = [1, 2, inf]\n", "legs.offset[2]", "finite"),
    ("[legs]\noffset = [1, \"2\", 3]\n", "legs.offset[1]", "must be a number"),
    ("[legs]\noffset = [1, true, 3]\n", "legs.offset[1]", "must be a number"),
    ("[legs]\nzero = [1, 2, 3]\n", "legs.zero", "unknown key"),
    ("legs = 3\n", "legs", "must be a table"),
])
def test_bad_offsets_name_the_key(legs, key, problem):
    text = HP1_TEXT.replace('name = "tricept"', 'name = "tricept"\n' + legs) if legs.startswith("legs =") \
        else HP1_TEXT + "\n" + legs
    with pytest.raises(geometry.GeometryError) as exc:
        geometry.from_dict(tomllib.loads(text))
    assert exc.value.key == key and problem in exc.value.problem
