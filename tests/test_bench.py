"""The benchmark's rivals compute what our kernels compute, and its op counter reads objects right."""
import platform
import subprocess

import numpy as np
import pytest

from derive import kernels
from derive.bench import objcount, rivals
from derive.bench.run import make_inputs, max_difference

FUNCTIONS = ("ik_p", "jinv", "cldk_step_inverse", "cldk_step_transpose")


@pytest.fixture(scope="module")
def inputs(hp1, py_kernels):
    return make_inputs(hp1, py_kernels, 20, seed=7)


@pytest.fixture(scope="module")
def reference_kernels(hp1_generated):
    """The model's formulation, which the benchmark gives to CasADi and SymPy."""
    return kernels.build(hp1_generated.derivation, structured=False)


@pytest.mark.parametrize("structured", (True, False), ids=("our-ir", "model"))
@pytest.mark.parametrize("fn", FUNCTIONS)
def test_rivals_agree_with_our_kernel(fn, structured, hp1_generated, reference_kernels, py_kernels, inputs):
    k = next(k for k in (hp1_generated.kernels if structured else reference_kernels) if k.name == fn)
    n = 20
    ours = getattr(py_kernels, fn)(*[inputs[a.name] for a in k.inputs])
    ours = [np.reshape(o, (n, -1)) for o in (ours if isinstance(ours, tuple) else (ours,))]
    flat = {a.name: np.reshape(inputs[a.name], (n, -1)) for a in k.inputs}
    cas = rivals.casadi_function(k)
    got = [[] for _ in k.outputs]
    for i in range(n):
        res = cas(*[flat[a.name][i] for a in k.inputs])
        for j, r in enumerate(res if isinstance(res, (list, tuple)) else [res]):
            got[j].append(np.ravel(np.array(r)))
    # the outputs of the CLDK steps include q_d - q and J (q_d_dot + K e): cancellation costs digits,
    # so the bound is relative to each output's size with room for kappa(J^-1) ~ 1e3
    assert max_difference(ours, [np.array(g) for g in got]) < 1e-11
    lam = rivals.lambdified(k)
    cols = [flat[a.name][:, j] for a in k.inputs for j in range(flat[a.name].shape[1])]
    vals, out, i = lam(*cols), [], 0
    for a in k.outputs:
        out.append(np.stack([np.broadcast_to(vals[i + j], (n,)) for j in range(a.size)], axis=-1))
        i += a.size
    assert max_difference(ours, out) < 1e-11


@pytest.mark.skipif(platform.machine() != "x86_64", reason="the counter reads x86-64 SSE/AVX mnemonics")
def test_object_counter(tmp_path):
    c = tmp_path / "t.c"
    c.write_text("#include <math.h>\ndouble f(double x, double y) { return sqrt(x) / y + x * y - 1.0; }\n")
    obj = tmp_path / "t.o"
    subprocess.run(["gcc", "-O2", "-c", str(c), "-o", str(obj)], check=True)
    got = objcount.count(obj, "f")
    assert (got["div"], got["sqrt"], got["mul"], got["add"]) == (1, 1, 1, 2)
    assert got["libm"] == 1 and got["call:sqrt"] == 1          # sqrt's errno fallback stays at -O2


def test_sympy_rival_is_plain_c(hp1_generated, tmp_path):
    k = next(k for k in hp1_generated.kernels if k.name == "jinv")
    c = tmp_path / "s.c"
    c.write_text("#include <math.h>\n" + rivals.sympy_rival(k).source)
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-O2", "-c", str(c), "-o", str(tmp_path / "s.o")],
                   check=True)
