"""The CLDK algorithm of Section 4 run over a joint trajectory: `python -m derive simulate`.

The default on the paper's robot (:func:`derive.paper.equations.is_paper_geometry`) is the case study as
printed: q_d(t) the cubics for 0 <= t <= 2 s and the constant [891, 838, 1337] mm for t > 2 s,
p0 = [0, 0, 1479.6] mm, K = 500 I (printed as "diag{500, 500}", with two entries for a 3x3
gain), explicit Euler at dt = 1 ms to t = 4 s.

On any other robot the printed trajectory means nothing (its leg lengths are the HP1's, and its
start pose need not even lie in the other workspace), so the default is the case study mapped
into that robot's workspace (:func:`mapped_case_study`): the paper's start pose [0, 0, 1479.6]
mm and the pose where its cubics end (q_d(2 s) = [892, 840, 1336] mm on the HP1, CASE_END_X)
are both taken at the same place relative to the workspace (the rule in :mod:`derive.paper.equations`),
and q_d moves between their leg lengths with the rest-to-rest cubic the printed coefficients
round (q_d(t) = q_0 + (q_1 - q_0)(3 s^2 - 2 s^3), s = t / (2 s)), then holds q_1; p0 = the
mapped start pose, so that q_d(0) = q(p0).  Same gain, step and duration.  With
``--trajectory`` and no ``--p0`` on another robot the start pose is solved from q_d(0) (dk).
Each step is one call of the generated kernel (``cldk_step_inverse``, eq. (20), or
``cldk_step_transpose``, eq. (22)); the C backend runs the whole loop in one call of a driver
compiled next to the generated C (see :mod:`derive.runtime`).

Row k of the result holds t_k = k dt, the pose p_k and the v_k and e_k that the step computes
from p_k before updating it, for k = 0 .. t_end/dt.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import output, runtime
from ..conventions import ranges
from ..conventions.errors import UsageError
from ..conventions.status import DEFINED, Status
from ..conventions.status import name as status_name
from ..paper import equations as paper

# --- the case study as printed (Section 4) -----------------------------------------------
CASE_CUBICS = np.array(
    [
        [152.0, -456.0, 0.0, 1500.0],  # q_d,i(t) = c3 t^3 + c2 t^2 + c1 t + c0, mm
        [165.0, -495.0, 0.0, 1500.0],
        [41.0, -123.0, 0.0, 1500.0],
    ]
)
CASE_SWITCH = 2.0  # s: the cubics hold for 0 <= t <= 2
CASE_HOLD = np.array([891.0, 838.0, 1337.0])  # mm, for t > 2
CASE_P0 = np.array([0.0, 0.0, 1479.6])  # mm, "corresponding to q = [1500 1500 1500]"
CASE_GAIN, CASE_DT, CASE_T_END = 500.0, 1e-3, 4.0  # 1/s, s, s
# The pose where the printed cubics end, q_d(2 s) = [892, 840, 1336] mm, on the paper's robot, as
# x = (r, alpha, beta) (mm, rad; alpha = 58.44 deg, beta = 59.57 deg): dk_newton on the generated
# kernels of the HP1 (tests/test_direct_kinematics.py checks q(x) against the cubics' end).
CASE_END_X = (1000.5211833266715, 1.0199745991329623, 1.0397361234319409)

# A step of q_d that its velocity does not explain by more than this is reported as a jump (mm).
JUMP_TOL = 1e-2
CONVERGED = 1e-3  # mm: "below 1 um"
PNG_SOFTWARE = f"{output.MARKER} simulate"  # the PNG's Software text: how a later run knows its plot
CSV_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "e1", "e2", "e3", "e_norm")


@dataclass
class Trajectory:
    t: np.ndarray  # (n,) s
    qd: np.ndarray  # (n, 3) mm
    qd_dot: np.ndarray  # (n, 3) mm/s
    source: str
    qd_ddot: np.ndarray | None = None  # (n, 3) mm/s^2 where known exactly (the case studies' cubics)


@dataclass
class Run:
    law: str
    backend: str
    gain: float
    dt: float
    trajectory: Trajectory
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    e: np.ndarray
    status: np.ndarray
    rows: int  # rows computed; < len(t) when a step failed
    warnings: list = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return self.rows == len(self.trajectory.t)

    @property
    def e_norm(self) -> np.ndarray:
        return np.linalg.norm(self.e[: self.rows], axis=-1)


def sample_times(dt: float, t_end: float) -> np.ndarray:
    if not (math.isfinite(dt) and dt > 0):
        raise UsageError(f"--dt: must be > 0 s, got {dt}")
    if not (math.isfinite(t_end) and t_end >= 0):
        raise UsageError(f"--t-end: must be >= 0 s, got {t_end}")
    ranges.check(dt, "dt", "--dt")
    ranges.check(t_end, "t_end", "--t-end")
    n = round(t_end / dt)
    if n + 1 > ranges.MAX_STEPS:
        raise UsageError(f"--t-end: {t_end} s at --dt {dt} s is {n + 1} samples, more than {ranges.MAX_STEPS}")
    if abs(n * dt - t_end) > 1e-9 * max(1.0, t_end):
        raise UsageError(f"--t-end: {t_end} s is not a whole number of steps of --dt {dt} s")
    return np.arange(n + 1) * dt


def case_study(t: np.ndarray) -> Trajectory:
    """q_d and its first two derivatives at the times t, as printed."""
    c = CASE_CUBICS
    cubic = np.stack([((c[i, 0] * t + c[i, 1]) * t + c[i, 2]) * t + c[i, 3] for i in range(3)], axis=-1)
    slope = np.stack([(3 * c[i, 0] * t + 2 * c[i, 1]) * t + c[i, 2] for i in range(3)], axis=-1)
    curve = np.stack([6 * c[i, 0] * t + 2 * c[i, 1] for i in range(3)], axis=-1)
    late = (t > CASE_SWITCH)[:, None]
    return Trajectory(
        t, np.where(late, CASE_HOLD, cubic), np.where(late, 0.0, slope), "paper case study", np.where(late, 0.0, curve)
    )


def mapped_case_study(module, geo, t: np.ndarray) -> tuple[Trajectory, np.ndarray, np.ndarray]:
    """The case study taken into another robot's workspace (see the module's docstring), at the
    times t, through that robot's generated kernels ``module``: (q_d, start pose, end pose)."""
    p0 = paper.map_pose(geo, CASE_P0)
    p1 = paper.p_of(paper.map_x(geo, CASE_END_X))
    q, status = module.ik_p(np.stack([p0, p1]), return_status=True)
    if np.any(status != Status.OK):
        raise RuntimeError(
            f"the mapped case study's poses {vec_text(p0)}, {vec_text(p1)} mm are not inside the "
            f"workspace of '{geo.name}' (status {[status_name(v) for v in status]})"
        )
    s = np.clip(t / CASE_SWITCH, 0.0, 1.0)
    shape = (3.0 - 2.0 * s) * s * s
    slope = 6.0 * (1.0 - s) * s / CASE_SWITCH
    curve = np.where(t <= CASE_SWITCH, (6.0 - 12.0 * s) / CASE_SWITCH**2, 0.0)
    dq = q[1] - q[0]
    traj = Trajectory(
        t,
        q[0] + shape[:, None] * dq,
        slope[:, None] * dq,
        f"the paper's case study mapped into the workspace of '{geo.name}'",
        curve[:, None] * dq,
    )
    return traj, p0, p1


def load_trajectory(path: Path, dt: float, t_end: float | None) -> Trajectory:
    """A logged joint trajectory (CSV with a header t,q1,q2,q3[,qd1,qd2,qd3]; s, mm, mm/s),
    sampled at k dt by linear interpolation; velocities differentiated when absent."""
    rows = _csv_rows(path)
    header = [h.strip() for h in rows[0]]
    cols = _trajectory_columns(header, path)
    idx = [header.index(c) for c in cols]
    data = [
        _logged_sample(row, idx, cols, f"{path} line {line}")
        for line, row in enumerate(rows[1:], start=2)
        if row and not all(not c.strip() for c in row)
    ]
    if len(data) < 2:
        raise UsageError(f"--trajectory: {path}: needs at least two samples")
    data = np.array(data)
    tl = data[:, 0]
    if np.any(np.diff(tl) <= 0):
        raise UsageError(f"--trajectory: {path}: column t must increase strictly")
    if np.any(data[:, 1:4] <= 0):
        raise UsageError(f"--trajectory: {path}: leg lengths q1..q3 must be > 0 mm")
    span = tl[-1] - tl[0]
    t_end = span if t_end is None else t_end
    if t_end > span * (1 + 1e-12):
        raise UsageError(f"--t-end: {t_end} s runs past the end of {path} ({span:g} s of data)")
    t = sample_times(dt, t_end)
    if len(t) > 1 and t[-1] > span:  # rounding of the last sample
        t[-1] = span
    q = data[:, 1:4]
    v = data[:, 4:7] if data.shape[1] == 7 else np.gradient(q, tl, axis=0)
    ts = tl[0] + t
    qd = np.stack([np.interp(ts, tl, q[:, i]) for i in range(3)], axis=-1)
    qdd = np.stack([np.interp(ts, tl, v[:, i]) for i in range(3)], axis=-1)
    return Trajectory(t, qd, qdd, str(path))


def _csv_rows(path: Path) -> list:
    """The log's rows; an unreadable or empty file refused in one line."""
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise UsageError(f"--trajectory: cannot read {path}: {exc.strerror}") from None
    if not rows:
        raise UsageError(f"--trajectory: {path} is empty")
    return rows


def _trajectory_columns(header: list, path: Path) -> list:
    """The columns read, t,q1,q2,q3 and qd1,qd2,qd3 when the log has all three (a part is refused)."""
    need, optional = ["t", "q1", "q2", "q3"], ["qd1", "qd2", "qd3"]
    missing = [c for c in need if c not in header]
    if missing:
        raise UsageError(f"--trajectory: {path}: missing column(s) {', '.join(missing)} (header: {','.join(header)})")
    has_v = [c in header for c in optional]
    if any(has_v) and not all(has_v):
        raise UsageError(f"--trajectory: {path}: give all of qd1,qd2,qd3 or none")
    return need + (optional if all(has_v) else [])


def _logged_sample(row: list, idx: list, cols: list, where: str) -> list:
    """One row's values in the order of ``cols``, each a finite number in its range (``where`` names
    the file and line in the message)."""
    try:
        vals = [float(row[i]) for i in idx]
    except (ValueError, IndexError):
        raise UsageError(f"--trajectory: {where}: expected numbers in {','.join(cols)}") from None
    if not all(math.isfinite(v) for v in vals):
        raise UsageError(f"--trajectory: {where}: values must be finite")
    for name, v in zip(cols, vals):
        if name != "t" and v <= 0 and not name.startswith("qd"):
            continue  # the message below names the leg lengths' rule
        ranges.check(
            v,
            "log_time" if name == "t" else "speed" if name.startswith("qd") else "length",
            f"--trajectory: {where}: {name}",
        )
    return vals


# --- running ----------------------------------------------------------------------------


def python_run(module, law: str, p0, traj: Trajectory, K, dt: float):
    """The run through the generated Python kernels, one call per step."""
    step = getattr(module, f"cldk_step_{law}")
    n = len(traj.t)
    p, v, e = (np.full((n, 3), np.nan) for _ in range(3))
    status = np.full(n, -1, dtype=np.int8)
    cur = np.array(p0, dtype=np.float64)
    for k in range(n):
        p[k] = cur
        nxt, v[k], e[k], st = step(cur, traj.qd[k], traj.qd_dot[k], K, dt, return_status=True)
        status[k] = int(st)
        if status[k] not in (0, 1):
            return k, p, v, e, status
        cur = nxt
    return n, p, v, e, status


def simulate(
    traj: Trajectory, p0, gain: float, law: str, backend: str, generated: Path, name: str, module=None, c=None
) -> Run:
    K = gain * np.eye(3)
    dt = float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else CASE_DT
    if backend == "c":
        c = c or runtime.load_c(generated, name)
        rows, p, v, e, status = c.cldk_run(law, p0, traj.qd, traj.qd_dot, K, dt)
    else:
        module = module or runtime.load_python(generated, name)
        rows, p, v, e, status = python_run(module, law, p0, traj, K, dt)
    return Run(law, backend, gain, dt, traj, traj.t, p, v, e, status, rows)


# --- what the run reveals ---------------------------------------------------------------


def impossible(traj: Trajectory, geo) -> str | None:
    """One line when some set-point q_d(t_k) belongs to no pose (derive.geometry.unassemblable, on
    the legs q_d + o): how many, and the first, with the reason; None when all pass that test."""
    from ..geometry import assembly_problem, unassemblable

    legs = traj.qd + np.array(geo.leg_offsets)
    bad = np.flatnonzero(unassemblable(geo, legs))
    if not bad.size:
        return None
    k = bad[0]
    return (
        f"q_d is impossible at {bad.size} of {len(traj.t)} samples, first at t = {traj.t[k]:.6g} s "
        f"(q_d = {vec_text(traj.qd[k])} mm): {assembly_problem(geo, legs[k])}; nothing was simulated"
    )


def jumps(traj: Trajectory, tol: float = JUMP_TOL):
    """Steps where q_d moves by more than its velocity explains (trapezoidal rule), in mm."""
    if len(traj.t) < 2:
        return []
    dt = np.diff(traj.t)[:, None]
    mismatch = np.diff(traj.qd, axis=0) - 0.5 * dt * (traj.qd_dot[1:] + traj.qd_dot[:-1])
    worst = np.max(np.abs(mismatch), axis=-1)
    return [(k, np.diff(traj.qd, axis=0)[k]) for k in np.flatnonzero(worst > tol)]


def conditioning(module, p: np.ndarray) -> np.ndarray:
    """cond_2(J^-1) at each pose (inf where undefined)."""
    jinv = module.jinv(p)
    with np.errstate(all="ignore"):
        out = np.linalg.cond(np.nan_to_num(jinv, nan=0.0))
    return np.where(np.all(np.isfinite(jinv), axis=(-2, -1)), out, np.inf)


def workspace_worst_conditioning(module, n: int = 21) -> float:
    """The largest cond_2(J^-1) over a grid of the workspace box (its design envelope)."""
    g = module.GEOMETRY
    r = np.linspace(*g["r"], n)
    al = np.radians(np.linspace(*g["alpha_deg"], n))
    be = np.radians(np.linspace(*g["beta_deg"], n))
    x = np.stack(np.meshgrid(r, al, be, indexing="ij"), axis=-1).reshape(-1, 3)
    return float(np.max(conditioning(module, module.p_of_x(x))))


def diagnose(run: Run, module) -> list[str]:
    """The warnings of a run: workspace exits, q_d jumps, conditioning worse than the workspace's."""
    out = []
    n = run.rows
    t = run.t
    outside = np.flatnonzero(run.status[:n] == Status.OUTSIDE_WORKSPACE)
    if outside.size:
        k = outside[0]
        out.append(
            f"the estimate is outside the workspace at {outside.size} of {n} steps, "
            f"first at t = {t[k]:.6g} s (p = {vec_text(run.p[k])} mm)"
        )
    found = jumps(run.trajectory)
    if found:  # one line however many: the largest, the count and the first
        k, dq = max(found, key=lambda f: float(np.max(np.abs(f[1]))))
        more = (
            f"; the largest of {len(found)} such steps, the first between t = {t[found[0][0]]:.6g} s and "
            f"{t[found[0][0] + 1]:.6g} s"
            if len(found) > 1
            else ""
        )
        out.append(
            f"q_d jumps by {vec_text(dq)} mm between t = {t[k]:.6g} s and {t[k + 1]:.6g} s "
            f"(more than its velocity explains; the tracking error jumps with it){more}"
        )
    cond = conditioning(module, run.p[:n])
    limit = workspace_worst_conditioning(module)
    bad = np.flatnonzero(cond > limit)
    if bad.size:
        k = bad[0]
        out.append(
            f"cond(J^-1) reaches {np.max(cond):.4g} (worst on the workspace box: {limit:.4g}), "
            f"first above it at t = {t[k]:.6g} s"
        )
    if not run.complete:
        out.append(
            f"the run stopped at t = {t[n]:.6g} s: status {status_name(run.status[n])} at p = {vec_text(run.p[n])} mm"
        )
    return out


def summary(run: Run) -> dict:
    en = run.e_norm
    t = run.t[: run.rows]
    out = {
        "law": run.law,
        "backend": run.backend,
        "gain": run.gain,
        "dt": run.dt,
        "steps": int(run.rows),
        "complete": run.complete,
    }
    if run.rows == 0:
        return out
    out |= {
        "e_max": float(en.max()),
        "t_e_max": float(t[np.argmax(en)]),
        "e_final": float(en[-1]),
        "p_final": run.p[run.rows - 1].tolist(),
    }
    for when in (2.0, 4.0):
        k = int(round(when / run.dt))
        if k < run.rows:
            out[f"p_at_{when:g}s"] = run.p[k].tolist()
            out[f"e_at_{when:g}s"] = float(en[k])
    below = en < CONVERGED
    out["t_first_below_1um"] = float(t[np.argmax(below)]) if below.any() else None
    # from when on it stays below 1 um to the end of the run
    above = np.flatnonzero(~below)
    out["t_settled_below_1um"] = (
        float(t[0]) if above.size == 0 else float(t[above[-1] + 1]) if above[-1] + 1 < len(t) else None
    )
    return out


def is_our_csv(data: bytes) -> bool:
    return data.split(b"\n", 1)[0] == ",".join(CSV_COLUMNS).encode()


def is_our_png(data: bytes) -> bool:
    return PNG_SOFTWARE.encode() in data[:4096]


def write_csv(run: Run, path: Path) -> None:
    """The run as CSV (written only where no other file than an earlier run's stands)."""
    n = run.rows
    table = np.column_stack([run.t[:n], run.p[:n], run.v[:n], run.e[:n], run.e_norm])
    buf = io.StringIO()
    buf.write(",".join(CSV_COLUMNS) + "\n")
    np.savetxt(buf, table, delimiter=",", fmt="%.17g")
    output.write_file(path, buf.getvalue(), "--csv", is_our_csv)


def figure(run: Run, title: str | None = None):
    """Figs. 9 and 10 of the paper: position, velocity and tracking-error norm against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = run.rows
    t = run.t[:n]
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True, constrained_layout=True)
    for ax, data, label in ((axes[0], run.p[:n], "position (mm)"), (axes[1], run.v[:n], "velocity (mm/s)")):
        for i, comp in enumerate("xyz"):
            ax.plot(t, data[:, i], label=comp)
        ax.set_ylabel(label)
        ax.legend(loc="best")
        ax.grid(True, alpha=0.3)
    en = np.maximum(run.e_norm, 1e-16)
    axes[2].semilogy(t, en, color="k")
    axes[2].axhline(CONVERGED, color="gray", ls="--", lw=0.8, label="1 um")
    axes[2].set_ylabel("|e| (mm)")
    axes[2].set_xlabel("t (s)")
    axes[2].legend(loc="best")
    axes[2].grid(True, which="both", alpha=0.3)
    eq = "(20), v = J (qd_dot + K e)" if run.law == "inverse" else "(22), v = J^-T K e"
    fig.suptitle(title or f"CLDK with eq. {eq}, K = {run.gain:g} I, dt = {run.dt:g} s ({run.backend})")
    return fig


def plot(run: Run, path: Path, title: str | None = None) -> None:
    """Draw :func:`figure` into ``path`` (PNG; written only where no other file than an earlier
    plot of this command stands)."""
    import matplotlib.pyplot as plt

    output.check_file(path, "--plot", is_our_png)
    fig = figure(run, title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": PNG_SOFTWARE})
    plt.close(fig)
    output.write_file(path, buf.getvalue(), "--plot", is_our_png)


def vec_text(v, digits: int = 6) -> str:
    return "[" + ", ".join(f"{c:.{digits}g}" for c in v) + "]"


def solve_p0(traj: Trajectory, backend: str, module, c) -> tuple[np.ndarray, int]:
    """--p0 dk: the start-up pose from q_d(0) by the generated dk_newton (default seed)."""
    q0 = traj.qd[0]
    if backend == "c":
        status, p, iters = c.dk_newton(q0)
    else:
        p, iters, status = module.dk_newton(q0, return_status=True)
        status, iters = int(status), int(iters)
    if status not in DEFINED:
        raise RuntimeError(
            f"--p0 dk: dk_newton found no pose for q_d(0) = {vec_text(q0)} mm: status {status_name(status)}"
        )
    return np.asarray(p, dtype=np.float64), iters
