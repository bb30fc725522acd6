"""The start-up direct kinematics (``<name>_dk_newton`` in C, float and double, and its Python
twin) checked for `make check`: convergence from the default seed over a grid of the workspace
box, its statuses on bad and unreachable leg lengths, and the twin step for step."""

from __future__ import annotations

import ctypes
import tempfile
from pathlib import Path

import numpy as np

from .. import runtime
from ..conventions.status import DEFINED, Status
from ..geometry import Geometry, p_of_x
from ..kernels.dk_newton import MAX_ITER
from ..paper.check import Identity


def _float_residual(c, name: str, poses, q) -> float:
    """max |fl(q) - ik_p(p)| with the float library's own ik_p, as dk_newton measures it."""
    f = getattr(c.lib, f"{name}_ik_p")
    f.restype = ctypes.c_int
    f.argtypes = [ctypes.POINTER(ctypes.c_float)] * 2
    worst = 0.0
    for pi, qi in zip(poses, q):
        pa, out = np.ascontiguousarray(pi, dtype=np.float32), np.empty(3, dtype=np.float32)
        f(c._ptr(pa), c._ptr(out))
        worst = max(worst, float(np.max(np.abs(out - np.asarray(qi, dtype=np.float32)))))
    return worst


def unreachable_legs(geo: Geometry, q) -> list[float]:
    """Readings no pose reaches: d_1 - d_2 = R (b_1 - b_2) - (a_1 - a_2), so the lengths obey
    |l_1 - l_2| <= |a_1 - a_2| + |b_1 - b_2|; leg 2 is made longer than that allows."""
    a, b = np.array(geo.base_points), np.array(geo.platform_points)
    reach = float(np.linalg.norm(a[0] - a[1]) + np.linalg.norm(b[0] - b[1]))
    o = geo.leg_offsets
    return [float(q[0]), float(q[0]) + o[0] - o[1] + 2.0 * reach, float(q[2])]


def verify(out_dir, geo: Geometry, n: int = 21) -> list:
    """dk_newton in C (double, float) and Python on an n^3 grid over the workspace box, from the
    default seed, and its statuses on bad and unreachable q.  Returns Identity results."""
    py = runtime.load_python(out_dir, geo.name)
    span = lambda lo, hi: np.linspace(lo, hi, n)  # noqa: E731
    x = np.stack(
        np.meshgrid(span(*geo.r_range), span(*geo.alpha_range), span(*geo.beta_range), indexing="ij"), axis=-1
    ).reshape(-1, 3)
    p = p_of_x(x)
    q = py.ik_p(p)
    invalid, not_converged = Status.INVALID_INPUT, Status.NOT_CONVERGED
    good = [float(v) for v in py.ik_p(p_of_x(geo.centre_x))]
    o = geo.leg_offsets  # a reading q_i stands for the length q_i + o_i
    bad_q = {
        "NaN": ([good[0], float("nan"), good[2]], invalid),
        "a negative length": ([good[0], -good[1] - 2.0 * o[1], good[2]], invalid),
        "a zero length": ([-o[0], good[1], good[2]], invalid),
        "unreachable legs": (unreachable_legs(geo, good), not_converged),
    }
    out = []
    py_p, py_it, py_st = py.dk_newton(q, return_status=True)
    with tempfile.TemporaryDirectory(prefix="derive-dk-") as tmp:
        runs = {"python": (py_st, py_it, py_p, 1e-9)}
        for prec, tol in (("double", 1e-9), ("float", 1e-3)):
            c = runtime.load_c(Path(out_dir), geo.name, prec, cache=Path(tmp))
            res = [c.dk_newton(qi, None, MAX_ITER, tol) for qi in q]
            runs[f"c {prec}"] = (
                np.array([r[0] for r in res]),
                np.array([r[2] for r in res]),
                np.array([r[1] if r[1] is not None else [np.nan] * 3 for r in res]),
                tol,
            )
            runs[f"c {prec}"] += (c,)
        for lang, (st, it, got, tol, *c) in runs.items():
            conv = np.isin(st, DEFINED)
            if not conv.any():
                resid = float("inf")
            elif lang == "c float":
                # what the function guarantees: its own float residual |fl(q) - ik_p(p)| <= tol
                resid = _float_residual(c[0], geo.name, got[conv], q[conv])
            else:
                resid = float(np.max(np.abs(py.ik_p(got[conv]) - q[conv])))
            ok = bool(conv.all()) and resid <= tol
            out.append(
                Identity(
                    f"dk_newton ({lang}) converges from the default seed on the {n}^3 workspace grid",
                    ok,
                    f"{len(q)} poses, tol {tol:g} mm",
                    f"worst {int(it.max())} iterations, mean {float(it.mean()):.2f}, "
                    f"max |q - q(p)| {resid:.2g} mm, "
                    f"max |p - p_true| {float(np.nanmax(np.abs(got - p))):.2g} mm",
                )
            )
            statuses = {}
            for what, (qb, want) in bad_q.items():
                if lang == "python":
                    pb, _, sb = py.dk_newton(qb, return_status=True)
                    statuses[what] = (int(sb), want, bool(np.all(np.isnan(pb))))
                else:
                    sb, pb, _ = c[0].dk_newton(qb, None, MAX_ITER, tol)
                    statuses[what] = (sb, want, pb is None)
            out.append(
                Identity(
                    f"dk_newton ({lang}) fails with the right status",
                    all(s == w and untouched for s, w, untouched in statuses.values()),
                    "INVALID_INPUT / NOT_CONVERGED, no pose",
                    "; ".join(f"{k}: {s}" for k, (s, _w, _u) in statuses.items()),
                )
            )
        st, it, got, _tol, _c = runs["c double"]
        same = bool(np.array_equal(st, py_st) and np.array_equal(it, py_it) and np.nanmax(np.abs(got - py_p)) <= 1e-9)
        out.append(
            Identity(
                "dk_newton: the Python twin matches the C (double) step for step",
                same,
                "same statuses and iteration counts, poses within 1e-9 mm",
            )
        )
    return out
