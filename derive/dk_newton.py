"""Constants of the start-up direct kinematics (``<name>_dk_newton`` and its Python twin).

The C function and its twin are written in the templates (``templates/c/dk_newton.*.j2``,
``templates/python/dk_newton.py.j2``): an iteration does not fit the straight-line kernels.
They call the generated ``ik_p`` and ``jacobian`` kernels.  This module fixes what they need
from the geometry:

* the default seed, "the workspace centre": p(x_mid), with x_mid the middle of the r, alpha
  and beta ranges (for the paper's HP1: r = 1230 mm, alpha = beta = 0, so p = (0, 0, 1230));
* the longest step, half the r range, so that one step cannot cross the workspace
  (and jump to another solution branch) even when J is poorly conditioned;
* the bounds of the loops: Newton steps (default) and step halvings per step.
"""
from __future__ import annotations

import math

from .geometry import Geometry

HALVINGS = 30          # the step shrinks at most to 2^-30 of the Newton step
MAX_ITER = 50          # default bound; the measured worst case on a dense grid is in the README


def centre(geo: Geometry) -> tuple[float, float, float]:
    r = 0.5 * (geo.r_range[0] + geo.r_range[1])
    al = 0.5 * (geo.alpha_range[0] + geo.alpha_range[1])
    be = 0.5 * (geo.beta_range[0] + geo.beta_range[1])
    return (r * math.sin(al) * math.cos(be), r * math.sin(be), r * math.cos(al) * math.cos(be))


def max_step(geo: Geometry) -> float:
    return 0.5 * (geo.r_range[1] - geo.r_range[0])


def _lit(v: float) -> str:
    text = repr(float(v))
    return text if any(c in text for c in ".enN") else text + ".0"


def template_context(geo: Geometry, macro: str) -> dict:
    seed = centre(geo)
    return {
        "seed_text": ", ".join(_lit(v) for v in seed),
        "seed_c": ", ".join(f"{macro}_R({_lit(v)})" for v in seed),
        "max_step": _lit(max_step(geo)),
        "halvings": HALVINGS,
        "max_iter": MAX_ITER,
    }


# --- verification, for `make check` -------------------------------------------------------

def _float_residual(c, name: str, poses, q) -> float:
    """max |fl(q) - ik_p(p)| with the float library's own ik_p, as dk_newton measures it."""
    import ctypes

    import numpy as np

    f = getattr(c.lib, f"{name}_ik_p")
    f.restype = ctypes.c_int
    f.argtypes = [ctypes.POINTER(ctypes.c_float)] * 2
    worst = 0.0
    for pi, qi in zip(poses, q):
        pa, out = np.ascontiguousarray(pi, dtype=np.float32), np.empty(3, dtype=np.float32)
        f(c._ptr(pa), c._ptr(out))
        worst = max(worst, float(np.max(np.abs(out - np.asarray(qi, dtype=np.float32)))))
    return worst


def verify(out_dir, geo: Geometry, n: int = 21) -> list:
    """dk_newton in C (double, float) and Python on an n^3 grid over the workspace box, from the
    default seed, and its statuses on bad and unreachable q.  Returns check.Identity results."""
    import tempfile
    from pathlib import Path

    import numpy as np

    from . import cbackend
    from . import verify as kv
    from .check import Identity

    py = kv.import_python(Path(out_dir) / "python" / f"{geo.name}.py")
    span = lambda lo, hi: np.linspace(lo, hi, n)  # noqa: E731
    x = np.stack(np.meshgrid(span(*geo.r_range), span(*geo.alpha_range), span(*geo.beta_range), indexing="ij"),
                 axis=-1).reshape(-1, 3)
    p = py.p_of_x(x)
    q = py.ik_p(p)
    bad_q = {"NaN": ([1500.0, float("nan"), 1500.0], 3), "a negative length": ([1500.0, -1500.0, 1500.0], 3),
             "a zero length": ([0.0, 1500.0, 1500.0], 3), "unreachable q = 100 mm": ([100.0, 100.0, 100.0], 4)}
    out = []
    py_p, py_it, py_st = py.dk_newton(q, return_status=True)
    with tempfile.TemporaryDirectory(prefix="derive-dk-") as tmp:
        runs = {"python": (py_st, py_it, py_p, 1e-9)}
        for prec, tol in (("double", 1e-9), ("float", 1e-3)):
            c = cbackend.CBackend(Path(out_dir), geo.name, prec, cache=Path(tmp))
            res = [c.dk_newton(qi, None, MAX_ITER, tol) for qi in q]
            runs[f"c {prec}"] = (np.array([r[0] for r in res]), np.array([r[2] for r in res]),
                                 np.array([r[1] if r[1] is not None else [np.nan] * 3 for r in res]), tol)
            runs[f"c {prec}"] += (c,)
        for lang, (st, it, got, tol, *c) in runs.items():
            conv = (st == 0) | (st == 1)
            if not conv.any():
                resid = float("inf")
            elif lang == "c float":
                # what the function guarantees: its own float residual |fl(q) - ik_p(p)| <= tol
                resid = _float_residual(c[0], geo.name, got[conv], q[conv])
            else:
                resid = float(np.max(np.abs(py.ik_p(got[conv]) - q[conv])))
            ok = bool(conv.all()) and resid <= tol
            out.append(Identity(f"dk_newton ({lang}) converges from the default seed on the {n}^3 workspace grid",
                                ok, f"{len(q)} poses, tol {tol:g} mm",
                                f"worst {int(it.max())} iterations, mean {float(it.mean()):.2f}, "
                                f"max |q - q(p)| {resid:.2g} mm, max |p - p_true| {float(np.nanmax(np.abs(got - p))):.2g} mm"))
            statuses = {}
            for what, (qb, want) in bad_q.items():
                if lang == "python":
                    pb, _, sb = py.dk_newton(qb, return_status=True)
                    statuses[what] = (int(sb), want, bool(np.all(np.isnan(pb))))
                else:
                    sb, pb, _ = c[0].dk_newton(qb, None, MAX_ITER, tol)
                    statuses[what] = (sb, want, pb is None)
            out.append(Identity(f"dk_newton ({lang}) fails with the right status", all(
                s == w and untouched for s, w, untouched in statuses.values()), "INVALID_INPUT / NOT_CONVERGED, no pose",
                "; ".join(f"{k}: {s}" for k, (s, _w, _u) in statuses.items())))
        st, it, got, _tol, _c = runs["c double"]
        same = bool(np.array_equal(st, py_st) and np.array_equal(it, py_it)
                    and np.nanmax(np.abs(got - py_p)) <= 1e-9)
        out.append(Identity("dk_newton: the Python twin matches the C (double) step for step", same,
                            "same statuses and iteration counts, poses within 1e-9 mm"))
    return out
