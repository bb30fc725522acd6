"""The LinuxCNC backend: a kinematics module and a simulation configuration in ``linuxcnc/``.

``python -m derive regenerate`` writes it with the rest of the output folder; ``python -m
derive linuxcnc`` rewrites it alone.  The folder has its own ``manifest.json``:

* ``<name>kins.c``: a LinuxCNC 2.9 kinematics module for ``halcompile --install``, built on the
  generated C kernels, which sit beside it byte for byte (``<name>.h``, ``<name>.c``) and which it
  ``#include``s.  World X, Y, Z are the position of O_3 in frame 0 (mm), joints 0, 1, 2 the leg
  lengths q1, q2, q3 (mm).  ``kinematicsInverse`` is ``<name>_ik_p``; ``kinematicsForward`` is
  ``<name>_dk_newton`` warm-started from the pose LinuxCNC passes in (its previous result), then
  from the workspace centre if that fails, each attempt at most :data:`FORWARD_MAX_ITER` steps.
* ``<name>.ini``, ``<name>.hal``, ``<name>.tbl``, ``<name>.var``: a simulation configuration
  (simulated motors: each joint's command loops back as its feedback), with the limits
  :func:`machine` computes from the geometry with the generated Python kernels.
* ``README.md``: installing the module into one's own LinuxCNC and adapting the configuration.

The module is written for the 3-axis machine (the parallel structure).  The wrist axes, once
their kernels exist, extend it in these places:

* :class:`Machine`: more :class:`Joint` entries (``kind="ANGULAR"``, degrees, limits from the
  wrist's ranges) and :class:`Axis` entries A, B, C; the INI and HAL templates already iterate
  over both, and ``coordinates`` follows the axes;
* ``templates/linuxcnc/kins.c.j2``: A, B, C in degrees with R_tool = Rz(C) Ry(B) Rx(A) (a
  three-axis wrist; a two-axis head takes the tool axis from A and B), X, Y, Z the tool point and
  a tool-length pin when the geometry has a ``[tool]``, and the wrist branch chosen nearest the
  previous joints, which LinuxCNC passes in ``kinematicsInverse``'s ``joint`` array;
* tests/test_linuxcnc.py and tests/linuxcnc/path.ngc: A, B, C moves on the whole machine.
"""
from __future__ import annotations

import hashlib
import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__, runtime
from ..errors import UsageError
from ..kernels import dk_newton
from ..output import MARKER, MANIFEST, as_bytes
from . import c, python
from .common import RenderContext, environment

NAME = FOLDER = "linuxcnc"
TEMPLATES = "linuxcnc"

# Forward kinematics per call: at most this many Newton steps from the pose LinuxCNC passes in,
# then as many from the workspace centre if needed.  Documented in the module's header comment,
# the folder's README and docs/linuxcnc.md.
FORWARD_MAX_ITER = dk_newton.MAX_ITER

JOINT_MARGIN_MM = 1.0     # joint soft limits: the leg lengths' extremes over the workspace box, +- this
AXIS_MARGIN_MM = 1.0      # axis limits: the largest box found, shrunk by this on every side, then
AXIS_ROUND_MM = 1.0       # rounded inward to whole multiples of this
AXIS_CHECK_MM = 0.5       # the final box grown by this must still lie inside the workspace
HOME_CLEARANCE_MM = 10.0  # the home pose lies at least this far inside every face of the axis box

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
    name: str             # what it is, for comments: "leg 1 length q1"
    kind: str             # LinuxCNC TYPE: LINEAR (mm) or ANGULAR (degrees)
    min_limit: float
    max_limit: float
    home: float           # the joint value at the home pose (HOME = HOME_OFFSET)
    max_velocity: float
    max_acceleration: float
    extremes: tuple       # (q_min, x at q_min, q_max, x at q_max) over the workspace box


@dataclass(frozen=True)
class Axis:
    letter: str
    min_limit: float
    max_limit: float
    home: float


@dataclass(frozen=True)
class Machine:
    """What the configuration needs of the geometry: joints, axes, the home pose."""

    joints: tuple[Joint, ...]
    axes: tuple[Axis, ...]
    home_pose: tuple[float, float, float]    # p (mm)
    home_x: tuple[float, float, float]       # (r mm, alpha deg, beta deg)
    velocity: float
    acceleration: float

    @property
    def coordinates(self) -> str:
        return "".join(a.letter for a in self.axes)


# --- the machine: limits from the generated kernels ------------------------------------------------

def _box_grid(geo, n):
    lo = (geo.r_range[0], geo.alpha_range[0], geo.beta_range[0])
    hi = (geo.r_range[1], geo.alpha_range[1], geo.beta_range[1])
    axes = [np.linspace(lo[i], hi[i], n[i]) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), np.array(lo), np.array(hi)


def _leg_extremes(geo, py):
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
                ax = [np.clip(np.linspace(best_x[i] - step[i], best_x[i] + step[i], 11), lo[i], hi[i]) for i in range(3)]
                y = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).reshape(-1, 3)
                qy = py.ik_x(y)[:, leg]
                j = int(np.argmax(sign * qy))
                if sign * qy[j] > sign * best:
                    best_x, best = y[j], float(qy[j])
                step = step / 5.0
            found.append((best, tuple(float(v) for v in best_x)))
        out.append((found[0][0], found[0][1], found[1][0], found[1][1]))
    return out


def _candidates(lo, hi):
    """The 27 points of each box whose coordinates are each the lower bound, the upper bound or
    the bound nearest to 0.  The box lies in the workspace exactly when all of them do: the
    constraints that are convex in p (r <= r_max, the alpha wedge, beta >= beta_min >= 0, ...)
    hold on a box when they hold at its corners, and those that are not (r >= r_min, and
    beta >= beta_min for beta_min < 0, beta <= beta_max for beta_max > 0) are least satisfied
    where |p| or sqrt(x^2 + z^2) is least on the face y = y_min or y = y_max, i.e. at the
    points clamped towards 0."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    near = np.clip(0.0, lo, hi)
    opts = np.stack([lo, hi, near], axis=-2)                      # (..., 3 choices, 3 coords)
    pick = np.array(np.meshgrid([0, 1, 2], [0, 1, 2], [0, 1, 2], indexing="ij")).reshape(3, -1).T
    return np.stack([opts[..., pick[:, k], k] for k in range(3)], axis=-1)   # (..., 27, 3)


def box_inside(py, lo, hi) -> np.ndarray:
    """True where the box [lo, hi] lies in the workspace (the generated ik_p says OK at the 27
    points of :func:`_candidates`)."""
    _, status = py.ik_p(_candidates(lo, hi), return_status=True)
    return np.all(status == 0, axis=-1)


def _largest_box(geo, py, centre):
    """The largest axis-aligned box found of the form [cx -+ X] x [cy -+ Y] x [z_lo, z_hi] with the
    home pose c at least HOME_CLEARANCE_MM inside it after the margin and the rounding: a grid
    over z_lo, z_hi and the aspect X : Y, bisection on the size for each, then the same on a
    finer grid around the best."""
    # z is least at r_min and the largest |alpha|, |beta| (all below 90 deg)
    z_floor = geo.r_range[0] * min(math.cos(a) for a in geo.alpha_range) * min(math.cos(b) for b in geo.beta_range)
    z_ceil = geo.r_range[1]
    cx, cy, cz = centre
    keep = HOME_CLEARANCE_MM + AXIS_MARGIN_MM + AXIS_ROUND_MM    # the home pose stays inside after rounding
    z_below, z_above = cz - keep, cz + keep
    spans = ((z_floor, z_below), (z_above, z_ceil), (0.02, math.pi / 2 - 0.02))
    best = None
    for _ in range(2):
        zl = np.linspace(spans[0][0], spans[0][1], BOX_GRID_Z)
        zh = np.linspace(spans[1][0], spans[1][1], BOX_GRID_Z)
        th = np.linspace(spans[2][0], spans[2][1], BOX_GRID_ASPECT)
        ZL, ZH, TH = (g.ravel() for g in np.meshgrid(zl, zh, th, indexing="ij"))

        def box(s):
            X, Y = s * np.cos(TH), s * np.sin(TH)
            return (np.stack([cx - X, cy - Y, ZL], axis=-1), np.stack([cx + X, cy + Y, ZH], axis=-1))

        a, b = np.zeros_like(ZL), np.full_like(ZL, 2.0 * z_ceil)
        for _ in range(BOX_BISECTIONS):
            m = 0.5 * (a + b)
            ok = box_inside(py, *box(m))
            a, b = np.where(ok, m, a), np.where(ok, b, m)
        lo, hi = box(a)
        vol = np.prod(hi - lo, axis=-1)
        k = int(np.argmax(vol))
        if best is None or vol[k] > best[0]:
            best = (float(vol[k]), lo[k].copy(), hi[k].copy(), ZL[k], ZH[k], TH[k])
        _, _, _, zl_k, zh_k, th_k = best
        dzl = (spans[0][1] - spans[0][0]) / (BOX_GRID_Z - 1)
        dzh = (spans[1][1] - spans[1][0]) / (BOX_GRID_Z - 1)
        dth = (spans[2][1] - spans[2][0]) / (BOX_GRID_ASPECT - 1)
        spans = ((max(z_floor, zl_k - dzl), min(z_below, zl_k + dzl)), (max(z_above, zh_k - dzh), min(z_ceil, zh_k + dzh)),
                 (max(0.02, th_k - dth), min(math.pi / 2 - 0.02, th_k + dth)))
    return best[1], best[2]


def _inward(lo, hi):
    lo = np.ceil((np.asarray(lo) + AXIS_MARGIN_MM) / AXIS_ROUND_MM) * AXIS_ROUND_MM
    hi = np.floor((np.asarray(hi) - AXIS_MARGIN_MM) / AXIS_ROUND_MM) * AXIS_ROUND_MM
    return lo + 0.0, hi + 0.0        # + 0.0: no negative zeros in the files


def _ceil_to(v, unit):
    return math.ceil(v / unit) * unit


def machine(geo, py) -> Machine:
    """Joints, axes and home of the simulation configuration, from the generated Python
    kernels ``py`` of the geometry ``geo``."""
    home = tuple(float(v) for v in dk_newton.centre(geo))
    q_home, st = py.ik_p(np.array(home), return_status=True)
    if int(st) != 0:
        raise UsageError(f"geometry '{geo.name}': the workspace centre {home} is not inside the workspace")
    box_lo, box_hi = _largest_box(geo, py, home)
    lo, hi = _inward(box_lo, box_hi)
    inside = box_inside(py, lo - AXIS_CHECK_MM, hi + AXIS_CHECK_MM)
    if not (inside and np.all(lo + HOME_CLEARANCE_MM <= home) and np.all(np.array(home) <= hi - HOME_CLEARANCE_MM)):
        raise UsageError(f"geometry '{geo.name}': no axis box with {AXIS_MARGIN_MM} mm margin fits around the home pose")

    # joint speed: |dq_i/dt| <= |row i of J^-1| |v|; the rows' largest norm over the box
    x, _, _ = _box_grid(geo, (11, 21, 21))
    rows = np.linalg.norm(py.jinv(py.p_of_x(x)), axis=-1).max(axis=0)
    extremes = _leg_extremes(geo, py)
    joints = []
    for i, (qmin, xmin, qmax, xmax) in enumerate(extremes):
        joints.append(Joint(
            number=i, name=f"leg {i + 1} length q{i + 1}", kind="LINEAR",
            min_limit=math.floor((qmin - JOINT_MARGIN_MM) * 1000.0) / 1000.0,
            max_limit=math.ceil((qmax + JOINT_MARGIN_MM) * 1000.0) / 1000.0,
            home=float(q_home[i]),
            max_velocity=_ceil_to(1.2 * SIM_VELOCITY * rows[i], 10.0),
            max_acceleration=_ceil_to(1.2 * SIM_ACCELERATION * rows[i], 100.0),
            extremes=(qmin, _deg(xmin), qmax, _deg(xmax))))
    axes = tuple(Axis(letter, float(lo[k]), float(hi[k]), home[k]) for k, letter in enumerate("XYZ"))
    x_home = py.x_of_p(np.array(home))
    return Machine(tuple(joints), axes, home, _deg(x_home), SIM_VELOCITY, SIM_ACCELERATION)


def _deg(x):
    return (float(x[0]), math.degrees(float(x[1])), math.degrees(float(x[2])))


# --- rendering ------------------------------------------------------------------------------------

def _num(v: float, digits: int = 3) -> str:
    """A limit for the INI file: fixed decimals, no negative zero."""
    text = f"{v:.{digits}f}"
    return text.lstrip("-") if float(text) == 0.0 else text


def _exact(v: float) -> str:
    """A value read back exactly (shortest repr)."""
    return repr(float(v) + 0.0)


def render(ctx: RenderContext) -> dict[str, bytes]:
    """Every file of ``linuxcnc/``: the module and the configuration, on the C backend's kernels
    (copied beside the module unchanged), with limits computed by the Python backend's module."""
    with tempfile.TemporaryDirectory(prefix="derive-linuxcnc-") as tmp:
        path = Path(tmp) / f"{ctx.geo.name}.py"
        path.write_text(python.render(ctx)[f"python/{ctx.geo.name}.py"], encoding="utf-8")
        kernels = runtime.import_python(path)
    files = folder(ctx.geo, {k: as_bytes(v) for k, v in c.render(ctx).items()}, kernels, ctx.template_context([]))
    return {f"{FOLDER}/{rel}": data for rel, data in files.items()}


def folder(geo, c_files: dict[str, bytes], kernels, banner: dict) -> dict[str, bytes]:
    """The files of the folder, from the generated C (``c_files``) and Python module (``kernels``)."""
    name = geo.name
    header, source = f"c/{name}.h", f"c/{name}.c"
    mach = machine(geo, kernels)
    env = environment()
    ctx = dict(banner, machine=mach, num=_num, exact=_exact,
               module=f"{name}kins", max_iter=FORWARD_MAX_ITER,
               servo_period=SIM_SERVO_PERIOD_NS, joint_margin=JOINT_MARGIN_MM, axis_margin=AXIS_MARGIN_MM,
               axis_round=AXIS_ROUND_MM, axis_check=AXIS_CHECK_MM, home_clearance=HOME_CLEARANCE_MM,
               c_sha={p: hashlib.sha256(c_files[p]).hexdigest() for p in (header, source)})
    files: dict[str, bytes] = {
        f"{name}.h": c_files[header],
        f"{name}.c": c_files[source],
    }
    for template, target in (("kins.c.j2", f"{name}kins.c"), ("machine.ini.j2", f"{name}.ini"),
                             ("machine.hal.j2", f"{name}.hal"), ("tool.tbl.j2", f"{name}.tbl"),
                             ("machine.var.j2", f"{name}.var"), ("README.md.j2", "README.md")):
        files[target] = as_bytes(env.get_template(f"{TEMPLATES}/{template}").render(**ctx))
    manifest = {
        "made_by": MARKER,
        "generator": f"derive {__version__}",
        "geometry": {"name": name, "sha256": geo.sha256, "file": ctx["geometry_file"]},
        "kernels": {p: ctx["c_sha"][p] for p in (header, source)},
        "files": {p: hashlib.sha256(t).hexdigest() for p, t in sorted(files.items())},
    }
    files[MANIFEST] = as_bytes(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return files
