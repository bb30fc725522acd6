"""A rigid tool's point solve (``<name>_p_of_tool_point`` in C, float and double, and its Python
twin) checked for `make check`: at random platform positions inside the workspace box and tool
lengths, the point P = T(p) + L a(p) is solved back; the p found must meet P in mpmath (the
machine's tool_pose at 40 digits) to the solve's tolerance, and the C double must take the twin's
steps with its status."""

from __future__ import annotations

import ctypes
import tempfile
from pathlib import Path

import mpmath
import numpy as np

from .. import runtime
from ..conventions.status import DEFINED
from ..geometry import Geometry, p_of_x
from ..kernels import tool_point
from ..machine import Machine, MachineReference
from ..paper.check import Identity
from .kernels import ERROR_GROWTH, UNIT_ROUNDOFF

LENGTH_SPAN = 0.05  # tool lengths drawn within -+ this times the largest r (mm)


def targets(geo: Geometry, n: int, seed: int = 2028):
    """(p inside the box, tool lengths L, the points P = T(p) + L a(p) by the twin's tool_pose)."""
    rng = np.random.default_rng(seed)
    x = np.stack([rng.uniform(*geo.r_range, n), rng.uniform(*geo.alpha_range, n), rng.uniform(*geo.beta_range, n)], -1)
    return p_of_x(x), rng.uniform(-LENGTH_SPAN, LENGTH_SPAN, n) * geo.r_range[1]


def _c_solver(lib_path: Path, name: str, precision: str):
    real = ctypes.c_float if precision == "float" else ctypes.c_double
    dtype = np.float32 if precision == "float" else np.float64
    f = getattr(ctypes.CDLL(str(lib_path)), f"{name}_p_of_tool_point")
    f.restype = ctypes.c_int
    f.argtypes = [ctypes.POINTER(real), real, ctypes.POINTER(real), ctypes.POINTER(ctypes.c_int)]

    def solve(P, L):
        a, out, it = np.ascontiguousarray(P, dtype=dtype), np.zeros(3, dtype=dtype), ctypes.c_int(-1)
        st = f(
            a.ctypes.data_as(ctypes.POINTER(real)), real(L), out.ctypes.data_as(ctypes.POINTER(real)), ctypes.byref(it)
        )
        return out.astype(np.float64), it.value, st

    return solve


def _residual(mref: MachineReference, p, L, P) -> float:
    """max |P - T(p) - L a(p)| in mpmath, at the p a solver returned."""
    T = mref.tool_pose([float(v) for v in p])
    with mpmath.workdps(40):
        return float(max(abs(mpmath.mpf(float(P[k])) - T[k] - mpmath.mpf(float(L)) * T[5 + 3 * k]) for k in range(3)))


def verify(out_dir: Path, geo: Geometry, n: int = 100) -> list[Identity]:
    if not tool_point.applies(geo):
        return []
    name = geo.name
    py = runtime.load_python(out_dir, name)
    p0, L = targets(geo, n)
    T = py.tool_pose(p0)
    P = T[:, :3] + L[:, None] * T[:, [5, 8, 11]]
    p_py, steps_py, st_py = py.p_of_tool_point(P, L, return_status=True)
    mref = MachineReference(Machine(geo))
    scale = float(np.max(np.abs(P))) + float(np.max(np.abs(L)))
    results = []
    with tempfile.TemporaryDirectory(prefix="derive-tool-point-") as tmp:
        for lang, prec in (("python", "double"), ("c", "double"), ("c", "float")):
            if lang == "python":
                got = [(p_py[i], int(steps_py[i]), int(st_py[i])) for i in range(n)]
            else:
                lib = runtime.compile_library(Path(out_dir) / "c" / f"{name}.c", prec, Path(tmp))
                solve = _c_solver(lib, name, prec)
                got = [solve(P[i], L[i]) for i in range(n)]
            # the solve stops at max |dP| <= TOL in its own arithmetic, which rounds the point by 2^7 u |P|
            bound = float(tool_point.TOL[prec]) + ERROR_GROWTH * UNIT_ROUNDOFF[prec] * scale
            undefined = sum(1 for _, _, st in got if st not in DEFINED)
            worst = max(
                (_residual(mref, g, L[i], P[i]) for i, (g, _, st) in enumerate(got) if st in DEFINED),
                default=float("inf"),
            )
            ok = undefined == 0 and worst <= bound
            detail = (
                f"{n} points, L within -+{LENGTH_SPAN * geo.r_range[1]:g} mm: max residual {worst:.3g} mm "
                f"(bound {bound:.3g}), most steps {max(s for _, s, _ in got)}, {undefined} without a pose"
            )
            if lang == "c" and prec == "double":
                same = all(s == int(steps_py[i]) and st == int(st_py[i]) for i, (_, s, st) in enumerate(got))
                ok = ok and same
                detail += "; steps and statuses as the Python twin's" if same else "; steps differ from the twin's"
            results.append(
                Identity(
                    f"p_of_tool_point solves P = T(p) + L a(p) ({lang} {prec})",
                    ok,
                    "mpmath tool_pose at the p returned",
                    detail,
                )
            )
    return results
