"""What the LinuxCNC configuration needs of a geometry: its joints, axes and home pose, with the
limits computed from the generated Python kernels (:func:`configuration`, the 3-axis machine; the whole
machine's are in :mod:`.whole`, which builds on the box search here)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..conventions.errors import UsageError
from ..conventions.status import Status
from ..kernels import dk_newton

JOINT_MARGIN_MM = 1.0  # joint soft limits: the leg lengths' extremes over the workspace box, +- this
AXIS_MARGIN_MM = 1.0  # axis limits: the largest box found, shrunk by this on every side, then
AXIS_ROUND_MM = 1.0  # rounded inward to whole multiples of this
AXIS_CHECK_MM = 0.5  # the final box grown by this must still lie inside the workspace
HOME_CLEARANCE_MM = 10.0  # the home pose lies at least this far inside every face of the axis box
# near the parallel part's singularity: 1/cond(J) (the generated manipulability) below this
PARALLEL_NEAR = 1e-3
# the home pose's 1/cond(J) is at least this, 50 times PARALLEL_NEAR (the HP1's workspace centre: 0.199)
HOME_PARALLEL_MIN = 0.05

# Simulation values (mm, s), not the HP1's: set the real machine's in the INI file.
SIM_VELOCITY = 1500.0
SIM_ACCELERATION = 20000.0
SIM_SERVO_PERIOD_NS = 1000000

# grids over the (r, alpha, beta) box, bounds included
EXTREME_GRID = (41, 81, 81)
BOX_GRID_Z = 12
BOX_GRID_ASPECT = 9
BOX_BISECTIONS = 40


@dataclass(frozen=True)
class Joint:
    number: int
    name: str  # what it is, for comments: "leg 1 length q1"
    kind: str  # LinuxCNC TYPE: LINEAR (mm) or ANGULAR (degrees)
    min_limit: float
    max_limit: float
    home: float  # the joint value at the home pose (HOME = HOME_OFFSET)
    max_velocity: float
    max_acceleration: float
    extremes: tuple[Any, ...]  # legs: (q_min, x at q_min, q_max, x at q_max) over the workspace box; wrist: ()


@dataclass(frozen=True)
class Axis:
    letter: str
    min_limit: float
    max_limit: float
    home: float
    angular: bool = False  # A, B, C: degrees


@dataclass(frozen=True)
class Configuration:
    """What the configuration needs of the geometry: joints, axes, the home pose."""

    joints: tuple[Joint, ...]
    axes: tuple[Axis, ...]
    home_pose: tuple[float, float, float]  # p (mm)
    home_x: tuple[float, float, float]  # (r mm, alpha deg, beta deg)
    velocity: float
    acceleration: float
    whole: object = None  # the whole machine's facts (whole.Whole), None for the 3-axis one

    @property
    def coordinates(self) -> str:
        return "".join(a.letter for a in self.axes)


# --- the machine: limits from the generated kernels ------------------------------------------------


def _box_grid(geo: Any, n: Any) -> Any:
    lo = (geo.r_range[0], geo.alpha_range[0], geo.beta_range[0])
    hi = (geo.r_range[1], geo.alpha_range[1], geo.beta_range[1])
    axes = [np.linspace(lo[i], hi[i], n[i]) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), np.array(lo), np.array(hi)


def _leg_extremes(geo: Any, py: Any) -> Any:
    """Per leg (q_min, x_min, q_max, x_max) over the (r, alpha, beta) box: the grid's best point,
    then a zooming local search around it (the extremes sit on faces, edges or corners, where a
    grid with the bounds finds them to second order; the zoom removes most of what is left)."""
    x, lo, hi = _box_grid(geo, EXTREME_GRID)
    q = py.ik_x(x)
    step0 = (hi - lo) / (np.array(EXTREME_GRID) - 1)
    out = []
    for leg in range(3):
        found = []
        for sign in (-1.0, 1.0):
            k = int(np.argmax(sign * q[:, leg]))
            best_x, best = x[k], float(q[k, leg])
            step = step0.copy()
            for _ in range(12):
                ax = [
                    np.clip(np.linspace(best_x[i] - step[i], best_x[i] + step[i], 11), lo[i], hi[i]) for i in range(3)
                ]
                y = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).reshape(-1, 3)
                qy = py.ik_x(y)[:, leg]
                j = int(np.argmax(sign * qy))
                if sign * qy[j] > sign * best:
                    best_x, best = y[j], float(qy[j])
                step = step / 5.0
            found.append((best, tuple(float(v) for v in best_x)))
        out.append((found[0][0], found[0][1], found[1][0], found[1][1]))
    return out


def box_candidates(lo: Any, hi: Any) -> Any:
    """The 27 points of each box whose coordinates are each the lower bound, the upper bound or
    the bound nearest to 0.  The box lies in the workspace exactly when all of them do: the
    constraints that are convex in p (r <= r_max, the alpha wedge, beta >= beta_min >= 0, ...)
    hold on a box when they hold at its corners, and those that are not (r >= r_min, and
    beta >= beta_min for beta_min < 0, beta <= beta_max for beta_max > 0) are least satisfied
    where |p| or sqrt(x^2 + z^2) is least on the face y = y_min or y = y_max, i.e. at the
    points clamped towards 0."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    near = np.clip(0.0, lo, hi)
    opts = np.stack([lo, hi, near], axis=-2)  # (..., 3 choices, 3 coords)
    pick = np.array(np.meshgrid([0, 1, 2], [0, 1, 2], [0, 1, 2], indexing="ij")).reshape(3, -1).T
    return np.stack([opts[..., pick[:, k], k] for k in range(3)], axis=-1)  # (..., 27, 3)


def box_inside(py: Any, lo: Any, hi: Any) -> np.ndarray:
    """True where the box [lo, hi] lies in the workspace (the generated ik_p says OK at the 27
    points of :func:`box_candidates`)."""
    _, status = py.ik_p(box_candidates(lo, hi), return_status=True)
    return np.asarray(np.all(status == Status.OK, axis=-1))


def largest_box(geo: Any, py: Any, centre: Any, inside: Any = None, radial: Any = 0.0, shrink: Any = None) -> Any:
    """The largest axis-aligned box found of the form [cx -+ X] x [cy -+ Y] x [z_lo, z_hi] with the
    home pose c at least HOME_CLEARANCE_MM inside it after the margin and the rounding: a grid
    over z_lo, z_hi and the aspect X : Y, bisection on the size for each, then the same on a
    finer grid around the best.

    ``inside(lo, hi)`` decides the boxes (default: :func:`box_inside` of the platform position);
    ``radial`` extends the r range by that much (the whole machine's wrist-centre space); with
    ``shrink = (lo_cut, hi_cut)`` the box is the one that is largest once its faces have moved in
    by those amounts, and the home clearance in z holds for that shrunk box."""
    inside = inside or (lambda lo, hi: box_inside(py, lo, hi))
    r_lo, r_hi = geo.r_range[0] + radial, geo.r_range[1] + radial
    # z is least at r_min and the largest |alpha|, |beta| (all below 90 deg)
    z_floor = r_lo * min(math.cos(a) for a in geo.alpha_range) * min(math.cos(b) for b in geo.beta_range)
    z_ceil = r_hi
    cx, cy, cz = centre
    keep = HOME_CLEARANCE_MM + AXIS_MARGIN_MM + AXIS_ROUND_MM  # the home pose stays inside after rounding
    z_below, z_above = cz - keep, cz + keep
    if shrink is not None:
        z_below, z_above = z_below - shrink[0][2], z_above + shrink[1][2]
    spans = ((z_floor, z_below), (z_above, z_ceil), (0.02, math.pi / 2 - 0.02))
    best = None
    for _ in range(2):
        zl = np.linspace(spans[0][0], spans[0][1], BOX_GRID_Z)
        zh = np.linspace(spans[1][0], spans[1][1], BOX_GRID_Z)
        th = np.linspace(spans[2][0], spans[2][1], BOX_GRID_ASPECT)
        ZL, ZH, TH = (g.ravel() for g in np.meshgrid(zl, zh, th, indexing="ij"))

        def box(s: Any, TH: Any = TH, ZL: Any = ZL, ZH: Any = ZH) -> Any:  # this iteration's grid
            X, Y = s * np.cos(TH), s * np.sin(TH)
            return (np.stack([cx - X, cy - Y, ZL], axis=-1), np.stack([cx + X, cy + Y, ZH], axis=-1))

        a, b = np.zeros_like(ZL), np.full_like(ZL, 2.0 * z_ceil)
        for _ in range(BOX_BISECTIONS):
            m = 0.5 * (a + b)
            ok = inside(*box(m))
            a, b = np.where(ok, m, a), np.where(ok, b, m)
        lo, hi = box(a)
        vol = np.prod(hi - lo if shrink is None else np.maximum(hi - lo - shrink[0] - shrink[1], 0.0), axis=-1)
        k = int(np.argmax(vol))
        if best is None or vol[k] > best[0]:
            best = (float(vol[k]), lo[k].copy(), hi[k].copy(), ZL[k], ZH[k], TH[k])
        _, _, _, zl_k, zh_k, th_k = best
        dzl = (spans[0][1] - spans[0][0]) / (BOX_GRID_Z - 1)
        dzh = (spans[1][1] - spans[1][0]) / (BOX_GRID_Z - 1)
        dth = (spans[2][1] - spans[2][0]) / (BOX_GRID_ASPECT - 1)
        spans = (
            (max(z_floor, zl_k - dzl), min(z_below, zl_k + dzl)),
            (max(z_above, zh_k - dzh), min(z_ceil, zh_k + dzh)),
            (max(0.02, th_k - dth), min(math.pi / 2 - 0.02, th_k + dth)),
        )
    assert best is not None  # the search runs at least once
    return best[1], best[2]


def inward(lo: Any, hi: Any) -> Any:
    lo = np.ceil((np.asarray(lo) + AXIS_MARGIN_MM) / AXIS_ROUND_MM) * AXIS_ROUND_MM
    hi = np.floor((np.asarray(hi) - AXIS_MARGIN_MM) / AXIS_ROUND_MM) * AXIS_ROUND_MM
    return lo + 0.0, hi + 0.0  # + 0.0: no negative zeros in the files


def _ceil_to(v: Any, unit: Any) -> Any:
    return math.ceil(v / unit) * unit


def home_measure_problem(py: Any, p: Any) -> str | None:
    """Why the platform position p cannot be the home pose (its 1/cond(J) below HOME_PARALLEL_MIN,
    or not defined), or None."""
    _, inv_cond, st = py.manipulability(np.asarray(p, float), return_status=True)
    if int(st) != 0 or not float(inv_cond) >= HOME_PARALLEL_MIN:
        return (
            f"the home pose p = {np.round(p, 3).tolist()} lies too near the parallel singularity: "
            f"1/cond(J) = {float(inv_cond):.3g} (status {int(st)}), below {HOME_PARALLEL_MIN:g}"
        )
    return None


def check_home_measure(geo: Any, py: Any, p: Any, error: Any = None) -> None:
    """Refuse the home pose p by :func:`home_measure_problem` (``error``: an exception class taking
    (key, problem, source); a UsageError naming the geometry without it)."""
    problem = home_measure_problem(py, p)
    if problem is None:
        return
    if error is None:
        raise UsageError(f"geometry '{geo.name}': {problem}")
    raise error("workspace", problem, geo.source)


def configuration(geo: Any, py: Any) -> Configuration:
    """Joints, axes and home of the simulation configuration, from the generated Python
    kernels ``py`` of the geometry ``geo``."""
    home = tuple(float(v) for v in dk_newton.centre(geo))
    q_home, st = py.ik_p(np.array(home), return_status=True)
    if int(st) != 0:
        raise UsageError(f"geometry '{geo.name}': the workspace centre {home} is not inside the workspace")
    check_home_measure(geo, py, home)
    box_lo, box_hi = largest_box(geo, py, home)
    lo, hi = inward(box_lo, box_hi)
    inside = box_inside(py, lo - AXIS_CHECK_MM, hi + AXIS_CHECK_MM)
    if not (inside and np.all(lo + HOME_CLEARANCE_MM <= home) and np.all(np.array(home) <= hi - HOME_CLEARANCE_MM)):
        raise UsageError(
            f"geometry '{geo.name}': no axis box with {AXIS_MARGIN_MM} mm margin fits around the home pose"
        )

    joints = leg_joints(geo, py, q_home)
    axes = tuple(Axis(letter, float(lo[k]), float(hi[k]), home[k]) for k, letter in enumerate("XYZ"))
    x_home = py.x_of_p(np.array(home))
    home_p = (float(home[0]), float(home[1]), float(home[2]))
    return Configuration(tuple(joints), axes, home_p, degrees_x(x_home), SIM_VELOCITY, SIM_ACCELERATION)


def leg_joints(geo: Any, py: Any, q_home: Any) -> list[Joint]:
    """Joints 0, 1, 2: the legs, with limits holding every leg length of the workspace box."""
    # joint speed: |dq_i/dt| <= |row i of J^-1| |v|; the rows' largest norm over the box
    x, _, _ = _box_grid(geo, (11, 21, 21))
    rows = np.linalg.norm(py.jinv(py.p_of_x(x)), axis=-1).max(axis=0)
    extremes = _leg_extremes(geo, py)
    joints = []
    for i, (qmin, xmin, qmax, xmax) in enumerate(extremes):
        joints.append(
            Joint(
                number=i,
                name=f"leg {i + 1} length q{i + 1}",
                kind="LINEAR",
                min_limit=math.floor((qmin - JOINT_MARGIN_MM) * 1000.0) / 1000.0,
                max_limit=math.ceil((qmax + JOINT_MARGIN_MM) * 1000.0) / 1000.0,
                home=float(q_home[i]),
                # the [legs] drive limits where given
                max_velocity=geo.leg_max_velocity or _ceil_to(1.2 * SIM_VELOCITY * rows[i], 10.0),
                max_acceleration=geo.leg_max_acceleration or _ceil_to(1.2 * SIM_ACCELERATION * rows[i], 100.0),
                extremes=(qmin, degrees_x(xmin), qmax, degrees_x(xmax)),
            )
        )
    return joints


def degrees_x(x: Any) -> Any:
    return (float(x[0]), math.degrees(float(x[1])), math.degrees(float(x[2])))
