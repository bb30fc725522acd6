"""Load and validate a Tricept geometry file (TOML).

Units: lengths in mm, angles in rad, except keys whose name ends in ``_deg``.
Every problem is reported as a :class:`GeometryError` that names the key.
"""
from __future__ import annotations

import hashlib
import json
import keyword
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .errors import UsageError

DEFAULT_GEOMETRY = Path(__file__).parent / "geometries" / "tricept_hp1.toml"

_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary".split()
)
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TOP_KEYS = {"name", "base", "platform", "workspace", "legs"}
_REQUIRED_TOP_KEYS = _TOP_KEYS - {"legs"}
_LEGS_KEYS = {"offset"}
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

    @property
    def equilateral(self) -> bool:
        return self.base_side is not None and self.platform_side is not None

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
        }
        if any(self.leg_offsets):
            out["leg_offsets"] = [float(o) for o in self.leg_offsets]
        return out

    @property
    def sha256(self) -> str:
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def equilateral_points(side: float) -> tuple[tuple[float, float, float], ...]:
    """Vertices at 0, 120, 240 degrees about z, distance side/sqrt(3), point 1 on +x."""
    rad = side / math.sqrt(3.0)
    pts = []
    for k in range(3):
        ang = 2.0 * math.pi * k / 3.0
        pts.append((rad * math.cos(ang), rad * math.sin(ang), 0.0))
    # exact values where they are known, so that the file's numbers stay clean
    pts[0] = (rad, 0.0, 0.0)
    pts[1] = (-rad / 2.0, side / 2.0, 0.0)
    pts[2] = (-rad / 2.0, -side / 2.0, 0.0)
    return tuple(pts)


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

    _check_keys(data, _TOP_KEYS, "", fail, required=_REQUIRED_TOP_KEYS)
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
    a_deg = _interval(ws["alpha_deg"], "workspace.alpha_deg", fail)
    b_deg = _interval(ws["beta_deg"], "workspace.beta_deg", fail)
    for key, rng in (("workspace.alpha_deg", a_deg), ("workspace.beta_deg", b_deg)):
        if max(abs(rng[0]), abs(rng[1])) >= 90.0:
            fail(key, f"|angle| must be < 90 deg, got {list(rng)}")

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


def _number(value, key: str, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(key, f"must be a number, got {_kind(value)}")
    value = float(value)
    if not math.isfinite(value):
        fail(key, f"must be finite, got {value}")
    return value


def _interval(value, key: str, fail) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        fail(key, "must be a list of two numbers [min, max]")
    lo, hi = (_number(v, f"{key}[{i}]", fail) for i, v in enumerate(value))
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
    return tuple(_number(v, f"legs.offset[{i}]", fail) + 0.0 for i, v in enumerate(raw))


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
        return equilateral_points(side), side
    pts_raw = table["points"]
    pkey = f"{key}.points"
    if not isinstance(pts_raw, list) or len(pts_raw) != 3:
        fail(pkey, "must be a list of three points [[x,y,z],[x,y,z],[x,y,z]]")
    pts = []
    for i, pt in enumerate(pts_raw):
        if not isinstance(pt, list) or len(pt) != 3:
            fail(f"{pkey}[{i}]", "must be a point [x, y, z]")
        pts.append(tuple(_number(c, f"{pkey}[{i}][{j}]", fail) for j, c in enumerate(pt)))
    scale = max(math.dist(p, q) for p in pts for q in pts)
    for i in range(3):
        for j in range(i + 1, 3):
            if math.dist(pts[i], pts[j]) <= _DEGENERATE * max(scale, 1.0):
                fail(pkey, f"points {i + 1} and {j + 1} coincide")
    u = [pts[1][k] - pts[0][k] for k in range(3)]
    w = [pts[2][k] - pts[0][k] for k in range(3)]
    cross = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
    if math.hypot(*cross) <= _DEGENERATE * scale * scale:
        fail(pkey, "the three points are collinear")
    return tuple(pts), None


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
            x = (r, _wrap(al), _wrap(be))
            if _leg_length(a, b, x) <= 1e-6 * max(1.0, math.dist(a, (0, 0, 0))):
                poses.append(x)
    return poses


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _leg_length(a, b, x) -> float:
    r, al, be = x
    sa, ca, sb, cb = math.sin(al), math.cos(al), math.sin(be), math.cos(be)
    rot = ((ca, -sa * sb, sa * cb), (0.0, cb, sb), (-sa, -ca * sb, ca * cb))
    d = [sum(rot[k][j] * (b[j] + (r if j == 2 else 0.0)) for j in range(3)) - a[k] for k in range(3)]
    return math.hypot(*d)


def _in_box(geo: Geometry, x) -> bool:
    r, al, be = x
    slack = 1e-12
    return (
        geo.r_range[0] - slack <= r <= geo.r_range[1] + slack
        and geo.alpha_range[0] - slack <= al <= geo.alpha_range[1] + slack
        and geo.beta_range[0] - slack <= be <= geo.beta_range[1] + slack
    )
