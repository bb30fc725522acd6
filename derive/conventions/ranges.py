"""Where a number is meaningful in double: one table of ranges for every numeric value of a
geometry file and of every command's options, used by the geometry loader and the commands.
A value outside its range is a :class:`derive.conventions.errors.UsageError` whose message names the key or
option and states the range.

Why these ranges:

* Lengths (mm): a nonzero magnitude in [1e-6, 1e6] (a nanometre to a kilometre), or exactly 0
  where zero means something (a coordinate, an offset).  The kernels square lengths and multiply
  them (the leg lengths q_i^2 = |p + R b_i - a_i|^2, r_max^2 in the workspace test, the Jacobian's
  products); a product of up to six such lengths lies in [1e-36, 1e36], inside the normal range of
  even float ([1.2e-38, 3.4e38], the kernels' TRICEPT_USE_FLOAT build), far inside double's.  A
  double in the range is written by ``repr`` with at most 17 significant digits and a decimal
  exponent within +-6, so the exact rationals that the derivation and ``dk`` make of the numbers
  (:func:`derive.model.exact`) have at most a few dozen digits: the exact elimination's work is
  bounded (a leg length of 1e100 mm makes ``dk``'s resultant run for minutes; 1e-300 likewise).
* Relative resolution: the shortest side of either triangle is at least RESOLUTION = 1e-6 of the
  geometry's largest length (its coordinates and r_max), so that the differences p + R b_i - a_i
  keep at least 10 significant digits of it (double's 2.2e-16 / 1e-6); a point at 1e12 mm beside
  points 1000 mm apart is refused by the length range before any such judgement.
* Angles (deg): the workspace's |alpha|, |beta| < 90 (the geometry's own rule), wrist limits within
  +-3600 (ten turns: their representation theta + 2 pi k keeps 1e-14 rad).  Rotation entries at
  most 10 in magnitude (an orthonormal matrix's are within 1: the orthonormality test that follows
  then names what is wrong with a rotation that is not one, and its products stay far from
  overflow), and 0 or at least 1e-20 (rounding's 6e-17 in a cos(90 deg) stays valid; smaller ones
  are zero for every purpose and would only lengthen the exact rationals).
* Coordinates and a direction's components: 0 or a magnitude in [1e-12, 1e6] (a component or an
  offset may be tiny beside the others, as an axis a nanometre off its centre is; below 1e-12 mm
  it is zero for every purpose and would only lengthen the exact rationals); a direction must
  also be nonzero.
* The [dynamics] section's numbers (masses, centres of mass, inertias, gravity, friction): 0 or
  a magnitude in [1e-12, 1e6] in their units, so that the kinetic energy's products of masses,
  lengths and rates (squared) stay far inside double.
* Time and gains (simulate): dt in [1e-6, 1] s, t_end in [0, 1e4] s with at most MAX_STEPS steps
  (the arrays of a run stay below 100 MB), the gain K in [1e-6, 1e6] 1/s (K dt > 2 is the explicit
  Euler step's own instability, which the run then shows; larger K has no meaning).
* Counts: grid sizes and pose counts bounded so that one call stays within memory and minutes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import UsageError

RESOLUTION = 1e-6  # smallest triangle side / largest length of the geometry
MAX_STEPS = 1_000_000  # simulate: samples of a run (t_end / dt + 1)


@dataclass(frozen=True)
class Range:
    """|value| in [lo, hi] (``signed``: either sign; ``zero``: exactly 0 allowed too)."""

    lo: float
    hi: float
    unit: str = ""
    signed: bool = False
    zero: bool = False

    def text(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        if self.signed:
            mag = f"{self.lo:g} <= |value| <= {self.hi:g}{unit}" if self.lo > 0 else f"|value| <= {self.hi:g}{unit}"
            return f"0 or {mag}" if self.zero and self.lo > 0 else mag
        span = f"{self.lo:g} .. {self.hi:g}{unit}"
        return f"0 or {span}" if self.zero and self.lo > 0 else span

    def contains(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if value == 0.0 and (self.zero or self.lo == 0.0):
            return True
        mag = abs(value) if self.signed else value
        return self.lo <= mag <= self.hi


# kind -> (range, what takes it): the table (docs/geometry.md shows it; a test keeps them equal)
RANGES = {
    "length": Range(1e-6, 1e6, "mm"),
    "coordinate": Range(1e-12, 1e6, "mm", signed=True, zero=True),
    "direction": Range(1e-12, 1e6, "", signed=True, zero=True),
    "dynamics": Range(1e-12, 1e6, "", signed=True, zero=True),
    "angle_deg": Range(1e-6, 90.0, "deg", signed=True, zero=True),
    "rotation": Range(1e-20, 10.0, "", signed=True, zero=True),
    "joint_limit_deg": Range(1e-6, 3600.0, "deg", signed=True, zero=True),
    "noise": Range(0.0, 1e6, "mm"),
    "gain": Range(1e-6, 1e6, "1/s"),
    "dt": Range(1e-6, 1.0, "s"),
    "t_end": Range(0.0, 1e4, "s"),
    "speed": Range(0.0, 1e6, "mm/s", signed=True),
    "log_time": Range(0.0, 1e10, "s", signed=True),
    "path": Range(0.0, 1e6, "", signed=True),
    "ratio": Range(1e-6, 1e6),
    "side_bound": Range(1e-3, 1e3),
    "drive_limit": Range(1e-6, 1e9),
}
USES = {
    "length": "`side`, `r`, `dk --q` (the legs q_i + o_i), `optimize --stroke`, a trajectory's q1..q3",
    "coordinate": "`points`, `[legs] offset`, a wrist axis' `point`, `[tool] position`, `simulate --p0`, "
    "`calibrate --target`",
    "direction": "a wrist axis' `direction`",
    "dynamics": "every number of `[dynamics]` (kg, mm, kg m^2, m/s^2, N s/m, N m s/rad, N, N m)",
    "angle_deg": "`alpha_deg`, `beta_deg` (and |angle| < 90 deg)",
    "rotation": "`[tool] rotation` (then its orthonormality test, to 1e-9)",
    "joint_limit_deg": "a wrist axis' `limits_deg`",
    "noise": "`calibrate --perturb`, `--noise`",
    "gain": "`simulate --gain`",
    "dt": "`simulate --dt`",
    "t_end": "`simulate --t-end`",
    "speed": "a trajectory's qd1..qd3",
    "log_time": "a trajectory's or a tool path's t",
    "path": "a tool path's x, y, z (mm) and its axis or rotation entries",
    "ratio": "`optimize --min-radial-force-ratio`",
    "side_bound": "`optimize --side-bounds`",
    "drive_limit": "`[legs] max_velocity`, `max_acceleration` (mm/s, mm/s^2), a wrist axis' `max_velocity_deg`, "
    "`max_acceleration_deg` (deg/s, deg/s^2)",
}


def check(value, kind: str, name: str, key_error=None) -> float:
    """``value`` as a float if it lies in the range of ``kind``; else ``key_error(name, problem)``
    (the geometry loader's) or a UsageError naming ``name``."""
    rng = RANGES[kind]
    v = float(value)
    if not rng.contains(v):
        problem = f"must be {rng.text()} (where the computation is meaningful in double), got {v!r}"
        if key_error is not None:
            key_error(name, problem)
        raise UsageError(f"{name}: {problem}")
    return v + 0.0


def count(value: int, name: str, lo: int, hi: int) -> int:
    """An integer option within [lo, hi], or a UsageError naming it and the range."""
    if not lo <= value <= hi:
        raise UsageError(f"{name}: must be {lo} .. {hi}, got {value}")
    return value
