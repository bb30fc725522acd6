"""The test points of the verification: random poses over the workspace box and the arguments
of every kernel there, drawn per argument name (so a new kernel needs nothing here unless it has
an argument of a new kind)."""
from __future__ import annotations

import numpy as np

from ..geometry import p_of_x
from ..kernels import Kernel


def random_inputs(geo, n: int, seed: int = 20261213, spill: float = 0.05) -> dict:
    """Random poses over the workspace box widened by ``spill`` on each side (so that
    OUTSIDE_WORKSPACE is exercised), with matching CLDK and statics inputs."""
    rng = np.random.default_rng(seed)

    def span(lo, hi):
        w = (hi - lo) * spill
        return rng.uniform(lo - w, hi + w, n)

    r = span(*geo.r_range)
    al = np.clip(span(*geo.alpha_range), -1.5, 1.5)
    be = np.clip(span(*geo.beta_range), -1.5, 1.5)
    x = np.stack([r, al, be], axis=-1)
    p = p_of_x(x)
    A = rng.normal(size=(n, 3, 3)) * 0.2
    K = 500.0 * (np.eye(3) + A @ np.swapaxes(A, 1, 2))      # symmetric positive definite, 1/s
    return {
        "x": x, "p": p,
        "tau": rng.uniform(-1000.0, 1000.0, (n, 3)),          # N
        "qd_offset": rng.uniform(-20.0, 20.0, (n, 3)),        # mm, added to q(p)
        "qd_dot": rng.uniform(-200.0, 200.0, (n, 3)),         # mm/s
        "K": K, "dt": np.full(n, 1e-3),
        # directions of random length 1e-3 .. 1e3 (the ratios normalise u themselves)
        "u": rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3, 3, (n, 1)),
    }


# arguments drawn relative to the pose's leg lengths rather than on their own
DERIVED = {"qd": lambda inputs, i, ik_q: ik_q[i] + inputs["qd_offset"][i]}


def kernel_inputs(k: Kernel, inputs: dict, i: int, ik_q) -> dict:
    """The arguments of kernel ``k`` at test point ``i``, flat as the C API takes them."""
    out = {}
    for a in k.inputs:
        v = DERIVED[a.name](inputs, i, ik_q) if a.name in DERIVED else inputs[a.name][i]
        out[a.name] = np.reshape(v, a.size) if a.shape else v
    return out
