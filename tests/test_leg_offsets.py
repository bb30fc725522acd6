"""[legs] offset: every kernel takes and gives encoder readings q_i = |d_i| - o_i, checked against
the model in mpmath, and against the same machine without offsets."""

import numpy as np
import pytest

from derive import geometry, output, pipeline, runtime, verification
from derive.conventions.status import Status
from derive.studies import all_solutions as allsolutions
from derive.verification import dk_newton as dk_check
from tests.conftest import GENERATED

OFFSETS = (0.75, -1.25, 0.5)  # mm


@pytest.fixture(scope="module")
def offset_geometry(tmp_path_factory):
    text = geometry.DEFAULT_GEOMETRY.read_text().replace('name = "tricept"', 'name = "offsets"')
    text += f"\n[legs]\noffset = {list(OFFSETS)}\n"
    path = tmp_path_factory.mktemp("offsets") / "offsets.toml"
    path.write_text(text)
    return geometry.load(path)


@pytest.fixture(scope="module")
def offset_out(offset_geometry, tmp_path_factory):
    gen = pipeline.generate(offset_geometry)
    out = tmp_path_factory.mktemp("offsets-out") / "out"
    output.write_tree(gen.files, out)
    return out, gen


def test_the_hash_changes_only_with_nonzero_offsets(offset_geometry, hp1):
    assert offset_geometry.canonical()["leg_offsets"] == list(OFFSETS)
    assert "leg_offsets" not in hp1.canonical()


def test_kernels_give_and_take_readings(offset_out, py_kernels, hp1):
    out, _ = offset_out
    mod = runtime.load_python(out, "offsets")
    assert tuple(mod.LEG_OFFSETS) == OFFSETS and not hasattr(py_kernels, "LEG_OFFSETS")
    x = verification.random_inputs(hp1, 200, seed=4, spill=0.0)["x"]
    p = geometry.p_of_x(x)
    lengths = py_kernels.ik_p(p)
    # subtracting a constant: exact up to the rounding of the subtraction itself
    np.testing.assert_allclose(mod.ik_p(p), lengths - OFFSETS, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mod.ik_x(x), py_kernels.ik_x(x) - OFFSETS, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(mod.jinv(p), py_kernels.jinv(p))  # a constant does not move J
    got, _, st = mod.dk_newton(lengths - OFFSETS, return_status=True)
    assert np.all(st == Status.OK) and np.max(np.abs(got - p)) < 1e-7
    K = 500.0 * np.eye(3)
    _, _, e = mod.cldk_step_transpose(p, lengths - OFFSETS + 1.0, np.zeros(3), K, 1e-3)
    np.testing.assert_allclose(e, 1.0, rtol=0, atol=1e-12)


def test_c_and_python_against_the_model(offset_out):
    out, gen = offset_out
    results = verification.verify(out, gen.derivation, gen.kernels, n=200)
    assert {(r.language, r.precision) for r in results} == {("c", "double"), ("c", "float"), ("python", "double")}
    assert all(r.passed for r in results), verification.main_report(results)


def test_dk_newton_statuses_take_the_offsets_into_account(offset_out, offset_geometry):
    out, _ = offset_out
    assert all(i.passed for i in dk_check.verify(out, offset_geometry, n=5)), "dk_newton check"
    mod = runtime.load_python(out, "offsets")
    # a reading of -0.5 mm is a leg of 0.25 mm on leg 1 (o = 0.75): positive, so not INVALID
    # for that reason; -0.75 is a zero length there: INVALID_INPUT
    _, _, st = mod.dk_newton([-0.75, 1500.0, 1500.0], return_status=True)
    assert st == Status.INVALID_INPUT
    _, _, st = mod.dk_newton([-0.5, 1500.0, 1500.0], return_status=True)
    assert st == Status.NOT_CONVERGED


def test_every_solution_solves_for_the_readings(offset_geometry, hp1, py_kernels):
    p = np.array([120.0, -80.0, 1300.0])
    lengths = py_kernels.ik_p(p)
    with_offsets = allsolutions.solve(offset_geometry, lengths - OFFSETS)
    plain = allsolutions.solve(hp1, lengths)
    assert len(with_offsets.solutions) == len(plain.solutions) > 0
    np.testing.assert_allclose([s.x for s in with_offsets.solutions], [s.x for s in plain.solutions], rtol=0, atol=1e-9)
    assert with_offsets.q == pytest.approx(tuple(lengths - OFFSETS))


def test_default_geometry_has_no_offset_code():
    c = (GENERATED / "c" / "tricept.c").read_text()
    assert "offset" not in c and "LEG_OFFSETS" not in (GENERATED / "python" / "tricept.py").read_text()
