"""The dynamics kernels against the second formulation (:class:`derive.dynamics.reference.
DynamicsReference`: d'Alembert on the bodies' positions, differentiated in mpmath) at random
states, in C (double, float), Python and the saved CasADi functions.

The error of each output is elementwise, err = max |kernel - reference| / scale, and must stay
below 2^7 u kappa as for every kernel (derive.verification.kernels), with:

* scale: the size of what is summed, not of the result: for the generalized forces the sum over
  the bodies of |J_v^T m (a - g)| + |J_w^T (I alpha + w x I w)| (the reference adds them up as it
  sums), taken through |J^T| for the leg forces, plus the friction's size; for s_ddot, |M^-1|
  times the size of the right-hand side (the applied Q's and the bias's sizes); both normwise
  over the legs and over the wrist; for the inertia matrix the sum of the bodies'
  |m J_v^T J_v| + |J_w^T I J_w| per entry plus sqrt of the diagonal ones' product;
* kappa: cond_inf(J^-1) where the kernel solves with J^-1 (the efforts), cond_inf(J^-1) times the
  condition number of the inertia matrix scaled to a unit diagonal (the size of LDL^T's error for
  a symmetric positive definite matrix) for forward_dynamics, 1 for the inertia matrix.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from .. import runtime
from ..autodiff import sx as casadi_sx
from ..backends import casadi as casadi_backend
from ..kernels import BY_NAME, Kernel
from .dynamics_reference import expected, reference, state, status
from .inputs import kernel_inputs, random_inputs
from .kernels import ERROR_GROWTH, UNIT_ROUNDOFF, KernelResult

POINTS = 60


def results(
    out_dir: Path,
    geo,
    kernels: list[Kernel],
    n: int = POINTS,
    seed: int = 20261222,
    languages=("c", "python", "casadi"),
    precisions=("double", "float"),
):
    """One :class:`KernelResult` per dynamics kernel, language and precision."""
    kernels = [k for k in kernels if BY_NAME[k.name].dynamics]
    if not kernels:
        return
    ref = reference(geo)
    inputs = random_inputs(geo, n, seed, spill=0.02)
    name = geo.name
    with tempfile.TemporaryDirectory(prefix="derive-dynamics-") as tmp:
        runners = []
        if "c" in languages:
            for prec in precisions:
                lib = runtime.compile_library(Path(out_dir) / "c" / f"{name}.c", prec, Path(tmp))
                runners.append(("c", prec, runtime.CLibrary(lib, name, kernels, prec)))
        if "python" in languages:
            runners.append(("python", "double", runtime.load_python(out_dir, name)))
        if "casadi" in languages:
            runners.append(("casadi", "double", casadi_backend.load_saved(out_dir, name, geo)))
        cache = {}
        for lang, prec, runner in runners:
            u = UNIT_ROUNDOFF[prec]
            cast = np.float32 if prec == "float" else np.float64
            for k in kernels:
                if lang == "casadi" and k.name not in runner:
                    continue
                worst = worst_rel = 0.0
                mismatches = 0
                for i in range(n):
                    args = {
                        key: np.asarray(cast(v), dtype=np.float64)
                        for key, v in kernel_inputs(k, inputs, i, None).items()
                    }
                    got_status, got = _call(lang, runner, k, args)
                    key = (k.name, prec, i)
                    if key not in cache:
                        cache[key] = expected(ref, k.name, args)
                    out, scales, kappa = cache[key]
                    want, strict = status(geo, state(args), u)
                    if got_status is not None and strict and got_status != want:
                        mismatches += 1
                        continue
                    err = max(float(abs(g - o) / sc) for g, o, sc in zip(got, out, scales))
                    worst = max(worst, err / (u * float(kappa)))
                    worst_rel = max(worst_rel, err)
                yield KernelResult(k.name, lang, prec, n, worst, ERROR_GROWTH, mismatches, worst_rel)


def _call(lang, runner, k: Kernel, args: dict):
    if lang == "c":
        status, outs = runner.call(k.name, args)
        return status, np.concatenate([np.ravel(o) for o in outs])
    if lang == "casadi":
        return None, np.concatenate([np.ravel(o) for o in casadi_sx.call_flat(runner[k.name], args)])
    res = getattr(runner, k.name)(*[args[a.name] for a in k.inputs], return_status=True)
    return int(res[-1]), np.concatenate([np.ravel(o) for o in res[:-1]])
