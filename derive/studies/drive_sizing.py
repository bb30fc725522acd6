"""Drive sizing: a motion (:mod:`.motion`) through the generated ``inverse_dynamics``, the efforts'
peaks, RMS values, speeds and powers per actuator, and maps of the holding and accelerating forces
over the workspace; ``python -m derive dynamics`` writes them into ``OUT/dynamics/``.

Per actuator (legs q1..q3: N, mm/s, W; wrist theta1..thetan: N m, deg/s, W):

* peak = max_k |effort_k|; rms = sqrt(integral of effort^2 dt / duration), the trapezoidal rule
  over the samples (uneven t weighted by time);
* peak_speed = max_k |rate_k|: the legs' q_dot = J^-1 p_dot (generated ``jinv``), the wrist's
  theta_dot;
* peak_power = max_k |effort_k rate_k| (W; delivered or absorbed).

The maps (``--map``), at rest over (alpha, beta) at the radii of :func:`derive.analysis.map_radii`,
the wrist at its limits' middle: the gravity holding forces f_g (``gravity_forces``), and for an
acceleration bound A the largest leg force over every platform acceleration of norm A, wrist
accelerations zero.  At rest the leg forces are affine in the acceleration, f = f_g + F a (friction
vanishes at zero rate, sign(0) = 0), so over |a| = A leg i's worst is exactly |f_g,i| + A |F_i|
(F_i the row of F, a parallel to +-F_i); F is found column by column as
inverse_dynamics(s, 0, 1 m/s^2 e_k) - f_g.  The map shows max_i of it.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..conventions.status import Status
from ..conventions.status import name as status_name
from ..output import MARKER
from .motion import Impossible, Motion, wrist_rest

FOLDER = "dynamics"
MAP_N = 41  # grid values of alpha and of beta
DEFAULT_ACCEL = 10.0  # m/s^2
MM_PER_M = 1000.0
REFUSED = (Status.INVALID_INPUT, Status.SINGULAR)


def actuator_names(n: int) -> list[str]:
    return ["q1", "q2", "q3"] + [f"theta{j + 1}" for j in range(n)]


@dataclass
class Sizing:
    motion: Motion
    tau: np.ndarray  # (K, DOF) N (legs), N m (wrist)
    rates: np.ndarray  # (K, DOF) mm/s (legs), rad/s (wrist)
    power: np.ndarray  # (K, DOF) W
    status: np.ndarray  # (K,) inverse_dynamics' statuses
    warnings: list

    @property
    def names(self) -> list[str]:
        return actuator_names(self.tau.shape[1] - 3)


def efforts(module, motion: Motion) -> Sizing:
    """The efforts of ``motion`` by the generated inverse_dynamics; Impossible at the first sample
    it refuses (non-finite, or J^-1 singular)."""
    m = motion
    tau, status = module.inverse_dynamics(m.s, m.s_dot, m.s_ddot, return_status=True)
    refused = np.flatnonzero(np.isin(status, REFUSED))
    if refused.size:
        k = int(refused[0])
        raise Impossible(
            f"inverse_dynamics refuses sample {k + 1} (t = {m.t[k]:g} s, s = {_vec(m.s[k])}): "
            f"status {status_name(int(status[k]))} ({refused.size} of {len(m.t)} samples refused)"
        )
    broken = np.flatnonzero(~np.all(np.isfinite(tau), axis=-1))
    if broken.size:
        k = int(broken[0])
        raise Impossible(
            f"inverse_dynamics gives no finite efforts at sample {k + 1} (t = {m.t[k]:g} s, s = {_vec(m.s[k])})"
        )
    jinv = module.jinv(m.s[:, :3])
    q_dot = np.einsum("kij,kj->ki", jinv, m.s_dot[:, :3])
    rates = np.concatenate([q_dot, m.s_dot[:, 3:]], -1)
    power = np.concatenate([tau[:, :3] * q_dot / MM_PER_M, tau[:, 3:] * m.s_dot[:, 3:]], -1)
    warnings = list(m.warnings)
    outside = np.flatnonzero(status == Status.OUTSIDE_WORKSPACE)
    if outside.size:
        warnings.append(
            f"{outside.size} samples outside the workspace box or a wrist limit, first at t = "
            f"{m.t[outside[0]]:g} s (efforts computed all the same)"
        )
    return Sizing(m, tau, rates, power, status, warnings)


def rms(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """sqrt(integral y^2 dt / duration) per column, by the trapezoidal rule."""
    sq = y * y
    area = np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(t)[:, None], axis=0)
    return np.sqrt(area / (t[-1] - t[0]))


def summary(sizing: Sizing, geo) -> dict:
    """The --json document: per actuator the peak and RMS effort, peak speed and peak power."""
    t, tau = sizing.motion.t, sizing.tau
    peak, root = np.max(np.abs(tau), axis=0), rms(t, tau)
    speed, power = np.max(np.abs(sizing.rates), axis=0), np.max(np.abs(sizing.power), axis=0)
    actuators = []
    for j, name in enumerate(sizing.names):
        leg = j < 3
        actuators.append(
            {
                "name": name,
                "unit": "N" if leg else "N m",
                "peak": float(peak[j]),
                "rms": float(root[j]),
                "peak_speed": float(speed[j] if leg else math.degrees(speed[j])),
                "peak_power": float(power[j]),
            }
        )
    return {"geometry": geo.name, "samples": int(len(t)), "actuators": actuators}


def text(doc: dict, sizing: Sizing, folder: Path, files: list[str]) -> str:
    m = sizing.motion
    lines = [
        f"drive sizing of '{doc['geometry']}': {m.source}",
        f"  {doc['samples']} samples over {m.t[-1] - m.t[0]:.6g} s; rates and accelerations: {m.method}",
        f"  {'actuator':9s} {'peak effort':>14s} {'rms effort':>14s} {'peak speed':>16s} {'peak power':>12s}",
    ]
    for a in doc["actuators"]:
        speed_unit = "mm/s" if a["unit"] == "N" else "deg/s"
        lines.append(
            f"  {a['name']:9s} {a['peak']:10.6g} {a['unit']:3s} {a['rms']:10.6g} {a['unit']:3s} "
            f"{a['peak_speed']:10.6g} {speed_unit:5s} {a['peak_power']:10.6g} W"
        )
    lines.append(f"  wrote {folder}/: {', '.join(files)}")
    return "\n".join(lines)


# --- the maps ----------------------------------------------------------------------------------


def maps(module, geo, accel: float, n: int = MAP_N) -> dict:
    """At rest over (alpha, beta) at the map radii (axis 0: r, 1: alpha, 2: beta): the gravity
    holding forces of the legs (N) and the largest leg force for platform accelerations of norm
    ``accel`` (m/s^2) in any direction."""
    from . import manipulability as analysis

    radii = np.array(analysis.map_radii(geo))
    x, al, be = analysis.grid_x(geo, radii, n, n)
    p = module.p_of_x(x)
    s = np.concatenate([p, np.broadcast_to(wrist_rest(geo), p.shape[:-1] + (len(geo.wrist or ()),))], -1)
    zero = np.zeros_like(s)
    held, status = module.gravity_forces(s, return_status=True)
    columns = []
    for k in range(3):
        unit = zero.copy()
        unit[..., k] = MM_PER_M  # 1 m/s^2 along axis k
        tau, st = module.inverse_dynamics(s, zero, unit, return_status=True)
        status = np.maximum(status, st)
        columns.append(tau[..., :3] - held[..., :3])
    refused = np.argwhere(np.isin(status, REFUSED))
    if refused.size:
        i = tuple(refused[0])
        raise Impossible(
            f"--map: the kernels refuse the pose p = {_vec(p[i])} mm of the map grid: status "
            f"{status_name(int(status[i]))}"
        )
    F = np.stack(columns, axis=-1)  # (..., leg i, axis k): N per m/s^2
    worst = np.abs(held[..., :3]) + accel * np.linalg.norm(F, axis=-1)
    return {
        "r": radii,
        "alpha": al,
        "beta": be,
        "f1": held[..., 0],
        "f2": held[..., 1],
        "f3": held[..., 2],
        "worst": np.max(worst, axis=-1),
        "accel": accel,
    }


def map_extremes(d: dict) -> dict:
    held = np.stack([d["f1"], d["f2"], d["f3"]])
    return {
        "accel_m_s2": d["accel"],
        "radii_mm": [float(r) for r in d["r"]],
        "grid": int(len(d["alpha"])),
        "holding_force_max_abs_N": float(np.max(np.abs(held))),
        "largest_leg_force_N": float(np.max(d["worst"])),
    }


def map_pngs(d: dict) -> dict[str, bytes]:
    from . import figures

    plt = figures.pyplot_agg()
    rows = (("f1", "f1 holding (N)"), ("f2", "f2 holding (N)"), ("f3", "f3 holding (N)"))
    return {
        "map_gravity.png": figures.map_grid(plt, d, rows, "Gravity holding forces of the legs, at rest"),
        "map_accel.png": figures.map_grid(
            plt,
            d,
            (("worst", f"largest |f_i| (N), |a| = {d['accel']:g} m/s^2"),),
            f"Largest leg force at rest for any platform acceleration of norm {d['accel']:g} m/s^2",
        ),
    }


# --- the files ---------------------------------------------------------------------------------


def series_csv(sizing: Sizing) -> str:
    m, names = sizing.motion, sizing.names
    state = ["x", "y", "z"] + names[3:]
    head = (
        ["t"]
        + state
        + [f"{c}_dot" for c in state]
        + [f"{c}_ddot" for c in state]
        + [f"effort_{c}" for c in names]
        + [f"rate_{c}" for c in names]
        + [f"power_{c}" for c in names]
        + ["status"]
    )
    table = np.column_stack([m.t, m.s, m.s_dot, m.s_ddot, sizing.tau, sizing.rates, sizing.power, sizing.status])
    buf = io.StringIO()
    buf.write(",".join(head) + "\n")
    np.savetxt(buf, table, delimiter=",", fmt="%.17g")
    return buf.getvalue()


def efforts_png(sizing: Sizing, geo) -> bytes:
    from . import figures

    plt = figures.pyplot_agg()
    t, names, n = sizing.motion.t, sizing.names, sizing.tau.shape[1] - 3
    panels = 3 if n else 2
    fig, ax = plt.subplots(panels, 1, figsize=(7.5, 2.8 * panels), sharex=True, layout="constrained")
    for j in range(3):
        ax[0].plot(t, sizing.tau[:, j], label=names[j])
    ax[0].set_ylabel("leg force (N)")
    if n:
        for j in range(3, 3 + n):
            ax[1].plot(t, sizing.tau[:, j], label=names[j])
        ax[1].set_ylabel("wrist torque (N m)")
    for j, name in enumerate(names):
        ax[-1].plot(t, sizing.power[:, j], label=name, ls="-" if j < 3 else "--")
    ax[-1].set_ylabel("power (W)")
    ax[-1].set_xlabel("t (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=7)
    fig.suptitle(f"efforts of '{geo.name}' over {Path(sizing.motion.source).name}", fontsize=9)
    return figures.png_bytes(fig)


def tree(sizing: Sizing, geo, doc: dict, map_data: dict | None) -> dict[str, str | bytes]:
    """Every file of OUT/dynamics/, its manifest last."""
    report = dict(
        doc,
        source=sizing.motion.source,
        method=sizing.motion.method,
        warnings=sizing.warnings,
        statuses={Status(v).name: int(np.sum(sizing.status == v)) for v in np.unique(sizing.status)},
    )
    files: dict[str, str | bytes] = {"series.csv": series_csv(sizing), "efforts.png": efforts_png(sizing, geo)}
    if map_data is not None:
        files.update(map_pngs(map_data))
        report["maps"] = map_extremes(map_data)
    files["summary.json"] = json.dumps(report, indent=2, sort_keys=True) + "\n"
    sha = {k: hashlib.sha256(v if isinstance(v, bytes) else v.encode()).hexdigest() for k, v in sorted(files.items())}
    files["manifest.json"] = (
        json.dumps(
            {
                "made_by": MARKER,
                "command": "dynamics",
                "geometry": geo.name,
                "geometry_sha256": geo.sha256,
                "files": sha,
            },
            indent=2,
            sort_keys=True,
        )
        + "\n"
    )
    return files


def _vec(v, digits: int = 6) -> str:
    return "[" + ", ".join(f"{c:.{digits}g}" for c in v) + "]"
