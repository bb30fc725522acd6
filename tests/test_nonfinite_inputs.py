"""Every C kernel refuses NaN and infinities in any input scalar with INVALID_INPUT and leaves its
outputs untouched (the finiteness tests are printed as one sum of x - x; this pins them down)."""

import numpy as np
import pytest

from derive import verification
from derive.conventions.status import Status

BAD = (float("nan"), float("inf"), -float("inf"))
INVALID = Status.INVALID_INPUT
SENTINEL = 12345.0


@pytest.mark.parametrize("precision", ("double", "float"))
def test_non_finite_input_is_invalid(precision, hp1, hp1_generated, c_kernels, py_kernels):
    lib = c_kernels[precision]
    inputs = verification.random_inputs(hp1, 3, seed=11, spill=0.0)
    ik_q = py_kernels.ik_p(inputs["p"])
    for k in hp1_generated.kernels:
        good = verification.kernel_inputs(k, inputs, 0, ik_q)
        status, _ = lib.call(k.name, good)
        assert status in (0, 1), f"{k.name} refused a workspace point"
        for a in k.inputs:
            for j in range(a.size):
                for bad in BAD:
                    args = {n: np.array(v, dtype=np.float64, copy=True) for n, v in good.items()}
                    flat = args[a.name].reshape(-1)
                    flat[j] = bad
                    args[a.name] = flat.reshape(np.shape(good[a.name]))
                    status, outs = lib.call(k.name, args, sentinel=SENTINEL)
                    where = f"{k.name}({a.name}[{j}] = {bad}) in {precision}"
                    assert status == INVALID, f"{where}: status {status}"
                    assert all(np.all(o == SENTINEL) for o in outs), f"{where}: outputs written"
