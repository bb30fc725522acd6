"""Load and validate a Tricept geometry file (TOML), and the geometry's plain-number API.

Units: lengths in mm, angles in rad, except keys whose name ends in ``_deg``.
Every problem is reported as a :class:`GeometryError` that names the key.

The API every module uses for the spherical coordinates x = (r, alpha, beta) of the mobile
base's origin and its position p (eq. (2) of the paper), vectorised over leading dimensions:
:func:`p_of_x`, :func:`x_of_p`, :func:`wrap`, :meth:`Geometry.contains`, and the equilateral
layout :func:`equilateral_points`.  (The tests keep an independent oracle on purpose.)
"""
from __future__ import annotations

import hashlib
import json
import keyword
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import ranges
from .dynamics import data as dynamics_data
from .errors import UsageError

DEFAULT_GEOMETRY = Path(__file__).parent / "geometries" / "tricept_hp1.toml"

_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary".split()
)
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TOP_KEYS = {"name", "base", "platform", "workspace"}
_MACHINE_KEYS = {"wrist", "tool", "dynamics"}   # optional: the whole machine (below); [dynamics]: derive.dynamics.data
_LEGS_KEYS = {"offset"}                # optional [legs]: encoder zero offsets
_TRIANGLE_KEYS = {"side", "points"}
_WORKSPACE_KEYS = {"r", "alpha_deg", "beta_deg"}
# Relative size below which two points coincide or three are collinear.
_DEGENERATE = 1e-9


class GeometryError(UsageError):
    """A geometry file that cannot be used; ``key`` names the offending entry."""

    def __init__(self, key: str, problem: str, source: str = ""):
        self.key, self.problem, self.source = key, problem, source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: {problem}")


@dataclass(frozen=True)
class Geometry:
    """A validated geometry. Points are tuples of three floats in mm."""

    name: str
    base_points: tuple[tuple[float, float, float], ...]      # a_i in frame 0
    platform_points: tuple[tuple[float, float, float], ...]  # b_i in frame 3
    base_side: float | None      # set when the base was given as an equilateral side
    platform_side: float | None
    r_range: tuple[float, float]          # mm
    alpha_range: tuple[float, float]      # rad
    beta_range: tuple[float, float]       # rad
    alpha_deg: tuple[float, float]
    beta_deg: tuple[float, float]
    source: str = ""
    # [legs] offset: encoder zero offsets o_i (mm); the joint value is the reading q_i = |d_i| - o_i
    leg_offsets: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # the optional [wrist] and [tool] sections (None: the 3-dof parallel machine)
    wrist: tuple[WristAxis, ...] | None = field(default=None, kw_only=True)
    tool: Tool | None = field(default=None, kw_only=True)
    dynamics: dynamics_data.Dynamics | None = field(default=None, kw_only=True)   # the optional [dynamics]

    @property
    def equilateral(self) -> bool:
        return self.base_side is not None and self.platform_side is not None

    @property
    def lower_x(self) -> np.ndarray:
        return np.array([self.r_range[0], self.alpha_range[0], self.beta_range[0]])

    @property
    def upper_x(self) -> np.ndarray:
        return np.array([self.r_range[1], self.alpha_range[1], self.beta_range[1]])

    @property
    def centre_x(self) -> np.ndarray:
        """The middle of the (r, alpha, beta) box."""
        return 0.5 * (self.lower_x + self.upper_x)

    def contains(self, x, slack: float = 0.0):
        """Whether x = (r, alpha, beta) (shape (..., 3)) lies in the workspace box, bounds
        included, each bound widened by ``slack`` (mm for r, rad for the angles)."""
        x = np.asarray(x, dtype=float)
        return np.all((x >= self.lower_x - slack) & (x <= self.upper_x + slack), axis=-1)

    def contains_p(self, p, slack: float = 0.0):
        """Whether positions p (shape (..., 3)) lie in the workspace box."""
        return self.contains(x_of_p(p), slack)

    def canonical(self) -> dict:
        """The geometry as plain data: what the hash covers and `GEOMETRY` holds.  The leg offsets
        appear only when one is nonzero, so that every geometry without them keeps its hash."""
        out = {
            "name": self.name,
            "base_points": [list(p) for p in self.base_points],
            "platform_points": [list(p) for p in self.platform_points],
            "base_side": self.base_side,
            "platform_side": self.platform_side,
            "r": list(self.r_range),
            "alpha_deg": list(self.alpha_deg),
            "beta_deg": list(self.beta_deg),
            **machine_canonical(self),
        }
        if any(self.leg_offsets):
            out["leg_offsets"] = [float(o) for o in self.leg_offsets]
        if self.dynamics is not None:
            out["dynamics"] = self.dynamics.canonical()
        return out

    @property
    def sha256(self) -> str:
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def equilateral_points(side, sqrt=math.sqrt, zero=0.0):
    """The equilateral layout: vertices at 0, 120, 240 degrees about z at distance side/sqrt(3),
    point 1 on +x.  ``sqrt`` and ``zero`` choose the arithmetic (floats by default; SymPy's for
    a symbolic side)."""
    rad = side / sqrt(3)
    return ((rad, zero, zero), (-rad / 2, side / 2, zero), (-rad / 2, -side / 2, zero))


def p_of_x(x) -> np.ndarray:
    """p = r (sin(alpha) cos(beta), sin(beta), cos(alpha) cos(beta)), eq. (2); x of shape (..., 3)."""
    x = np.asarray(x, dtype=float)
    r, al, be = x[..., 0], x[..., 1], x[..., 2]
    return np.stack([r * np.sin(al) * np.cos(be), r * np.sin(be), r * np.cos(al) * np.cos(be)], axis=-1)


def x_of_p(p) -> np.ndarray:
    """The inverse of :func:`p_of_x` on the physical branch (r > 0, |beta| < 90 deg)."""
    p = np.asarray(p, dtype=float)
    X, Y, Z = p[..., 0], p[..., 1], p[..., 2]
    return np.stack([np.sqrt(X * X + Y * Y + Z * Z), np.arctan2(X, Z), np.arctan2(Y, np.hypot(X, Z))], axis=-1)


def rotation(x) -> np.ndarray:
    """R = R_y(alpha) R_x(-beta), the mobile base's orientation (eq. (3)); shape (..., 3, 3)."""
    x = np.asarray(x, dtype=float)
    sa, ca, sb, cb = np.sin(x[..., 1]), np.cos(x[..., 1]), np.sin(x[..., 2]), np.cos(x[..., 2])
    zero = np.zeros_like(sa)
    rows = [[ca, -sa * sb, sa * cb], [zero, cb, sb], [-sa, -ca * sb, ca * cb]]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def wrap(angle):
    """An angle (rad) wrapped into [-pi, pi]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def load(path: str | Path) -> Geometry:
    path = Path(path)
    src = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise GeometryError("(file)", f"cannot read: {exc.strerror}", src) from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise GeometryError("(file)", "not UTF-8 text", src) from None
    except tomllib.TOMLDecodeError as exc:
        raise GeometryError("(file)", f"malformed TOML: {exc}", src) from None
    return from_dict(data, src)


def from_dict(data: dict, source: str = "") -> Geometry:
    def fail(key: str, problem: str):
        raise GeometryError(key, problem, source)

    _check_keys(data, _TOP_KEYS | _MACHINE_KEYS | {"legs"}, "", fail, required=_TOP_KEYS)
    name = data["name"]
    if not isinstance(name, str):
        fail("name", f"must be a string, got {_kind(name)}")
    if not _IDENTIFIER.match(name) or name in _C_KEYWORDS or keyword.iskeyword(name):
        fail("name", f"{name!r} is not a C identifier (letters, digits, _; not a keyword)")

    base_pts, base_side = _triangle(data["base"], "base", fail)
    plat_pts, plat_side = _triangle(data["platform"], "platform", fail)

    ws = data["workspace"]
    if not isinstance(ws, dict):
        fail("workspace", f"must be a table, got {_kind(ws)}")
    _check_keys(ws, _WORKSPACE_KEYS, "workspace.", fail)
    r_rng = _interval(ws["r"], "workspace.r", fail)
    if r_rng[0] <= 0:
        fail("workspace.r", f"r_min must be > 0 mm, got {r_rng[0]}")
    for i, v in enumerate(r_rng):
        ranges.check(v, "length", f"workspace.r[{i}]", fail)
    a_deg = _interval(ws["alpha_deg"], "workspace.alpha_deg", fail)
    b_deg = _interval(ws["beta_deg"], "workspace.beta_deg", fail)
    for key, rng in (("workspace.alpha_deg", a_deg), ("workspace.beta_deg", b_deg)):
        if max(abs(rng[0]), abs(rng[1])) >= 90.0:
            fail(key, f"|angle| must be < 90 deg, got {list(rng)}")
        for i, v in enumerate(rng):
            ranges.check(v, "angle_deg", f"{key}[{i}]", fail)
    _resolution(base_pts, plat_pts, r_rng[1], base_side is None, plat_side is None, fail)
    wrist, tool = machine_sections(data, r_rng, fail)

    geo = Geometry(
        name=name,
        base_points=base_pts,
        platform_points=plat_pts,
        base_side=base_side,
        platform_side=plat_side,
        r_range=r_rng,
        alpha_range=(math.radians(a_deg[0]), math.radians(a_deg[1])),
        beta_range=(math.radians(b_deg[0]), math.radians(b_deg[1])),
        alpha_deg=a_deg,
        beta_deg=b_deg,
        source=source,
        leg_offsets=_leg_offsets(data.get("legs", {}), fail),
        wrist=wrist,
        tool=tool,
        dynamics=dynamics_data.parse(data["dynamics"], len(wrist or ()), fail) if "dynamics" in data else None,
    )
    hit = vanishing_leg(geo)
    if hit is not None:
        leg, x = hit
        fail(
            "base.points" if base_side is None else "base",
            f"leg {leg + 1} has zero length inside the workspace at r = {x[0]:.6g} mm, "
            f"alpha = {math.degrees(x[1]):.6g} deg, beta = {math.degrees(x[2]):.6g} deg",
        )
    return geo


def _kind(value) -> str:
    return type(value).__name__


def _check_keys(table: dict, allowed: set[str], prefix: str, fail, required: set[str] | None = None):
    required = allowed if required is None else required
    for key in sorted(set(table) - allowed):
        fail(prefix + key, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in sorted(required - set(table)):
        fail(prefix + key, "missing")


def _number(value, key: str, fail, kind: str | None = None) -> float:
    """A finite number; with ``kind``, within that kind's range (derive.ranges)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(key, f"must be a number, got {_kind(value)}")
    try:
        value = float(value)
    except OverflowError:                   # a TOML integer beyond double's range
        fail(key, f"must be finite, got an integer of {len(str(abs(value)))} digits")
    if not math.isfinite(value):
        fail(key, f"must be finite, got {value}")
    return value if kind is None else ranges.check(value, kind, key, fail)


def _interval(value, key: str, fail, kind: str | None = None) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        fail(key, "must be a list of two numbers [min, max]")
    lo, hi = (_number(v, f"{key}[{i}]", fail, kind) for i, v in enumerate(value))
    if not lo < hi:
        fail(key, f"bounds reversed or empty: min {lo} must be < max {hi}")
    return lo, hi


def _leg_offsets(table, fail) -> tuple[float, float, float]:
    """[legs] offset = [o1, o2, o3]: finite numbers in mm, default zeros."""
    if not isinstance(table, dict):
        fail("legs", f"must be a table, got {_kind(table)}")
    _check_keys(table, _LEGS_KEYS, "legs.", fail, required=set())
    raw = table.get("offset", [0.0, 0.0, 0.0])
    if not isinstance(raw, list) or len(raw) != 3:
        fail("legs.offset", "must be a list of three numbers [o1, o2, o3] (mm)")
    return tuple(_number(v, f"legs.offset[{i}]", fail, "coordinate") + 0.0 for i, v in enumerate(raw))


def _triangle(table, key: str, fail):
    if not isinstance(table, dict):
        fail(key, f"must be a table, got {_kind(table)}")
    _check_keys(table, _TRIANGLE_KEYS, key + ".", fail, required=set())
    if ("side" in table) == ("points" in table):
        fail(key, "give exactly one of 'side' or 'points'")
    if "side" in table:
        side = _number(table["side"], f"{key}.side", fail)
        if side <= 0:
            fail(f"{key}.side", f"must be > 0 mm, got {side}")
        ranges.check(side, "length", f"{key}.side", fail)
        return equilateral_points(side), side
    pts_raw = table["points"]
    pkey = f"{key}.points"
    if not isinstance(pts_raw, list) or len(pts_raw) != 3:
        fail(pkey, "must be a list of three points [[x,y,z],[x,y,z],[x,y,z]]")
    pts = []
    for i, pt in enumerate(pts_raw):
        if not isinstance(pt, list) or len(pt) != 3:
            fail(f"{pkey}[{i}]", "must be a point [x, y, z]")
        pts.append(tuple(_number(c, f"{pkey}[{i}][{j}]", fail, "coordinate") for j, c in enumerate(pt)))
    scale = max(math.dist(p, q) for p in pts for q in pts)
    for i in range(3):
        for j in range(i + 1, 3):
            gap = math.dist(pts[i], pts[j])
            if gap <= _DEGENERATE * max(scale, 1.0):
                fail(pkey, f"points {i + 1} and {j + 1} coincide" + (
                    f" ({gap:.3g} mm apart, within {_DEGENERATE:g} of the triangle's size {scale:.6g} mm)"
                    if gap else ""))
    u = [pts[1][k] - pts[0][k] for k in range(3)]
    w = [pts[2][k] - pts[0][k] for k in range(3)]
    cross = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
    if math.hypot(*cross) <= _DEGENERATE * scale * scale:
        fail(pkey, "the three points are collinear")
    return tuple(pts), None


def _resolution(base_pts, plat_pts, r_max: float, base_points: bool, plat_points: bool, fail) -> None:
    """Each triangle's shortest side at least ranges.RESOLUTION of the geometry's largest length
    (its coordinates and r_max): the differences p + R b_i - a_i keep 10 significant digits of it."""
    largest = max([r_max] + [abs(c) for p in (*base_pts, *plat_pts) for c in p])
    for key, pts, given in (("base", base_pts, base_points), ("platform", plat_pts, plat_points)):
        shortest = min(math.dist(pts[i], pts[j]) for i in range(3) for j in range(i + 1, 3))
        if shortest < ranges.RESOLUTION * largest:
            fail(f"{key}.points" if given else f"{key}.side",
                 f"the triangle's shortest side {shortest:.6g} mm is below {ranges.RESOLUTION:g} of the geometry's "
                 f"largest length {largest:.6g} mm: differences at that scale keep fewer than 10 significant "
                 f"digits in double")


# --- leg lengths that no pose has -----------------------------------------------------------
#
# d_i - d_j = R (b_i - b_j) - (a_i - a_j) for every pose, so |d_i - d_j| lies between
# ||a_i - a_j| - |b_i - b_j|| and |a_i - a_j| + |b_i - b_j|; and |d_i - d_j| lies between
# |l_i - l_j| and l_i + l_j for legs of lengths l_i, l_j.  Legs whose intervals do not meet belong
# to no pose, inside the workspace or out of it (necessary, not sufficient, for a pose to exist).

_LEG_PAIRS = ((0, 1), (0, 2), (1, 2))


def _pair_bounds(geo: Geometry):
    for i, j in _LEG_PAIRS:
        da = math.dist(geo.base_points[i], geo.base_points[j])
        db = math.dist(geo.platform_points[i], geo.platform_points[j])
        yield i, j, abs(da - db), da + db


def unassemblable(geo: Geometry, legs) -> np.ndarray:
    """Whether no pose has the leg lengths ``legs`` (shape (..., 3), mm): see above."""
    legs = np.asarray(legs, dtype=float)
    bad = np.zeros(legs.shape[:-1], dtype=bool)
    for i, j, lo, hi in _pair_bounds(geo):
        slack = 1e-12 * hi                   # rounding: a pose on the boundary stays possible
        li, lj = legs[..., i], legs[..., j]
        bad |= (np.abs(li - lj) > hi + slack) | (li + lj < lo - slack)
    return bad


def assembly_problem(geo: Geometry, legs) -> str | None:
    """Why no pose has these three leg lengths (mm), or None when the test above passes."""
    for i, j, lo, hi in _pair_bounds(geo):
        li, lj = float(legs[i]), float(legs[j])
        n, m = i + 1, j + 1
        if abs(li - lj) > hi + 1e-12 * hi:
            return (f"legs {n} and {m} differ by {abs(li - lj):.6g} mm, more than |a_{n} - a_{m}| + |b_{n} - b_{m}| "
                    f"= {hi:.6g} mm: no pose has these legs")
        if li + lj < lo - 1e-12 * hi:
            return (f"legs {n} and {m} sum to {li + lj:.6g} mm, less than ||a_{n} - a_{m}| - |b_{n} - b_{m}|| = "
                    f"{lo:.6g} mm: no pose has these legs")
    return None


# --- leg lengths that vanish ------------------------------------------------------------
#
# Leg i has zero length when p + R b_i = a_i.  With p = r R e_z this is R (b_i + r e_z) = a_i,
# and R = R_y(alpha) R_x(-beta) preserves length, so |b_i + r e_z| = |a_i| fixes r (two
# roots), the x-row fixes alpha (two roots) and the remaining planar rotation fixes beta.
# This solves the equations exactly instead of sampling the workspace.

def vanishing_leg(geo: Geometry):
    """Return (leg index, (r, alpha, beta)) of a zero-length leg inside the workspace, or None."""
    for i, (a, b) in enumerate(zip(geo.base_points, geo.platform_points)):
        for x in _zero_length_poses(a, b):
            if _in_box(geo, x):
                return i, x
    return None


def _zero_length_poses(a, b):
    ax, ay, az = a
    bx, by, bz = b
    disc = ax * ax + ay * ay + az * az - bx * bx - by * by
    if disc < 0:
        return []
    poses = []
    for r in {-bz + math.sqrt(disc), -bz - math.sqrt(disc)}:
        wx, wy, wz = bx, by, bz + r
        rho_a = math.hypot(ax, az)
        if rho_a == 0.0:
            # a on the y axis: alpha is free when wx == 0, else there is no solution
            alphas = [k * math.pi / 1800.0 for k in range(-900, 901)] if wx == 0.0 else []
        elif abs(wx) <= rho_a:
            phi, ac = math.atan2(az, ax), math.acos(wx / rho_a)
            alphas = [-phi + ac, -phi - ac]
        else:
            alphas = []
        for al in alphas:
            u3 = math.sin(al) * ax + math.cos(al) * az
            be = math.atan2(wz, wy) - math.atan2(u3, ay)
            x = (r, float(wrap(al)), float(wrap(be)))
            if _leg_length(a, b, x) <= 1e-6 * max(1.0, math.dist(a, (0, 0, 0))):
                poses.append(x)
    return poses


def _leg_length(a, b, x) -> float:
    """|p + R b - a| = |R (b + r e_z) - a|."""
    return float(np.linalg.norm(rotation(x) @ (np.array(b) + [0.0, 0.0, x[0]]) - np.array(a)))


def _in_box(geo: Geometry, x) -> bool:
    return bool(geo.contains(x, slack=1e-12))


# --- the wrist and the tool (optional sections: the whole machine) ----------------------
#
# [wrist] axes = [{point, direction, limits_deg}, ...]: joints 4.. from the platform outward, in
# frame 3 at zero angles; [tool] position (mm), rotation (optional, row-major): the tool frame in
# frame 3 at zero wrist angles.  T_tool(p, theta) = T_3(p) E_1(theta_1) ... E_n(theta_n) T_tool0
# (derive.machine has the mathematics).  The closed-form inverse kinematics needs a spherical
# wrist, and what it needs is checked here, each failure naming the key:
#
# * n = 2 or 3 axes, each with a nonzero finite direction and limits min < max;
# * consecutive axes not parallel: their directions at least PARALLEL_TOL rad apart (Paden-Kahan
#   subproblem 2 divides by |w_j x w_j+1|^2; two parallel axes are one degree of freedom);
# * all axes through one point c = (0, 0, h) on the platform's z axis, to MEET_TOL relative to the
#   largest coordinate (at least 1 mm): h is where the first axis not along z meets that z axis;
# * h > -r_min, so that the wrist centre W = p (1 + h/r) never reaches the base joint O_0 and
#   p = W (|W| - h) / |W| is the one solution inside the workspace;
# * a [tool] whenever there is a [wrist] (the frame that tool_pose and tool_ik speak of), its
#   rotation orthonormal (max |R^T R - I| <= ORTHONORMAL_TOL) with det = +1;
# * n = 2: the tool's z axis not parallel to the second axis (else that axis cannot tilt it), and
#   the tool point on the line through c along the tool's z axis (only that axis can be aimed).

WRIST_AXES = (2, 3)
PARALLEL_TOL = 1e-6
MEET_TOL = 1e-9
ORTHONORMAL_TOL = 1e-9
_WRIST_KEYS = {"axes"}
_AXIS_KEYS = {"point", "direction", "limits_deg"}
_TOOL_KEYS = {"position", "rotation"}
_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class WristAxis:
    """One revolute wrist joint: the line through ``point`` along ``direction`` (as written; the
    unit vector is :attr:`unit`), in frame 3 at zero wrist angles, and its limits."""

    point: tuple[float, float, float]        # mm
    direction: tuple[float, float, float]
    limits_deg: tuple[float, float]

    @property
    def unit(self) -> tuple[float, float, float]:
        n = math.hypot(*self.direction)
        return tuple(c / n for c in self.direction)

    @property
    def limits(self) -> tuple[float, float]:
        return (math.radians(self.limits_deg[0]), math.radians(self.limits_deg[1]))


@dataclass(frozen=True)
class Tool:
    """The tool frame in frame 3 at zero wrist angles: origin (mm) and rotation (row-major)."""

    position: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...] = _IDENTITY

    @property
    def z_axis(self) -> tuple[float, float, float]:
        return tuple(row[2] for row in self.rotation)


def machine_canonical(geo) -> dict:
    """The [wrist] and [tool] entries of ``Geometry.canonical()``, only for the sections present
    (so that a file without them hashes as before)."""
    out = {}
    if geo.wrist is not None:
        out["wrist"] = [{"point": list(a.point), "direction": list(a.direction), "limits_deg": list(a.limits_deg)}
                        for a in geo.wrist]
    if geo.tool is not None:
        out["tool"] = {"position": list(geo.tool.position), "rotation": [list(row) for row in geo.tool.rotation]}
    return out


def wrist_centre(axes) -> tuple[float, int]:
    """(h, k): the centre c = (0, 0, h) is where axis k, the first not along z, comes closest to the
    platform's z axis.  Raises ValueError when every axis is along z."""
    for k, ax in enumerate(axes):
        w, q = ax.unit, ax.point
        if math.hypot(w[0], w[1]) > PARALLEL_TOL:
            t = (w[2] * q[2] - _dot(w, q)) / (1.0 - w[2] * w[2])
            return q[2] + t * w[2], k
    raise ValueError("every wrist axis is along z")


def _dot(u, v) -> float:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _miss(point, unit, c) -> float:
    """Distance from c to the line through ``point`` along the unit vector ``unit``."""
    return math.hypot(*_cross([c[i] - point[i] for i in range(3)], unit))


def _vector3(value, key: str, fail, kind: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        fail(key, "must be a list of three numbers [x, y, z]")
    return tuple(_number(c, f"{key}[{i}]", fail, kind) for i, c in enumerate(value))


def machine_sections(data: dict, r_range, fail):
    """Parse and validate [wrist] and [tool]; returns (wrist axes or None, Tool or None)."""
    wrist = _wrist(data["wrist"], r_range, fail) if "wrist" in data else None
    if wrist is not None and "tool" not in data:
        fail("tool", "missing: a [wrist] needs a [tool] (the frame that tool_pose and tool_ik refer to)")
    tool = _tool(data["tool"], fail) if "tool" in data else None
    if wrist is not None and len(wrist) == 2:
        _two_axis_tool(wrist, tool, fail)
    return wrist, tool


def _wrist(table, r_range, fail) -> tuple[WristAxis, ...]:
    if not isinstance(table, dict):
        fail("wrist", f"must be a table, got {_kind(table)}")
    _check_keys(table, _WRIST_KEYS, "wrist.", fail)
    raw = table["axes"]
    if not isinstance(raw, list):
        fail("wrist.axes", f"must be a list of axis tables, got {_kind(raw)}")
    if len(raw) not in WRIST_AXES:
        fail("wrist.axes", f"needs 2 or 3 axes, got {len(raw)}")
    axes = []
    for j, ax in enumerate(raw):
        key = f"wrist.axes[{j}]"
        if not isinstance(ax, dict):
            fail(key, f"must be a table {{point, direction, limits_deg}}, got {_kind(ax)}")
        _check_keys(ax, _AXIS_KEYS, key + ".", fail)
        point = _vector3(ax["point"], f"{key}.point", fail, "coordinate")
        direction = _vector3(ax["direction"], f"{key}.direction", fail, "direction")
        if math.hypot(*direction) == 0.0:
            fail(f"{key}.direction", "must be nonzero")
        limits = _interval(ax["limits_deg"], f"{key}.limits_deg", fail, "joint_limit_deg")
        axes.append(WristAxis(point, direction, limits))
    for j in range(1, len(axes)):
        sine = math.hypot(*_cross(axes[j - 1].unit, axes[j].unit))
        if sine < PARALLEL_TOL:
            fail(f"wrist.axes[{j}].direction",
                 f"parallel to wrist.axes[{j - 1}] (sine of the angle {sine:.3g}): the closed form needs "
                 f"consecutive axes at least {PARALLEL_TOL:g} rad apart")
    scale = max([1.0] + [abs(c) for ax in axes for c in ax.point])
    h, k = wrist_centre(axes)
    centre = (0.0, 0.0, h)
    gap = _miss(axes[k].point, axes[k].unit, centre)
    if gap > MEET_TOL * scale:
        fail(f"wrist.axes[{k}].point",
             f"the axis misses the platform's z axis by {gap:.6g} mm: a spherical wrist's axes meet at one "
             f"point on it (the closed-form inverse kinematics needs that)")
    for j, ax in enumerate(axes):
        gap = _miss(ax.point, ax.unit, centre)
        if gap > MEET_TOL * scale:
            fail(f"wrist.axes[{j}].point",
                 f"the axis misses the wrist centre (0, 0, {h:.6g}) mm, where wrist.axes[{k}] meets the "
                 f"platform's z axis, by {gap:.6g} mm: the axes of a spherical wrist meet at one point")
    if not h > -r_range[0]:
        fail("wrist.axes",
             f"the wrist centre (0, 0, {h:.6g}) mm must have z > -r_min = {-r_range[0]:.6g} mm: else the "
             f"centre W = p (1 + z/r) reaches the base joint inside the workspace and does not determine p")
    return tuple(axes)


def _tool(table, fail) -> Tool:
    if not isinstance(table, dict):
        fail("tool", f"must be a table, got {_kind(table)}")
    _check_keys(table, _TOOL_KEYS, "tool.", fail, required={"position"})
    position = _vector3(table["position"], "tool.position", fail, "coordinate")
    if "rotation" not in table:
        return Tool(position)
    raw = table["rotation"]
    if not isinstance(raw, list) or len(raw) != 3:
        fail("tool.rotation", "must be a 3x3 matrix, row-major: [[r11, r12, r13], [r21, ...], [r31, ...]]")
    rot = tuple(_vector3(row, f"tool.rotation[{i}]", fail, "rotation") for i, row in enumerate(raw))
    cols = [tuple(rot[i][j] for i in range(3)) for j in range(3)]
    worst = max(abs(_dot(cols[i], cols[j]) - (1.0 if i == j else 0.0)) for i in range(3) for j in range(3))
    if worst > ORTHONORMAL_TOL:
        fail("tool.rotation", f"not orthonormal: max |R^T R - I| = {worst:.3g} > {ORTHONORMAL_TOL:g}")
    if _dot(_cross(cols[0], cols[1]), cols[2]) < 0:
        fail("tool.rotation", "det = -1: a reflection, not a rotation")
    return Tool(position, rot)


def _two_axis_tool(axes, tool: Tool, fail):
    u = tool.z_axis
    sine = math.hypot(*_cross(axes[1].unit, u))
    if sine < PARALLEL_TOL:
        fail("tool.rotation",
             f"the tool's z axis (third column) is parallel to wrist.axes[1] (sine {sine:.3g}): the second axis "
             f"cannot tilt it, and the closed form needs them at least {PARALLEL_TOL:g} rad apart")
    h, _ = wrist_centre(axes)
    scale = max([1.0] + [abs(c) for ax in axes for c in ax.point] + [abs(c) for c in tool.position])
    gap = _miss(tool.position, u, (0.0, 0.0, h))
    if gap > MEET_TOL * scale:
        fail("tool.position",
             f"a two-axis wrist aims only the tool's z axis: the tool point must lie on the line through the "
             f"wrist centre (0, 0, {h:.6g}) mm along it, and misses it by {gap:.6g} mm")
