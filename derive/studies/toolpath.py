"""A five-axis tool path replayed through the generated ``tool_ik``: ``python -m derive simulate
--tool-path FILE.csv`` for a geometry with a ``[wrist]``.

The CSV has the header ``t,x,y,z`` (s, mm: the tool point in frame 0) followed either by
``r00,r01,r02,r10,r11,r12,r20,r21,r22`` (the tool's rotation, row-major) or by ``ax,ay,az`` (the
tool axis, any nonzero length).  With the axis alone the rotation is carried along the path with
the least twist (parallel transport: each row's frame is the previous one turned by the smallest
rotation taking the previous axis onto this one; the first is the smallest turn of frame 0's z
onto the first axis); a two-axis head ignores the turn about the tool axis anyway.

Each row is solved by tool_ik with ref = the previous row's joints (NULL for the first row, and
after a row without a solution), so the wrist stays on its branch and its angles unwind
continuously.  The report: the statuses, each joint's largest speed (legs mm/s, wrist deg/s, by
central differences in t), the wrist singularity distance s = |w_1 x v| / |v| along the path
(|sin theta_2| for the shipped wrists; SINGULAR where s <= 1e-10), each wrist joint's least
margin to its limits, and the legs' range.  ``--plot`` draws them against t, ``--csv`` writes the
joints row by row, ``--json`` prints the summary, ``--machine-plot`` draws the machine at the
first row with the path (:mod:`derive.studies.machine_figure`).
"""

from __future__ import annotations

import io
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import output, runtime
from ..conventions import ranges
from ..conventions.errors import EXIT_FAILED, EXIT_OK, UsageError
from ..conventions.status import DEFINED, Status
from . import machine_figure

ROTATION = ("r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22")
AXIS = ("ax", "ay", "az")
PNG_SOFTWARE = f"{output.MARKER} simulate --tool-path"
CSV_HEAD = "t,q1,q2,q3"


@dataclass
class ToolPath:
    t: np.ndarray  # (n,) s
    T: np.ndarray  # (n, 12) the targets: tool point, then the rotation row-major
    form: str  # "rotation" or "axis"
    source: str


def load(path: Path) -> ToolPath:
    """Read and validate a tool path CSV; UsageError names the problem (and the line)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"--tool-path {path}: cannot read it ({exc.strerror})") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise UsageError(f"--tool-path {path}: empty")
    head = [c.strip() for c in lines[0].split(",")]
    if head[:4] != ["t", "x", "y", "z"] or tuple(head[4:]) not in (ROTATION, AXIS):
        raise UsageError(
            f"--tool-path {path}: the header must be t,x,y,z then {','.join(ROTATION)} or "
            f"{','.join(AXIS)}; got {lines[0].strip()!r}"
        )
    rows = []
    for i, ln in enumerate(lines[1:], start=2):
        try:
            vals = [float(c) for c in ln.split(",")]
        except ValueError:
            raise UsageError(f"--tool-path {path}: row {i} is not a list of numbers: {ln.strip()!r}") from None
        if len(vals) != len(head) or not all(math.isfinite(v) for v in vals):
            raise UsageError(f"--tool-path {path}: row {i} needs {len(head)} finite numbers")
        for name, v in zip(head, vals):
            ranges.check(v, "log_time" if name == "t" else "path", f"--tool-path {path}: row {i}: {name}")
        rows.append(vals)
    if len(rows) < 2:
        raise UsageError(f"--tool-path {path}: at least two rows are needed (speeds are differences)")
    data = np.array(rows)
    t = data[:, 0]
    if not np.all(np.diff(t) > 0):
        raise UsageError(f"--tool-path {path}: t must increase from row to row")
    form = "rotation" if len(head) == 13 else "axis"
    if form == "rotation":
        R = data[:, 4:13]
    else:
        axis = data[:, 4:7]
        norm = np.linalg.norm(axis, axis=-1)
        if not np.all(norm > 0):
            raise UsageError(f"--tool-path {path}: row {int(np.argmin(norm)) + 2}: the tool axis is zero")
        R = transported_frames(axis / norm[:, None]).reshape(-1, 9)
    return ToolPath(t, np.concatenate([data[:, 1:4], R], -1), form, str(path))


def _smallest_turn(a, b):
    """The rotation of least angle taking the unit a onto the unit b (a half turn about an axis
    orthogonal to a when b = -a)."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1.0 + 1e-12:
        o = np.eye(3)[int(np.argmin(np.abs(a)))]
        k = np.cross(a, o)
        k /= np.linalg.norm(k)
        return 2.0 * np.outer(k, k) - np.eye(3)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def transported_frames(axes) -> np.ndarray:
    """Rotations (n, 3, 3) with third column the unit axes, twisting least along the path."""
    frames = [_smallest_turn(np.array([0.0, 0.0, 1.0]), axes[0])]
    for a, b in zip(axes[:-1], axes[1:]):
        frames.append(_smallest_turn(a, b) @ frames[-1])
    return np.array(frames)


@dataclass
class Replay:
    path: ToolPath
    joints: np.ndarray  # (n, N), NaN where no solution
    status: np.ndarray  # (n,)
    s: np.ndarray  # (n,) the wrist singularity distance at the joints returned
    backend: str


def solver(out: Path, geo, backend: str):
    """tool_ik(T, ref or None) -> (joints, status) of the generated code in ``out``."""
    if backend == "python":
        py = runtime.load_python(out, geo.name)
        return lambda T, ref: (lambda r: (np.asarray(r[0]), int(r[1])))(py.tool_ik(T, ref, return_status=True))
    from .. import kernels
    from ..model import parallel as model

    ks = kernels.build(model.derive(geo), names=("tool_ik",))
    c = runtime.load_c(out, geo.name, "double", ks)

    def call(T, ref):
        status, (joints,) = c.call("tool_ik", {"T": T, "ref": ref}, sentinel=float("nan"))
        return joints, int(status)

    return call


def replay(path: ToolPath, ik, geo, backend: str) -> Replay:
    """Solve every row with ref = the last row that had a solution."""
    n, N = len(path.t), 3 + len(geo.wrist)
    joints, status = np.full((n, N), np.nan), np.zeros(n, dtype=np.int8)
    ref = None
    for i in range(n):
        j, st = ik(path.T[i], ref)
        status[i] = st
        if st in DEFINED or st == Status.SINGULAR:
            joints[i], ref = j, j
    return Replay(path, joints, status, singularity_distance(geo, joints), backend)


def singularity_distance(geo, joints) -> np.ndarray:
    """s at each row (joints in rad): the sine of the angle between the first wrist axis and the
    last (three axes) or the tool axis (two) (:func:`derive.envelope.whole.wrist_distance`)."""
    from ..envelope.whole import wrist_distance

    return wrist_distance(geo, joints[:, 4])


def summary(run: Replay, geo) -> dict:
    """The report's numbers (degrees for the wrist)."""
    t, q = run.path.t, run.joints
    good = np.all(np.isfinite(q), -1)
    names = ["q1", "q2", "q3"] + [f"theta_{j + 1}" for j in range(len(geo.wrist))]
    out = {
        "source": run.path.source,
        "form": run.path.form,
        "backend": run.backend,
        "rows": int(len(t)),
        "duration_s": float(t[-1] - t[0]),
        "statuses": {s.name: int(np.sum(run.status == s)) for s in Status if np.any(run.status == s)},
    }
    bad = np.flatnonzero(run.status != Status.OK)
    out["first_not_ok"] = (
        None
        if bad.size == 0
        else {"row": int(bad[0]) + 2, "t": float(t[bad[0]]), "status": Status(int(run.status[bad[0]])).name}
    )
    speeds = {}
    if good.sum() >= 2:
        v = np.gradient(q[good], t[good], axis=0)
        for j, name in enumerate(names):
            scale, unit = (1.0, "mm/s") if j < 3 else (180.0 / math.pi, "deg/s")
            k = int(np.argmax(np.abs(v[:, j])))
            speeds[name] = {"max": float(abs(v[k, j]) * scale), "unit": unit, "t": float(t[good][k])}
    out["speed"] = speeds
    s = run.s[good]
    k = int(np.argmin(s)) if s.size else 0
    out["singularity"] = {
        "min_s": float(s[k]) if s.size else None,
        "t": float(t[good][k]) if s.size else None,
        "theta_2_deg_there": float(np.degrees(q[good][k, 4])) if s.size else None,
    }
    margins = {}
    for j, a in enumerate(geo.wrist):
        lo, hi = a.limits
        m = np.minimum(q[good, 3 + j] - lo, hi - q[good, 3 + j])
        if m.size:
            i = int(np.argmin(m))
            margins[names[3 + j]] = {
                "min_deg": float(np.degrees(m[i])),
                "t": float(t[good][i]),
                "limits_deg": list(a.limits_deg),
            }
    out["limit_margin"] = margins
    out["legs_mm"] = (
        {names[j]: [float(np.min(q[good, j])), float(np.max(q[good, j]))] for j in range(3)} if good.any() else {}
    )
    return out


def text(s: dict) -> str:
    lines = [
        f"tool path {s['source']} ({s['form']} form), {s['rows']} rows over {s['duration_s']:.6g} s, "
        f"tool_ik on the {s['backend']} backend",
        "  statuses: " + ", ".join(f"{k} {v}" for k, v in s["statuses"].items()),
    ]
    if s["first_not_ok"]:
        f = s["first_not_ok"]
        lines.append(f"  first not OK: row {f['row']} (t = {f['t']:.6g} s): {f['status']}")
    for name, v in s["speed"].items():
        lines.append(f"  max speed {name:8s} {v['max']:12.6g} {v['unit']:5s} at t = {v['t']:.6g} s")
    sing = s["singularity"]
    if sing["min_s"] is not None:
        lines.append(
            f"  wrist singularity distance: min s = {sing['min_s']:.6g} at t = {sing['t']:.6g} s "
            f"(theta_2 = {sing['theta_2_deg_there']:.6g} deg)"
        )
    for name, m in s["limit_margin"].items():
        lines.append(
            f"  least limit margin {name}: {m['min_deg']:.6g} deg at t = {m['t']:.6g} s "
            f"(limits {m['limits_deg'][0]:g} .. {m['limits_deg'][1]:g} deg)"
        )
    for name, (lo, hi) in s["legs_mm"].items():
        lines.append(f"  {name} range {lo:.6g} .. {hi:.6g} mm")
    return "\n".join(lines)


def _our_png(data: bytes) -> bool:
    return PNG_SOFTWARE.encode() in data[:4096]


def _our_csv(data: bytes) -> bool:
    return data.split(b"\n", 1)[0].startswith(CSV_HEAD.encode())


def figure(run: Replay, geo):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, q = run.path.t, run.joints
    fig, ax = plt.subplots(4, 1, figsize=(7.5, 10.0), sharex=True, constrained_layout=True)
    for j in range(3):
        ax[0].plot(t, q[:, j], label=f"q{j + 1}")
    ax[0].set_ylabel("legs (mm)")
    for j in range(len(geo.wrist)):
        ax[1].plot(t, np.degrees(q[:, 3 + j]), label=f"theta_{j + 1}")
    ax[1].set_ylabel("wrist (deg)")
    good = np.all(np.isfinite(q), -1)
    if good.sum() >= 2:
        v = np.gradient(q[good], t[good], axis=0)
        for j in range(3):
            ax[2].plot(t[good], v[:, j], label=f"q{j + 1} (mm/s)")
        for j in range(len(geo.wrist)):
            ax[2].plot(t[good], np.degrees(v[:, 3 + j]), ls="--", label=f"theta_{j + 1} (deg/s)")
    ax[2].set_ylabel("joint speed")
    ax[3].semilogy(t, np.maximum(run.s, 1e-16), color="k", label="s = |w_1 x v| / |v|")
    for j, a in enumerate(geo.wrist):
        lo, hi = a.limits
        m = np.minimum(q[:, 3 + j] - lo, hi - q[:, 3 + j])
        ax[3].semilogy(t, np.maximum(np.abs(m), 1e-16), ls="--", label=f"theta_{j + 1} limit margin (rad)")
    ax[3].set_ylabel("distance")
    ax[3].set_xlabel("t (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=7)
    fig.suptitle(f"tool path {Path(run.path.source).name} through tool_ik ('{geo.name}', {run.backend})")
    return fig


def plot(run: Replay, geo, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig = figure(run, geo)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": PNG_SOFTWARE})
    plt.close(fig)
    output.write_file(path, buf.getvalue(), "--plot", _our_png)


def write_csv(run: Replay, path: Path) -> None:
    N = run.joints.shape[1]
    head = CSV_HEAD + "".join(f",theta_{j + 1}" for j in range(N - 3)) + ",status,s"
    buf = io.StringIO()
    buf.write(head + "\n")
    table = np.column_stack([run.path.t, run.joints, run.status, run.s])
    np.savetxt(buf, table, delimiter=",", fmt="%.17g")
    output.write_file(path, buf.getvalue(), "--csv", _our_csv)


def main(args, geo) -> int:
    """`simulate --tool-path` (the options of derive/commands/simulate.py: --backend, --plot, --csv, --json)."""
    if geo.wrist is None:
        raise UsageError(f"--tool-path: the geometry '{geo.name}' has no [wrist] (tool_ik of a five-axis path)")
    man = output.manifest_of(args.out)
    if man is None or man.get("geometry", {}).get("sha256") != geo.sha256:
        raise UsageError(
            f"--out {args.out}: no generated output of this geometry here; run: python -m derive "
            f"regenerate --geometry {args.geometry} --out {args.out}"
        )
    if args.plot:
        output.check_file(args.plot, "--plot", _our_png)  # refused before any work
    if args.csv:
        output.check_file(args.csv, "--csv", _our_csv)
    if args.machine_plot:
        machine_figure.check(args.machine_plot)
    path = load(args.tool_path)
    run = replay(path, solver(Path(args.out), geo, args.backend), geo, args.backend)
    s = summary(run, geo)
    if args.plot:
        plot(run, geo, args.plot)
    if args.machine_plot:
        first = np.flatnonzero(np.all(np.isfinite(run.joints), -1))
        if first.size == 0:
            raise UsageError("--machine-plot: no row of the tool path has a solution to draw")
        kern = runtime.load_python(Path(args.out), geo.name)
        machine_figure.write(args.machine_plot, machine_figure.draw(kern, geo, run.joints[first[0]], path.T[:, :3]))
    if args.csv:
        write_csv(run, args.csv)
    print(json.dumps(s, indent=2) if args.json else text(s))
    failed = [k for k in s["statuses"] if k in ("INVALID_INPUT", "NOT_CONVERGED")]
    if failed:
        print(f"warning: {sum(s['statuses'][k] for k in failed)} rows without a solution", file=sys.stderr)
    return EXIT_FAILED if failed else EXIT_OK
