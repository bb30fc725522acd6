"""The ``[dynamics]`` section of a geometry file: the bodies' inertial data, gravity and friction.

Units as written in the file: masses in kg, centres of mass in mm, inertias in kg m^2 (about the
centre of mass), gravity in m/s^2 (frame 0), viscous friction in N s/m (legs) and N m s/rad
(wrist), Coulomb friction in N and N m.  Every problem is reported through the caller's ``fail(key,
problem)`` (derive.geometry's, which raises a GeometryError naming the key); this module imports
only the conventions, so that the geometry can import it.

Checked: masses finite and >= 0; centres of mass finite; inertia matrices finite, symmetric,
positive semi-definite and with principal moments that satisfy the triangle inequality
(I_1 + I_2 >= I_3 and its permutations: a real body's, whose diagonal entries then satisfy it in
every frame); leg inertias finite and >= 0; one ``[[dynamics.wrist]]`` per wrist axis; the
friction arrays 3 + n finite values >= 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .conventions import ranges
from .conventions.tolerances import GEOMETRY_INERTIA_TOL

DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
# Relative to the largest entry: how far an inertia may be from symmetric, from positive
# semi-definite or from the triangle inequality (the file's decimals, rounded to binary).

_KEYS = {"gravity", "moving", "tube", "cylinder", "piston", "wrist", "friction"}
_REQUIRED = {"moving", "tube", "cylinder", "piston"}
_RIGID_KEYS = {"mass", "com", "inertia"}
_FRICTION_KEYS = {"viscous", "coulomb"}


@dataclass(frozen=True)
class RigidBody:
    """A rigid body: mass (kg), centre of mass (mm) and inertia about it (kg m^2, row-major 3x3)."""

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]

    def canonical(self) -> dict:
        return {"mass": self.mass, "com": list(self.com), "inertia": [list(r) for r in self.inertia]}


@dataclass(frozen=True)
class LegBody:
    """A leg's cylinder or piston: mass (kg), the centre of mass's distance along the leg (mm) and
    the transverse inertia about it (kg m^2; the axial one is zero)."""

    mass: float
    com: float
    inertia: float

    def canonical(self) -> dict:
        return {"mass": self.mass, "com": self.com, "inertia": self.inertia}


@dataclass(frozen=True)
class Dynamics:
    gravity: tuple[float, float, float]  # m/s^2, frame 0
    moving: RigidBody  # com in frame 3, inertia in frame 3's axes
    tube: RigidBody  # com from O_0 in frame 3's axes
    cylinder: LegBody  # com from a_i along the leg
    piston: LegBody  # com from B_i back along the leg
    wrist: tuple[RigidBody, ...]  # com and inertia in frame 3 at zero wrist angles
    viscous: tuple[float, ...]  # 3 + n: N s/m (legs), N m s/rad (wrist)
    coulomb: tuple[float, ...]  # 3 + n: N (legs), N m (wrist)

    @property
    def friction(self) -> bool:
        return any(self.viscous) or any(self.coulomb)

    def canonical(self) -> dict:
        return {
            "gravity": list(self.gravity),
            "moving": self.moving.canonical(),
            "tube": self.tube.canonical(),
            "cylinder": self.cylinder.canonical(),
            "piston": self.piston.canonical(),
            "wrist": [w.canonical() for w in self.wrist],
            "viscous": list(self.viscous),
            "coulomb": list(self.coulomb),
        }


def parse(table, n: int, fail) -> Dynamics:
    """The ``[dynamics]`` table of a machine with ``n`` wrist axes, validated."""
    if not isinstance(table, dict):
        fail("dynamics", f"must be a table, got {_kind(table)}")
    _keys(table, _KEYS, "dynamics.", fail, _REQUIRED)
    gravity = _vector3(table["gravity"], "dynamics.gravity", fail) if "gravity" in table else DEFAULT_GRAVITY
    moving = _rigid(table["moving"], "dynamics.moving", fail)
    tube = _rigid(table["tube"], "dynamics.tube", fail)
    cylinder = _leg(table["cylinder"], "dynamics.cylinder", fail)
    piston = _leg(table["piston"], "dynamics.piston", fail)
    raw = table.get("wrist", [])
    if not isinstance(raw, list):
        fail("dynamics.wrist", f"must be an array of tables [[dynamics.wrist]], got {_kind(raw)}")
    if len(raw) != n:
        fail("dynamics.wrist", f"needs one [[dynamics.wrist]] per wrist axis ({n}), got {len(raw)}")
    wrist = tuple(_rigid(w, f"dynamics.wrist[{j}]", fail) for j, w in enumerate(raw))
    viscous, coulomb = _friction(table.get("friction", {}), 3 + n, fail)
    return Dynamics(gravity, moving, tube, cylinder, piston, wrist, viscous, coulomb)


def _kind(value) -> str:
    return type(value).__name__


def _keys(table: dict, allowed: set, prefix: str, fail, required: set):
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
    return ranges.check(value, "dynamics", key, fail)


def _nonnegative(value, key: str, fail, unit: str) -> float:
    value = _number(value, key, fail)
    if value < 0:
        fail(key, f"must be >= 0 {unit}, got {value}")
    return value


def _vector3(value, key: str, fail) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        fail(key, "must be a list of three numbers [x, y, z]")
    return tuple(_number(c, f"{key}[{i}]", fail) for i, c in enumerate(value))


def _table(table, key: str, fail, allowed: set) -> dict:
    if not isinstance(table, dict):
        fail(key, f"must be a table, got {_kind(table)}")
    _keys(table, allowed, key + ".", fail, allowed)
    return table


def _rigid(table, key: str, fail) -> RigidBody:
    t = _table(table, key, fail, _RIGID_KEYS)
    mass = _nonnegative(t["mass"], f"{key}.mass", fail, "kg")
    com = _vector3(t["com"], f"{key}.com", fail)
    return RigidBody(mass, com, _inertia(t["inertia"], f"{key}.inertia", fail))


def _leg(table, key: str, fail) -> LegBody:
    t = _table(table, key, fail, _RIGID_KEYS)
    return LegBody(
        _nonnegative(t["mass"], f"{key}.mass", fail, "kg"),
        _number(t["com"], f"{key}.com", fail),
        _nonnegative(t["inertia"], f"{key}.inertia", fail, "kg m^2"),
    )


def _inertia(value, key: str, fail) -> tuple[tuple[float, float, float], ...]:
    if not isinstance(value, list) or len(value) != 3:
        fail(key, "must be a 3x3 matrix [[Ixx, Ixy, Ixz], [Iyx, Iyy, Iyz], [Izx, Izy, Izz]] (kg m^2)")
    rows = tuple(_vector3(row, f"{key}[{i}]", fail) for i, row in enumerate(value))
    a = np.array(rows)
    tol = GEOMETRY_INERTIA_TOL * max(1.0, float(np.abs(a).max()))
    asym = float(np.abs(a - a.T).max())
    if asym > tol:
        fail(key, f"not symmetric: max |I - I^T| = {asym:.3g} kg m^2")
    moments = np.linalg.eigvalsh(0.5 * (a + a.T))
    if moments[0] < -tol:
        fail(key, f"not positive semi-definite: principal moment {moments[0]:.6g} kg m^2 < 0")
    lo, mid, hi = moments
    if lo + mid < hi - tol:
        fail(
            key,
            f"breaks the triangle inequality: principal moments {lo:.6g} + {mid:.6g} < {hi:.6g} kg m^2 "
            f"(no rigid body has them)",
        )
    return rows


def _friction(table, count: int, fail) -> tuple[tuple[float, ...], tuple[float, ...]]:
    if not isinstance(table, dict):
        fail("dynamics.friction", f"must be a table, got {_kind(table)}")
    _keys(table, _FRICTION_KEYS, "dynamics.friction.", fail, set())
    out = []
    for name, unit in (("viscous", "N s/m or N m s/rad"), ("coulomb", "N or N m")):
        key = f"dynamics.friction.{name}"
        raw = table.get(name, [0.0] * count)
        if not isinstance(raw, list) or len(raw) != count:
            fail(key, f"must be a list of {count} numbers (3 legs, then one per wrist axis)")
        out.append(tuple(_nonnegative(v, f"{key}[{i}]", fail, unit) for i, v in enumerate(raw)))
    return out[0], out[1]
