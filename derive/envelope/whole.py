"""The whole machine in LinuxCNC (a geometry with a ``[wrist]``, or a rigid tool: ``[tool]``
without ``[wrist]``, :func:`rigid_configuration`): coordinates, joints, axes, home pose and the
tool-point box, from the generated Python kernels.

Conventions (repeated in the module's header comment, the folder's README and docs/linuxcnc.md):

* X, Y, Z: the tool point in frame 0 (mm), moved by the tool-length pin L along the tool z axis;
* a three-axis wrist: A, B, C (deg) with R_tool = Rz(C) Ry(B) Rx(A); a two-axis head: A, B (deg),
  the tool axis a = Ry(B) Rx(A) e_z (tool_ik is given the rotation Ry(B) Rx(A) and matches the
  tool point and the tool z axis);
* joints 0, 1, 2 the legs (mm), joints 3.. the wrist angles (deg).

The tool-point box: every tool point P in it, with every orientation R that the A, B (and C) axis
limits allow, is reachable.  The wrist centre is W = P - R d (d: the tool point seen from the wrist
centre, in the tool frame), and p = W (|W| - h) / |W| (the wrist centre lies on the radial link's
axis, h beyond O_3).  So W ranges over the workspace box with r shifted by h, which has the same
kind of bounds as p's (the 27-point test of :func:`.parallel.box_inside` applies), and P lies in the
box when [P - max R d, P - min R d] (componentwise, over the orientations) lies in W's box.  The
wrist's own limits are then checked with the generated tool_ik at points and orientations of the
box (:func:`_check_reach`).

Singularities.  The wrist is singular where its first axis w_1 and v = Rot_2(theta_2) u (u the
last axis, three axes, or the tool axis, two) are parallel; its measure is s = |w_1 x v| / |u|, the
sine of the angle between them (:func:`wrist_distance`, the kernels' SINGULAR measure).  Turning
the tool at angular speed w at angle delta from w_1 turns theta_1 (and theta_3) at up to
w / sin delta.  So:

* the generated module refuses every pose with s < WRIST_NEAR (WRIST_NEAR_DEG from w_1): there
  theta_1 is all but undetermined and tool_ik would flip it (:func:`module_status` says which);
* the home pose has s >= sin HOME_DISTANCE (:func:`home_wrist_distance_deg`: leaving it at an
  axis' top speed keeps theta_1 within its MAX_VELOCITY), and the parallel part's 1/cond(J) at
  home is at least HOME_PARALLEL_MIN (:func:`.parallel.check_home_measure`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..geometry import GeometryError, wrist_centre
from ..kernels import dk_newton, tool_point
from .parallel import (
    AXIS_CHECK_MM,
    AXIS_MARGIN_MM,
    HOME_CLEARANCE_MM,
    SIM_ACCELERATION,
    SIM_VELOCITY,
    Axis,
    Configuration,
    Joint,
    box_candidates,
    check_home_measure,
    degrees_x,
    inward,
    largest_box,
    leg_joints,
)


class NotConfigurable(GeometryError):
    """A geometry the envelope cannot be computed for (the message names the key): no controller
    configuration of it can be made."""


CONE_DEG = 30.0  # A and B limits: -+ this (the tool axis within about 41 deg of frame 0's z)
C_LIMITS_DEG = (-180.0, 180.0)  # C limits (three-axis wrist): one turn, no wrap
ORIENT_GRID = (25, 25, 73)  # A, B, C samples (bounds included) for the extent of R d
SHIFT_PAD_MM = 0.5  # the sampled extent of R d widened by this (|d| (2.5 deg)^2 / 2 < 0.5 mm)
CHECK_ORIENT = (5, 5, 9)  # the wrist check: A, B, C samples at each point
CHECK_FACE = 5  # and points per edge on each face of the box
TURN_LIMIT_DEG = 181.0  # kinematicsInverse refuses a wrist joint's move beyond this from ref (deg)
SIM_ANGULAR_VELOCITY = 360.0  # deg/s, axes A, B, C (simulation values)
SIM_ANGULAR_ACCELERATION = 3600.0
SIM_WRIST_VELOCITY = 1440.0  # deg/s, wrist joints
SIM_WRIST_ACCELERATION = 14400.0
# kinematicsInverse refuses a pose whose tool axis (two axes) or last axis (three) lies within this
# angle of the first wrist axis: at 1 deg theta_1 turns 57 times as fast as the tool, so a program
# there must turn the tool at no more than MAX_VELOCITY sin 1 deg (25 deg/s at 1440 deg/s); nearer,
# that speed falls to 0, and at the axis tool_ik keeps theta_1 and the pose asks for any value
WRIST_NEAR_DEG = 1.0
WRIST_NEAR = math.sin(math.radians(WRIST_NEAR_DEG))  # the same as s, the sine of that angle
HOME_STEP_DEG = 0.5  # the home theta_2 is searched in these steps from 0 (the middle of its limits)
RIGID_CHECK_FACE = 21  # a rigid tool: face points per edge in the check of the box found
RIGID_FP_MAX_ITER = tool_point.MAX_ITER  # a rigid tool with a tool length L != 0: p_of_tool_point's steps
RIGID_FP_TOL = tool_point.TOL["double"]  # and its tolerance on the tool point (mm), as the C header writes it


@dataclass(frozen=True)
class Whole:
    """The whole machine's facts for the templates."""

    n: int  # wrist axes: 2 or 3; 0 for a rigid tool (no [wrist])
    letters: str  # the orientation axes: "ABC" or "AB"
    h: float  # the wrist centre (0, 0, h) in frame 3 (mm)
    d: tuple[float, float, float]  # the tool point from the wrist centre, in the tool frame (mm);
    # for a rigid tool the [tool] position t0 in frame 3
    cone_deg: float
    c_limits: tuple[float, float] | None
    shift: tuple[tuple[float, ...], tuple[float, ...]]  # componentwise min and max of R d over the orientations (mm)
    wrist_box: tuple[tuple[float, ...], tuple[float, ...]]  # the wrist centre's box the tool-point box comes from (mm)
    home_joints: tuple[Any, ...]  # legs (mm), wrist (deg)
    home_world: tuple[Any, ...]  # X, Y, Z (mm), A, B[, C] (deg)
    reach_checks: int  # tool_ik calls of the wrist check


def singular_terms(geo: Any) -> np.ndarray:
    """(3, 3): rows a, b, c with w_1 x Rot_2(theta_2) u / |u| = a cos theta_2 + b sin theta_2 +
    c (1 - cos theta_2) (Rodrigues' formula for Rot_2 about the unit w_2): a = w_1 x u,
    b = w_1 x (w_2 x u), c = (w_1 x w_2)(w_2 . u), each over |u|.  The module's test and
    :func:`wrist_distance` use these."""
    w = [np.array(a.unit, float) for a in geo.wrist]
    u = w[2] if len(w) == 3 else np.array(geo.tool.z_axis, float)
    rows = np.array([np.cross(w[0], u), np.cross(w[0], np.cross(w[1], u)), np.cross(w[0], w[1]) * (w[1] @ u)])
    return np.asarray(rows / np.linalg.norm(u), float)


def wrist_distance(geo: Any, theta_2: Any) -> np.ndarray:
    """s at each theta_2 (rad): the sine of the angle between the first wrist axis and the last
    (three axes) or the tool axis (two); Rot_1 and Rot_3 leave it alone."""
    a, b, c = singular_terms(geo)
    th = np.asarray(theta_2, float)[..., None]
    return np.asarray(np.linalg.norm(a * np.cos(th) + b * np.sin(th) + c * (1.0 - np.cos(th)), axis=-1), float)


def module_status(geo: Any, q: Any, status: Any) -> np.ndarray:
    """The generated module's status of tool_ik's result (q, status): SINGULAR also where tool_ik
    says OK but s < WRIST_NEAR (the module refuses these); only OK is accepted."""
    status = np.asarray(status)
    near = ~(wrist_distance(geo, np.asarray(q)[..., 4]) >= WRIST_NEAR)
    return np.where((status == 0) & near, 2, status).astype(status.dtype)


def home_wrist_distance_deg(geo: Any) -> float:
    """The home pose's least angle from the first wrist axis (deg): delta with sin delta = (an
    orientation axis' top speed) / (the slowest of theta_1 and the last wrist joint's
    MAX_VELOCITY), so that leaving home with the tool turning at up to that speed keeps theta_1 (and
    theta_3) within theta's MAX_VELOCITY while the tool stays that far from the axis."""
    turning = [geo.wrist[0]] + ([geo.wrist[-1]] if len(geo.wrist) == 3 else [])
    v = min(ax.max_velocity_deg or SIM_WRIST_VELOCITY for ax in turning)
    ratio = SIM_ANGULAR_VELOCITY / v
    if ratio >= 1.0:
        raise NotConfigurable(
            "wrist.axes[0].max_velocity_deg",
            f"the wrist's first (and last) joints turn at {v:g} deg/s, no faster than the orientation "
            f"axes' {SIM_ANGULAR_VELOCITY:g} deg/s: no pose away from the wrist singularity lets the "
            "tool turn at that speed within the joints' limit",
            geo.source,
        )
    return math.degrees(math.asin(ratio))


def orientations(py: Any, n: int, grid: Any) -> np.ndarray:
    """Rotations on an (A, B, C) grid over the axis limits (a two-axis head: (A, B)), (k, 3, 3), by
    the generated world_rotation."""
    ab = np.linspace(-CONE_DEG, CONE_DEG, grid[0])
    cs = np.linspace(*C_LIMITS_DEG, grid[2]) if n == 3 else np.zeros(1)
    A, B, C = (g.ravel() for g in np.meshgrid(ab, np.linspace(-CONE_DEG, CONE_DEG, grid[1]), cs, indexing="ij"))
    return np.asarray(py.world_rotation(np.stack([A, B, C] if n == 3 else [A, B], axis=-1)))


def tool_offset(geo: Any) -> tuple[float, np.ndarray]:
    """(h, d): the wrist centre's height on the platform's z axis, and the tool point seen from it
    in the tool frame (constant: P - W = R_tool R_tool0^T (t - c))."""
    h, _ = wrist_centre(geo.wrist)
    t = np.array(geo.tool.position) - np.array([0.0, 0.0, h])
    return h, np.array(geo.tool.rotation).T @ t


def _inside_w(py: Any, h: Any) -> Any:
    """The 27-point box test in the wrist centre's space: W -> p = W (|W| - h) / |W|, then ik_p."""

    def inside(lo: Any, hi: Any) -> Any:
        w = box_candidates(lo, hi)
        n = np.linalg.norm(w, axis=-1, keepdims=True)
        _, status = py.ik_p(w * (n - h) / n, return_status=True)
        return np.all(status == 0, axis=-1)

    return inside


def reach(geo: Any, py: Any, points: Any, rots: Any) -> Any:
    """The module's status (:func:`module_status` of tool_ik's) at every point with every rotation, (m, k)."""
    P = np.broadcast_to(points[:, None, :], (len(points), len(rots), 3))
    R = np.broadcast_to(rots[None], (len(points),) + rots.shape)
    T = np.concatenate([P, R.reshape(R.shape[:2] + (9,))], axis=-1)
    q, status = py.tool_ik(T, None, return_status=True)
    return module_status(geo, q, status)


def box_points(lo: Any, hi: Any, k: int) -> np.ndarray:
    """The 27 candidate points of the box and k x k points on each face."""
    t = np.linspace(0.0, 1.0, k)
    u, v = (g.ravel() for g in np.meshgrid(t, t, indexing="ij"))
    pts = [box_candidates(lo, hi)]
    for ax in range(3):
        i, j = [a for a in range(3) if a != ax]
        for side in (lo[ax], hi[ax]):
            p = np.empty((u.size, 3))
            p[:, ax], p[:, i], p[:, j] = side, lo[i] + u * (hi[i] - lo[i]), lo[j] + v * (hi[j] - lo[j])
            pts.append(p)
    return np.vstack(pts)


def _check_reach(geo: Any, py: Any, n: Any, points: Any, what: Any) -> Any:
    rots = orientations(py, n, CHECK_ORIENT)
    status = reach(geo, py, points, rots)
    bad = ~np.isin(status, (0, 2))  # SINGULAR: within WRIST_NEAR_DEG of the singularity, which programs avoid
    if np.any(bad):
        i, k = np.argwhere(bad)[0]
        raise NotConfigurable(
            "wrist.axes",
            f"the LinuxCNC configuration needs every orientation with A, B within -+"
            f"{CONE_DEG:g} deg{' and any C' if n == 3 else ''} (but those within {WRIST_NEAR_DEG:g} deg of "
            f"the wrist singularity) at every tool point of its box, but "
            f"tool_ik gives status {int(status[i, k])} at {what} {points[i].round(3).tolist()}: "
            "the wrist's limits are too narrow",
            geo.source,
        )
    return status.size


def _home_joints(geo: Any, py: Any, q_home: Any) -> Any:
    """The legs at the workspace centre; each wrist angle 0 (the middle of its limits where 0 lies
    outside them) but theta_2: the nearest to that, in HOME_STEP_DEG steps (the positive side
    first) within its limits, with the tool at least :func:`home_wrist_distance_deg` from the
    first wrist axis."""
    angles = [
        0.0 if a.limits_deg[0] <= 0.0 <= a.limits_deg[1] else 0.5 * (a.limits_deg[0] + a.limits_deg[1])
        for a in geo.wrist
    ]
    distance = home_wrist_distance_deg(geo)
    lo, hi = geo.wrist[1].limits_deg
    span = int(math.ceil((hi - lo) / HOME_STEP_DEG)) + 1
    steps = [angles[1] + sign * k * HOME_STEP_DEG for k in range(span) for sign in (1.0, -1.0)]
    fits = [
        t for t in steps if lo <= t <= hi and wrist_distance(geo, math.radians(t)) >= math.sin(math.radians(distance))
    ]
    if not fits:
        raise NotConfigurable(
            "wrist.axes[1].limits_deg",
            f"no theta_2 within {[lo, hi]} deg puts the tool {distance:.4g} deg from the first wrist axis "
            "(the home pose must lie that far from the wrist singularity)",
            geo.source,
        )
    angles[1] = fits[0]
    joints = np.r_[q_home, np.radians(angles)]
    T, _, status = py.tool_fk(joints, return_status=True)
    if int(status) != 0:
        raise NotConfigurable(
            "wrist.axes",
            f"the home pose (legs at the workspace centre, wrist angles {angles} deg) "
            f"gives tool_fk status {int(status)}",
            geo.source,
        )
    return [float(v) for v in q_home] + angles, T


def precheck(geo: Any) -> None:
    """What can be refused before any kernel is rendered: a three-axis wrist whose first or last
    axis cannot turn a full circle, a wrist whose joints are too slow for a home pose
    (:func:`home_wrist_distance_deg`)."""
    if geo.wrist is None:
        return
    home_wrist_distance_deg(geo)
    if len(geo.wrist) == 3:
        for k in (0, 2):
            lo, hi = geo.wrist[k].limits_deg
            if hi - lo < 360.0:
                raise NotConfigurable(
                    f"wrist.axes[{k}].limits_deg",
                    "the LinuxCNC configuration needs the first and last "
                    "wrist axes to turn a full circle (limits spanning >= 360 deg), so that every C and "
                    f"every tilt direction is reachable; got {[lo, hi]}",
                    geo.source,
                )


def _rigid_ok(py: Any, points: Any) -> Any:
    """The rigid tool_ik's status is OK at every point (..., m, 3) (T's rotation: the identity)."""
    T = np.concatenate([points, np.broadcast_to(np.eye(3).ravel(), points.shape[:-1] + (9,))], axis=-1)
    _, status = py.tool_ik(T, return_status=True)
    return np.all(status == 0, axis=-1)


def rigid_configuration(geo: Any, py: Any) -> Configuration:
    """Joints, axes and home of a rigid tool's configuration ([tool] without [wrist]): X, Y, Z the
    tool point, joints the legs.  The box is the largest found (:func:`.parallel.largest_box`, the r
    range shifted by the tool's z offset) whose 27 candidate points the rigid tool_ik reaches
    (status OK), shrunk and rounded inward, then checked with tool_ik at the candidates and
    RIGID_CHECK_FACE x RIGID_CHECK_FACE points on each face, of the box and of the box grown by
    AXIS_CHECK_MM."""
    centre = np.array(dk_newton.centre(geo))
    q_home, st = py.ik_p(centre, return_status=True)
    if int(st) != 0:
        raise NotConfigurable(
            "workspace", f"the workspace centre {centre.tolist()} is not inside the workspace", geo.source
        )
    check_home_measure(geo, py, centre, NotConfigurable)
    P_home = py.tool_pose(centre)[:3]
    t0 = np.array(geo.tool.position, float)
    w_lo, w_hi = largest_box(
        geo, py, P_home, inside=lambda lo, hi: _rigid_ok(py, box_candidates(lo, hi)), radial=float(t0[2])
    )
    lo, hi = inward(w_lo, w_hi)
    points = box_points(lo, hi, RIGID_CHECK_FACE)
    wide = box_points(lo - AXIS_CHECK_MM, hi + AXIS_CHECK_MM, RIGID_CHECK_FACE)
    if not (
        _rigid_ok(py, points)
        and _rigid_ok(py, wide)
        and np.all(lo + HOME_CLEARANCE_MM <= P_home)
        and np.all(P_home <= hi - HOME_CLEARANCE_MM)
    ):
        raise NotConfigurable(
            "workspace",
            f"no tool-point box with {AXIS_MARGIN_MM} mm margin fits around the home tool "
            f"point {P_home.round(3).tolist()}",
            geo.source,
        )
    joints = leg_joints(geo, py, q_home)
    axes = [Axis(letter, float(lo[k]), float(hi[k]), float(P_home[k])) for k, letter in enumerate("XYZ")]
    facts = Whole(
        n=0,
        letters="",
        h=0.0,
        d=(float(t0[0]), float(t0[1]), float(t0[2])),
        cone_deg=0.0,
        c_limits=None,
        shift=((0.0,) * 3, (0.0,) * 3),
        wrist_box=(tuple(float(v) for v in lo), tuple(float(v) for v in hi)),
        home_joints=tuple(float(v) for v in q_home),
        home_world=tuple(a.home for a in axes),
        reach_checks=int(2 * len(points)),
    )
    home = (float(centre[0]), float(centre[1]), float(centre[2]))
    return Configuration(
        tuple(joints), tuple(axes), home, degrees_x(py.x_of_p(centre)), SIM_VELOCITY, SIM_ACCELERATION, whole=facts
    )


def configuration(geo: Any, py: Any) -> Configuration:
    """Joints, axes and home of the whole machine's configuration (a rigid tool: :func:`rigid_configuration`)."""
    precheck(geo)
    if geo.wrist is None:
        return rigid_configuration(geo, py)
    n = len(geo.wrist)
    h, d = tool_offset(geo)
    centre = np.array(dk_newton.centre(geo))
    q_home, st = py.ik_p(centre, return_status=True)
    if int(st) != 0:
        raise NotConfigurable(
            "workspace", f"the workspace centre {centre.tolist()} is not inside the workspace", geo.source
        )
    check_home_measure(geo, py, centre, NotConfigurable)
    home_joints, T_home = _home_joints(geo, py, q_home)
    R_home = T_home[3:].reshape(3, 3)
    abc_home = tuple(float(v) for v in py.world_angles(R_home, None)) + ((0.0,) if n == 2 else ())
    if max(abs(abc_home[0]), abs(abc_home[1])) > CONE_DEG:
        raise NotConfigurable(
            "tool.rotation",
            f"the home orientation A, B = {abc_home[:2]} deg lies outside -+{CONE_DEG:g} deg",
            geo.source,
        )
    P_home = T_home[:3]
    _check_reach(geo, py, n, P_home[None], "the home tool point")
    rots = orientations(py, n, ORIENT_GRID)
    s = rots @ d
    s_lo, s_hi = s.min(axis=0) - SHIFT_PAD_MM, s.max(axis=0) + SHIFT_PAD_MM
    s_home = R_home @ d
    W_home = P_home - s_home
    inside = _inside_w(py, h)
    w_lo, w_hi = largest_box(geo, py, W_home, inside=inside, radial=h, shrink=(s_hi - s_home, s_home - s_lo))
    lo, hi = inward(w_lo + s_hi, w_hi + s_lo)
    ok = inside(lo - s_hi - AXIS_CHECK_MM, hi - s_lo + AXIS_CHECK_MM)
    if not (ok and np.all(lo + HOME_CLEARANCE_MM <= P_home) and np.all(P_home <= hi - HOME_CLEARANCE_MM)):
        raise NotConfigurable(
            "workspace",
            f"no tool-point box with {AXIS_MARGIN_MM} mm margin fits around the home tool "
            f"point {P_home.round(3).tolist()} for A, B within -+{CONE_DEG:g} deg",
            geo.source,
        )
    checks = _check_reach(geo, py, n, box_points(lo, hi, CHECK_FACE), "the box point")
    joints = leg_joints(geo, py, q_home)
    for k, ax in enumerate(geo.wrist):
        joints.append(
            Joint(
                number=3 + k,
                name=f"wrist axis {k + 1} angle theta_{k + 1}",
                kind="ANGULAR",
                min_limit=float(ax.limits_deg[0]),
                max_limit=float(ax.limits_deg[1]),
                home=home_joints[3 + k],
                max_velocity=ax.max_velocity_deg or SIM_WRIST_VELOCITY,
                max_acceleration=ax.max_acceleration_deg or SIM_WRIST_ACCELERATION,
                extremes=(),
            )
        )
    axes = [Axis(letter, float(lo[k]), float(hi[k]), float(P_home[k])) for k, letter in enumerate("XYZ")]
    axes += [
        Axis("A", -CONE_DEG, CONE_DEG, abc_home[0] + 0.0, angular=True),
        Axis("B", -CONE_DEG, CONE_DEG, abc_home[1] + 0.0, angular=True),
    ]
    if n == 3:
        axes.append(Axis("C", *C_LIMITS_DEG, abc_home[2] + 0.0, angular=True))
    facts = Whole(
        n=n,
        letters="ABC" if n == 3 else "AB",
        h=float(h),
        d=(float(d[0]), float(d[1]), float(d[2])),
        cone_deg=CONE_DEG,
        c_limits=C_LIMITS_DEG if n == 3 else None,
        shift=(tuple(float(v) for v in s_lo), tuple(float(v) for v in s_hi)),
        wrist_box=(tuple(float(v) for v in lo - s_hi), tuple(float(v) for v in hi - s_lo)),
        home_joints=tuple(home_joints),
        home_world=tuple(a.home for a in axes),
        reach_checks=int(checks),
    )
    home = (float(centre[0]), float(centre[1]), float(centre[2]))
    return Configuration(
        tuple(joints), tuple(axes), home, degrees_x(py.x_of_p(centre)), SIM_VELOCITY, SIM_ACCELERATION, whole=facts
    )
