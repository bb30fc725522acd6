"""The Python side of the benchmark: batches of poses, and the paper's case study through C.

Batches (10^6 poses by default) compare our numpy kernel, our C kernel through ctypes over
whole arrays (one call per batch), CasADi's ``Function.map`` and SymPy's ``lambdify``, all on
the same inputs, interleaved pass by pass.  Conversions a caller must do (numpy to CasADi's DM
and back) are part of the time.
"""
from __future__ import annotations

import ctypes
import statistics
import time

import numpy as np

from . import pipeline_access as pa
from . import formulations, rivals


def batch_inputs(k: pa.Kernel, inputs: dict, n: int) -> dict:
    """The kernel's arguments as (n, size) float64 arrays (K as n x 3 x 3 for numpy)."""
    return {a.name: inputs[a.name][:n] for a in k.inputs}


def batch_methods(k: pa.Kernel, reference: pa.Kernel, py_module, lib, args: dict, trig_free=None):
    """{method: zero-argument callable returning a list of (n, size) outputs}.  ``reference`` is
    the kernel in the model's formulation, given to CasADi and lambdify; CasADi also gets ``k``
    and, with ``trig_free``, the trig-free q(p) by automatic differentiation."""
    n = next(iter(args.values())).shape[0]
    names = [a.name for a in k.inputs]
    py_fn = getattr(py_module, k.name)
    maps = {"CasADi Function.map": rivals.casadi_function(reference).map(n),
            "CasADi Function.map (our IR)": rivals.casadi_function(k).map(n)}
    if trig_free is not None:
        for v in formulations.variants(k.name, "casadi", trig_free.in_plane):
            label = f"CasADi Function.map (AD, R {v.form}" + (", p . R b_i = 0" if v.plane else "") \
                + (f", {v.inverse})" if v.inverse else ")")
            maps[label] = rivals.casadi_ad_function(trig_free, k, v.form, v.inverse, plane=v.plane).map(n)
    lam = rivals.lambdified(reference)
    columns = []
    for a in k.inputs:
        flat = np.ascontiguousarray(args[a.name]).reshape(n, -1)
        columns += [flat[:, j].copy() for j in range(flat.shape[1])]
    cas_args = [np.ascontiguousarray(np.asarray(args[a].reshape(n, -1)).T) for a in names]
    sizes = [a.size for a in k.outputs]

    def ours_numpy():
        res = py_fn(*[args[a] for a in names])
        res = res if isinstance(res, tuple) else (res,)
        return [np.reshape(r, (n, -1)) for r in res]

    def ours_c():
        return lib("ours", k.name, {a: args[a].reshape(n, -1) for a in names})[0]

    def casadi_map(cas):
        def call():
            res = cas(*cas_args)
            res = res if isinstance(res, (list, tuple)) else [res]
            return [np.asarray(r).T.reshape(n, -1) for r in res]
        return call

    def sympy_lambdify():
        flat = lam(*columns)
        out, i = [], 0
        for s in sizes:
            out.append(np.stack([np.broadcast_to(flat[i + j], (n,)) for j in range(s)], axis=-1))
            i += s
        return out

    return {"ours (numpy)": ours_numpy, "ours (C via ctypes)": ours_c,
            **{name: casadi_map(f) for name, f in maps.items()}, "SymPy lambdify": sympy_lambdify}


def time_batches(methods: dict, passes: int) -> dict:
    """Median CPU seconds of this thread per method over interleaved passes (preemption by other
    processes on a shared machine is not counted; numpy, CasADi's serial map and lambdify run in
    this thread), all passes, and each method's outputs."""
    times = {m: [] for m in methods}
    outputs = {}
    order = list(methods)
    for p in range(passes):
        for m in order[p % len(order):] + order[:p % len(order)]:
            t0 = time.thread_time()
            outputs[m] = methods[m]()
            times[m].append(time.thread_time() - t0)
    return {m: statistics.median(t) for m, t in times.items()}, times, outputs


# --- the case study of the paper (Section 6) ------------------------------------------------

def desired_legs(t):
    """q_d(t) and its derivative as printed, the cubic held at its t = 2 s value afterwards (mm, mm/s)."""
    c3 = np.array([152.0, 165.0, 41.0])
    c2 = np.array([-456.0, -495.0, -123.0])
    tt = np.minimum(t, 2.0)[:, None]
    q = c3 * tt**3 + c2 * tt**2 + 1500.0
    qd = np.where(t[:, None] <= 2.0, 3 * c3 * tt**2 + 2 * c2 * tt, 0.0)
    return q, qd


def case_study(lib_path, prefix: str, law: str, steps: int = 4001, dt: float = 1e-3):
    """Euler CLDK over ``steps`` samples, one ctypes call per step into ``<prefix>_cldk_step_<law>``.

    The whole run is timed as a caller pays for it: the trajectory, the history arrays and
    the loop.  Returns (CPU seconds of this thread, wall seconds, final |e| in mm, worst status)."""
    lib = ctypes.CDLL(str(lib_path))
    f = getattr(lib, f"{prefix}_cldk_step_{law}")
    f.restype = ctypes.c_int
    vp = ctypes.c_void_p
    f.argtypes = [vp, vp, vp, vp, ctypes.c_double, vp, vp, vp]
    t0, c0 = time.perf_counter(), time.thread_time()
    t = np.arange(steps) * dt
    qd, qd_dot = desired_legs(t)
    K = np.ascontiguousarray(500.0 * np.eye(3))
    P, V, E = np.empty((steps + 1, 3)), np.empty((steps, 3)), np.empty((steps, 3))
    P[0] = (0.0, 0.0, 1479.6)
    row = 3 * 8
    pP, pV, pE = P.ctypes.data, V.ctypes.data, E.ctypes.data
    pq, pqd, pK = qd.ctypes.data, qd_dot.ctypes.data, K.ctypes.data
    worst = 0
    for i in range(steps):
        o = row * i
        st = f(pP + o, pq + o, pqd + o, pK, dt, pP + o + row, pV + o, pE + o)
        if st > worst:
            worst = st
            if st > 1:
                break
    cpu, wall = time.thread_time() - c0, time.perf_counter() - t0
    return cpu, wall, float(np.linalg.norm(E[-1])), worst
