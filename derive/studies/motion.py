"""The motions that drive sizing runs through the inverse dynamics: the state s(t) = (p, theta) with
its rates and accelerations (mm, rad, s), from one of three sources.

* **The case study** (no file): the paper's joint-space cubics q_d(t) (on the paper's robot the
  printed ones, else the mapped case study of :func:`derive.simulate.mapped_case_study`), sampled at
  1 ms to 4 s, the wrist (if any) held at the middle of each axis' limits.  Rates and accelerations
  are exact: p(t) = dk(q(t)) by the generated ``dk_newton`` (to its 1e-9 mm), p_dot = J q_dot, and
  from q_ddot = J^-1 p_ddot + H(p)[p_dot, p_dot] (H the Hessian of the generated ``ik_p``, taken by
  CasADi's algorithmic differentiation of the exported ``casadi/NAME_ik_p.casadi``),
  p_ddot = J (q_ddot - H[p_dot, p_dot]).  The printed case study's hold after t = 2 s differs from
  where its cubics end (a jump of q_d); the motion's warnings say so, and the efforts there carry
  no impulse.
* **A trajectory CSV** (``t,x,y,z`` then ``theta1..thetan``; s, mm, rad), and
* **a tool path** (the ``simulate --tool-path`` format, each row solved by the generated
  ``tool_ik`` through :func:`derive.toolpath.replay`, p from the legs by ``dk_newton``):
  sampled data, differentiated by :func:`smoothed_derivatives`, a local cubic least-squares fit
  (Savitzky-Golay, generalised to uneven sampling) over a window of W samples.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..conventions.errors import UsageError
from ..conventions.status import DEFINED, Status
from ..conventions.status import name as status_name

DEGREE = 3  # the smoothing fit's polynomial degree
DEFAULT_WINDOW = 7  # samples in each fit


class Impossible(RuntimeError):
    """A set-point the kinematics or the kernels refuse (the command exits 1 with this line)."""


@dataclass
class Motion:
    t: np.ndarray  # (K,) s
    s: np.ndarray  # (K, DOF) mm, rad
    s_dot: np.ndarray  # (K, DOF) mm/s, rad/s
    s_ddot: np.ndarray  # (K, DOF) mm/s^2, rad/s^2
    source: str
    method: str  # how the rates and accelerations were found
    warnings: list = field(default_factory=list)


def progress(text: str) -> None:
    """A stage of a slow run on stderr, when it is a terminal."""
    if sys.stderr.isatty():
        sys.stderr.write(f"dynamics: {text}\n")
        sys.stderr.flush()


# --- smoothing differences ----------------------------------------------------------------------


def smoothed_derivatives(t: np.ndarray, y: np.ndarray, window: int = DEFAULT_WINDOW):
    """(y_dot, y_ddot) at every sample: the first and second derivatives at t_k of the cubic fitted
    by least squares to the W = ``window`` samples centred on k (the first or last W at the ends).
    Exact for a cubic; on even spacing h the interior error is ``error_constants(W)`` times
    h^4 y^(5) (rate) and h^2 y^(4) (acceleration), to leading order, and at the ends within
    ``end_error_constants(W)`` times h^3 |y^(4)| and h^2 |y^(4)|."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    K, m = len(t), window // 2
    lo = np.clip(np.arange(K) - m, 0, K - window)
    idx = lo[:, None] + np.arange(window)  # (K, W)
    h = float(np.median(np.diff(t)))
    tau = (t[idx] - t[:, None]) / h  # scaled for conditioning
    V = tau[..., None] ** np.arange(DEGREE + 1)  # (K, W, 4)
    with np.errstate(all="ignore"):  # data too large or too fine to differentiate: inf, which the kernels refuse
        coef = np.linalg.pinv(V) @ y[idx]  # (K, 4, D)
        return coef[:, 1] / h, 2.0 * coef[:, 2] / h**2


def error_constants(window: int = DEFAULT_WINDOW) -> tuple[float, float]:
    """(c1, c2): on even spacing h, away from the ends, the rate's error is c1 h^4 y^(5) and the
    acceleration's c2 h^2 y^(4), to leading order (the fit applied to t^5 / 120 and t^4 / 24)."""
    t = np.arange(-(window // 2) - 3, window // 2 + 4, dtype=np.float64)
    d1, _ = smoothed_derivatives(t, (t**5 / 120.0)[:, None], window)
    _, d2 = smoothed_derivatives(t, (t**4 / 24.0)[:, None], window)
    centre = len(t) // 2
    return float(d1[centre, 0]), float(d2[centre, 0])


def end_error_constants(window: int = DEFAULT_WINDOW) -> tuple[float, float]:
    """(e1, e2): on even spacing h, at the first and last window // 2 samples (whose window is
    off-centre) the rate's error is at most e1 h^3 |y''''| and the acceleration's e2 h^2 |y''''|, to
    leading order (the fit applied to t^4 / 24)."""
    t = np.arange(2 * window, dtype=np.float64)
    d1, d2 = smoothed_derivatives(t, (t**4 / 24.0)[:, None], window)
    ends = slice(0, window // 2)
    return (
        float(np.max(np.abs(d1[ends, 0] - t[ends] ** 3 / 6.0))),
        float(np.max(np.abs(d2[ends, 0] - t[ends] ** 2 / 2.0))),
    )


def sampled(t: np.ndarray, s: np.ndarray, source: str, window: int, unwrap_from: int = 3) -> Motion:
    """A sampled motion, differentiated by :func:`smoothed_derivatives` (wrist angles unwrapped
    first, so that a turn through +-180 deg is not a jump)."""
    if window < 5 or window % 2 == 0:
        raise UsageError(f"--window: an odd number of samples >= 5, got {window}")
    if len(t) < window:
        raise UsageError(f"{source}: {len(t)} samples, fewer than the smoothing fit needs (--window {window})")
    smooth = np.array(s, dtype=np.float64)
    if s.shape[1] > unwrap_from:
        smooth[:, unwrap_from:] = np.unwrap(smooth[:, unwrap_from:], axis=0)
    s_dot, s_ddot = smoothed_derivatives(t, smooth, window)
    return Motion(
        t,
        s,
        s_dot,
        s_ddot,
        source,
        f"local cubic least-squares fit over {window} samples (Savitzky-Golay, uneven t allowed)",
    )


# --- a trajectory CSV ------------------------------------------------------------------------------


def trajectory_columns(n: int) -> list[str]:
    return ["t", "x", "y", "z"] + [f"theta{j + 1}" for j in range(n)]


def read_trajectory(path: Path, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(t, s) of a trajectory CSV: header exactly t,x,y,z[,theta1..thetan] (s, mm, rad), one row of
    finite numbers per sample, t strictly increasing; UsageError naming the line otherwise."""
    where = f"--trajectory {path}"
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{where}: cannot read it ({getattr(exc, 'strerror', None) or exc})") from None
    cols = trajectory_columns(n)
    if not lines or [c.strip() for c in lines[0].split(",")] != cols:
        got = lines[0].strip() if lines else "an empty file"
        raise UsageError(
            f"{where} line 1: the header must be {','.join(cols)} (this geometry has {n} wrist axes); got {got!r}"
        )
    rows, last = [], -math.inf
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            vals = [float(c) for c in line.split(",")]
        except ValueError:
            raise UsageError(f"{where} line {number}: not a list of numbers: {line.strip()!r}") from None
        if len(vals) != len(cols) or not all(math.isfinite(v) for v in vals):
            raise UsageError(f"{where} line {number}: needs {len(cols)} finite numbers ({','.join(cols)})")
        if not vals[0] > last:
            raise UsageError(f"{where} line {number}: t = {vals[0]:g} s does not increase (the row before: {last:g} s)")
        last = vals[0]
        rows.append(vals)
    if len(rows) < 2:
        raise UsageError(f"{where}: needs at least two samples")
    data = np.array(rows)
    return data[:, 0], data[:, 1:]


# --- a tool path -------------------------------------------------------------------------------


def legs_to_platform(module, q: np.ndarray, seed: np.ndarray | None = None) -> np.ndarray:
    """p at each row of leg values q by the generated dk_newton (seeded by ``seed`` or its default);
    Impossible on the first row it cannot solve."""
    p, _, status = module.dk_newton(q, seed, return_status=True)
    bad = np.flatnonzero(~np.isin(status, DEFINED))
    if bad.size:
        k = int(bad[0])
        raise Impossible(
            f"dk_newton finds no platform pose for the legs {_vec(q[k])} mm at sample {k + 1}: "
            f"status {status_name(int(status[k]))}"
        )
    return p


def tool_path(out: Path, geo, module, path: Path, window: int) -> Motion:
    """The tool path's rows through tool_ik (derive.toolpath's reader and replay), then p by
    dk_newton, differentiated as sampled data."""
    from . import toolpath

    if geo.wrist is None:
        raise UsageError(f"--tool-path: the geometry '{geo.name}' has no [wrist] (tool_ik of a five-axis path)")
    targets = toolpath.load(path)
    progress(f"tool_ik on {len(targets.t)} rows")
    run = toolpath.replay(targets, toolpath.solver(out, geo, "python"), geo, "python")
    refused = np.flatnonzero(~np.isin(run.status, DEFINED) & (run.status != Status.SINGULAR))
    if refused.size:
        k = int(refused[0])
        raise Impossible(
            f"--tool-path {path}: row {k + 2} (t = {targets.t[k]:g} s): tool_ik gives no joints "
            f"(status {status_name(int(run.status[k]))}; {refused.size} such rows)"
        )
    s = np.concatenate([legs_to_platform(module, run.joints[:, :3]), run.joints[:, 3:]], axis=-1)
    motion = sampled(targets.t, s, str(path), window)
    singular = np.flatnonzero(run.status == Status.SINGULAR)
    if singular.size:
        motion.warnings.append(
            f"{singular.size} rows at a wrist singularity (first row {int(singular[0]) + 2}): "
            "the wrist's rates and efforts there follow the branch tool_ik chose"
        )
    return motion


# --- the case study ---------------------------------------------------------------------------


def wrist_rest(geo) -> np.ndarray:
    """The wrist angles the case study holds: the middle of each axis' limits (rad)."""
    return np.array([0.5 * (a.limits[0] + a.limits[1]) for a in (geo.wrist or ())])


def ik_hessian(out: Path, name: str):
    """(p, v) -> H(p)[v, v] of the exported CasADi ik_p (mm -> mm), by algorithmic differentiation."""
    import casadi as ca

    f = ca.Function.load(str(Path(out) / "casadi" / f"{name}_ik_p.casadi"))
    p, v = ca.SX.sym("p", 3), ca.SX.sym("v", 3)
    q = f(p)
    q = q[0] if isinstance(q, (list, tuple)) else q
    second = ca.Function("ik_p_hessian", [p, v], [ca.jtimes(ca.jtimes(q, p, v), p, v)])
    return lambda P, Vel: np.array(second.map(len(P))(P.T, Vel.T)).T


def case_study(out: Path, geo, module) -> Motion:
    """The paper's case study (printed on the paper's robot, else mapped), exact rates and
    accelerations through the kinematics (see the module's docstring)."""
    from ..paper import equations as paper
    from . import simulate as sim

    t = sim.sample_times(sim.CASE_DT, sim.CASE_T_END)
    if paper.is_paper_geometry(geo):
        traj, seed = sim.case_study(t), sim.CASE_P0
    else:
        traj, seed, _ = sim.mapped_case_study(module, geo, t)
    progress(f"dk_newton on {len(t)} samples of the case study")
    p = legs_to_platform(module, traj.qd, seed)
    J, status = module.jacobian(p, return_status=True)
    if np.any(status == Status.SINGULAR):
        raise Impossible("the case study passes a singular pose of J^-1")
    p_dot = np.einsum("kij,kj->ki", J, traj.qd_dot)
    progress("the Hessian of ik_p by CasADi")
    curvature = ik_hessian(out, geo.name)(p, p_dot)
    p_ddot = np.einsum("kij,kj->ki", J, traj.qd_ddot - curvature)
    n = len(geo.wrist or ())
    hold = np.broadcast_to(wrist_rest(geo), (len(t), n))
    zero = np.zeros((len(t), n))
    source = traj.source + (
        f", the wrist held at {_vec(np.degrees(wrist_rest(geo)))} deg (its limits' middle)" if n else ""
    )
    motion = Motion(
        t,
        np.concatenate([p, hold], -1),
        np.concatenate([p_dot, zero], -1),
        np.concatenate([p_ddot, zero], -1),
        source,
        "exact: the cubics' derivatives through the kinematics (p_dot = J q_dot, p_ddot = "
        "J (q_ddot - H_ik[p_dot, p_dot]), H_ik by CasADi AD)",
    )
    for k, dq in sim.jumps(traj):
        motion.warnings.append(
            f"q_d jumps by {_vec(dq)} mm between t = {t[k]:.6g} s and {t[k + 1]:.6g} s: an "
            "impulse that the efforts do not include"
        )
    return motion


def _vec(v, digits: int = 6) -> str:
    return "[" + ", ".join(f"{c:.{digits}g}" for c in v) + "]"
