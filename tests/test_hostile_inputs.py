"""Regression tests for what the fuzzer found (tools/firmware/fuzz_target.c), C and Python.

Before the fix, finite inputs far outside any machine gave inf or NaN outputs with status OK or
OUTSIDE_WORKSPACE: p with tiny x and z (1/rho^2 overflows) in ta, huge tau in statics, huge K,
dt or qd in both CLDK steps (jinv, whose rows carry 1/rho once, stays finite there: see below).
Every kernel now ends with INVALID_INPUT, outputs untouched, unless all of its outputs are finite.
The invariants checked here are the fuzz target's.
"""

import numpy as np
import pytest

from derive import verification
from derive.conventions.status import Status

OK, OUTSIDE, SINGULAR, INVALID = Status.OK, Status.OUTSIDE_WORKSPACE, Status.SINGULAR, Status.INVALID_INPUT
SENTINEL = 12345.0
TINY = {"double": 1e-160, "float": 1e-20}  # rho^2 is subnormal: 1/rho^2 overflows
HUGE = {"double": 1e300, "float": 1e37}


@pytest.fixture(scope="module")
def base(hp1, hp1_generated, py_kernels):
    """One valid set of arguments for every input name of every kernel, built as the host check
    builds them (derive.verification), so that kernels added later get theirs without touching this file."""
    inputs = verification.random_inputs(hp1, 1, seed=7)
    inputs["p"] = np.array([[100.0, -50.0, 1400.0]])  # well inside the workspace
    ik_q = py_kernels.ik_p(inputs["p"])
    args = {}
    for k in hp1_generated.kernels:
        args.update({n: np.asarray(v, dtype=float) for n, v in verification.kernel_inputs(k, inputs, 0, ik_q).items()})
    return args


def _cases(precision):
    t, h = TINY[precision], HUGE[precision]
    return [
        ("tiny p", {"p": np.array([t, 0.0, t])}),
        ("tiny p, large y", {"p": np.array([t, 1000.0, t])}),
        ("huge p", {"p": np.array([h, h, h])}),
        ("huge tau", {"tau": np.array([h, -h, h])}),
        ("huge K", {"K": np.full(9, h)}),
        ("huge dt", {"dt": h}),
        ("huge qd", {"qd": np.array([h, 0.0, -h])}),
        ("huge qd_dot", {"qd_dot": np.array([h, h, h])}),
        ("subnormal dt", {"dt": 1e-310 if precision == "double" else 1e-42}),
        ("indefinite K", {"K": -500 * np.eye(3).ravel()}),
        ("zero K", {"K": np.zeros(9)}),
        ("huge x", {"x": np.array([h, h, h])}),
        ("huge u", {"u": np.array([h, -h, h])}),
        ("tiny u", {"u": np.array([t * t, 0.0, 0.0])}),
    ]


def _check(name, status, outs):
    assert status in (OK, OUTSIDE, SINGULAR, INVALID), (name, status)
    if status in (OK, OUTSIDE):
        assert all(np.all(np.isfinite(o)) for o in outs), (name, status, outs)
    else:
        assert all(np.all(o == SENTINEL) for o in outs), (name, status, outs)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_kernels_keep_the_invariants_on_extreme_inputs(c_kernels, base, precision):
    ck = c_kernels[precision]
    for label, change in _cases(precision):
        args = {**base, **change}
        for name, k in ck.kernels.items():
            if not set(change) & {a.name for a in k.inputs}:
                continue
            with np.errstate(over="ignore"):
                st, outs = ck.call(name, {a.name: args[a.name] for a in k.inputs}, sentinel=SENTINEL)
            _check(f"{name} ({label})", st, outs)


def test_python_kernels_keep_the_invariants_on_extreme_inputs(py_kernels, hp1_generated, base):
    for label, change in _cases("double"):
        args = {**base, **change}
        args["K"] = np.reshape(args["K"], (3, 3))
        for k in hp1_generated.kernels:
            if not set(change) & {a.name for a in k.inputs}:
                continue
            res = getattr(py_kernels, k.name)(*[args[a.name] for a in k.inputs], return_status=True)
            *outs, status = res
            if status in (OK, OUTSIDE):
                assert all(np.all(np.isfinite(o)) for o in outs), (k.name, label)
            else:
                assert status in (SINGULAR, INVALID) and all(np.all(np.isnan(o)) for o in outs), (k.name, label)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_found_by_fuzzing_overflow_is_invalid_input(c_kernels, py_kernels, base, precision):
    ck = c_kernels[precision]
    t = TINY[precision]
    assert ck.call("ta", {"p": [t, 0.0, t]}, sentinel=SENTINEL)[0] == INVALID
    # jinv's rows carry 1/rho once (the factored M rows, docs/derivation.md), so near the y axis
    # J^-1 grows like 1/rho and stays finite here: written with OUTSIDE_WORKSPACE, the same values
    # as the Python kernel in double (rounding relative to the size of the terms)
    st, (jinv,) = ck.call("jinv", {"p": [t, -1000.0, t]}, sentinel=SENTINEL)
    want, st_py = py_kernels.jinv(np.array([t, -1000.0, t]), return_status=True)
    assert st == OUTSIDE == st_py and np.all(np.isfinite(jinv)), (st, jinv)
    assert np.abs(want).max() > 1.0 / t  # the 1/rho growth, not a bounded value
    np.testing.assert_allclose(jinv, np.ravel(want), rtol=1e-5 if precision == "float" else 1e-12, atol=0)
    big = float(np.finfo(np.float32 if precision == "float" else np.float64).max) / 2  # f sums three of them
    assert ck.call("statics", {"p": base["p"], "tau": [big, big, big]}, sentinel=SENTINEL)[0] == INVALID
    for law in ("inverse", "transpose"):
        args = {**base, "K": np.full(9, big)}
        st, outs = ck.call(
            f"cldk_step_{law}", {a.name: args[a.name] for a in ck.kernels[f"cldk_step_{law}"].inputs}, sentinel=SENTINEL
        )
        assert st == INVALID and all(np.all(o == SENTINEL) for o in outs), law
