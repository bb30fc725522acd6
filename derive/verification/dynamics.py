"""The dynamics kernels against the second formulation (:class:`derive.dynamics.reference.
DynamicsReference`: d'Alembert on the bodies' positions, differentiated in mpmath) at random
states, in C (double, float), Python and the saved CasADi functions.

The error of each output is elementwise, err = max |kernel - reference| / scale, and must stay
below 2^7 u kappa as for every kernel (derive.verification.kernels), with:

* scale: the size of what is summed, not of the result: for the generalized forces the sum over the
  bodies of |J_v^T m (a - g)| + |J_w^T (I alpha + w x I w)| (the reference adds them up as it sums),
  taken through |J^T| for the leg forces, plus the friction's size; for the inertia matrix the
  sum of the bodies' |m J_v^T J_v| + |J_w^T I J_w| per entry; for s_ddot, |M^-1| times the
  size of the right-hand side (the applied Q's and the bias's sizes);
* kappa: cond_inf(J^-1) where the kernel solves with J^-1 (the efforts), cond_inf(J^-1) times the
  condition number of the inertia matrix scaled to a unit diagonal (the size of LDL^T's error for
  a symmetric positive definite matrix) for forward_dynamics, 1 for the inertia matrix.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import mpmath
import numpy as np

from .. import runtime
from ..backends import casadi as casadi_backend
from ..dynamics.reference import DIGITS, DynamicsReference
from ..kernels import BY_NAME, Kernel
from ..status import Status
from .inputs import kernel_inputs, random_inputs
from .kernels import ERROR_GROWTH, UNIT_ROUNDOFF, KernelResult

POINTS = 60


def _cond(A) -> mpmath.mpf:
    return mpmath.mnorm(A, "inf") * mpmath.mnorm(mpmath.inverse(A), "inf")


def expected(ref: DynamicsReference, name: str, args: dict):
    """(flat reference outputs, elementwise scales, kappa) of one call."""
    s = [float(c) for c in args["s"]]
    n = ref.n
    with mpmath.workdps(DIGITS):
        if name == "inertia_matrix":
            Mm = ref.inertia_matrix(s)
            return [Mm[i, j] for i in range(3 + n) for j in range(3 + n)], \
                [ref.last_magnitude[i, j] + mpmath.mpf(2) ** -600 for i in range(3 + n) for j in range(3 + n)], 1
        sd = [float(c) for c in args["s_dot"]] if "s_dot" in args else [0.0] * (3 + n)
        if name == "forward_dynamics":
            tau = [float(c) for c in args["tau"]]
            out = ref.forward_dynamics(s, sd, tau)
            h, jinv, qdot = ref.generalized(s, sd, [0.0] * (3 + n))
            hmag = list(ref.last_magnitude)
            fr = ref.friction(qdot)
            Ji_abs = mpmath.matrix([[abs(jinv[i, j]) for j in range(3)] for i in range(3)])
            applied = list(Ji_abs.T * mpmath.matrix([abs(t) + abs(f) for t, f in zip(tau[:3], fr[:3])])) + \
                [abs(t) + abs(f) for t, f in zip(tau[3:], fr[3:])]
            Mm = ref.inertia_matrix(s)
            Minv = mpmath.inverse(Mm)
            rhs = [a + b for a, b in zip(applied, hmag)]
            size = [sum(abs(Minv[i, j]) * rhs[j] for j in range(3 + n)) for i in range(3 + n)]
            scales = [1000 * size[i] for i in range(3)] + size[3:]
            d = [1 / mpmath.sqrt(Mm[i, i]) for i in range(3 + n)]
            scaled = mpmath.matrix([[Mm[i, j] * d[i] * d[j] for j in range(3 + n)] for i in range(3 + n)])
            return out, scales, _cond(scaled) * _cond(jinv)
        sdd = [float(c) for c in args["s_ddot"]] if "s_ddot" in args else [0.0] * (3 + n)
        friction = name == "inverse_dynamics"
        out = ref.inverse_dynamics(s, sd, sdd, friction=friction)
        Q, jinv, qdot = ref.generalized(s, sd, sdd)
        mag = list(ref.last_magnitude)
        J = mpmath.inverse(jinv)
        fr = ref.friction(qdot) if friction else [0] * (3 + n)
        scales = [sum(abs(J[j, i]) * mag[j] for j in range(3)) + abs(fr[i]) for i in range(3)] + \
            [mag[3 + j] + abs(fr[3 + j]) for j in range(n)]
        return out, scales, _cond(jinv)


def inside(geo, s) -> bool:
    return bool(geo.contains_p(np.asarray(s[:3]))) and all(
        a.limits[0] <= t <= a.limits[1] for a, t in zip(geo.wrist or (), s[3:]))


def results(out_dir: Path, geo, kernels: list[Kernel], n: int = POINTS, seed: int = 20261222,
            languages=("c", "python", "casadi"), precisions=("double", "float")):
    """One :class:`KernelResult` per dynamics kernel, language and precision."""
    kernels = [k for k in kernels if BY_NAME[k.name].dynamics]
    if not kernels:
        return
    ref = DynamicsReference(geo)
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
                    args = {key: np.asarray(cast(v), dtype=np.float64)
                            for key, v in kernel_inputs(k, inputs, i, None).items()}
                    status, got = _call(lang, runner, k, args)
                    key = (k.name, prec, i)
                    if key not in cache:
                        cache[key] = expected(ref, k.name, args)
                    out, scales, kappa = cache[key]
                    want = Status.OK if inside(geo, args["s"]) else Status.OUTSIDE_WORKSPACE
                    if status is not None and status != want:
                        mismatches += 1
                        continue
                    err = max(float(abs(g - o) / sc) for g, o, sc in zip(got, out, scales))
                    worst = max(worst, err / (u * float(kappa)))
                    worst_rel = max(worst_rel, err)
                yield KernelResult(k.name, lang, prec, n, worst, ERROR_GROWTH, mismatches, worst_rel)


def _call(lang, runner, k: Kernel, args: dict):
    if lang == "c":
        status, outs = runner.call(k.name, args)
        return status, np.ravel(outs[0])
    if lang == "casadi":
        return None, np.ravel(casadi_backend.call_flat(runner[k.name], args)[0])
    res = getattr(runner, k.name)(*[args[a.name] for a in k.inputs], return_status=True)
    return int(res[-1]), np.ravel(res[0])
