"""Verify a G-code program on a generated LinuxCNC configuration before a machine runs it.

:func:`interpreter_error` reads the program with LinuxCNC's own standalone interpreter (``rs274``
with the configuration's INI, tool table and parameters): a program it rejects is bad input.
:func:`record` runs the program in the headless simulation, in a private world
(:mod:`derive.headless.world`), with :mod:`derive.headless.sample` as the display program and a
HAL ``sampler`` on every servo cycle of each joint's commanded position (``joint.N.pos-cmd``),
the motion line (``motion.program-line``) and the module's ``inv-status``; LinuxCNC's interpreter,
planner and the configuration's module decide every value.  :func:`analyse` turns that into the
report: per joint the range, peak velocity and acceleration (finite differences over the servo
period) against the INI's joint limits and the program line of the peak; the closest approach to
each singularity (the parallel part's 1/cond(J) from the generated ``manipulability`` at the
platform position ``dk_newton`` gives from the sampled legs; a wrist's s = |w_1 x Rot_2 u| / |u|,
the kernels' SINGULAR measure); every line at which LinuxCNC stopped, with its message (the
error channel); the problems; and the feed scale that keeps every joint within its velocity
limit.  :func:`figure` draws positions and velocities against time with their limits.
"""

from __future__ import annotations

import configparser
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..envelope import parallel, whole
from . import world

SAMPLE = Path(__file__).with_name("sample.py")
RUN_TIMEOUT_PAD = 60.0  # s for LinuxCNC's start, homing and shut-down besides the program
PROGRAM_TIMEOUT = 600.0  # s the program may run (simulated time is real time)
SAMPLER_DEPTH = 20000  # rows the sampler FIFO holds between two reads of the display program
# the joint limits are met when exceeded by no more than this: pos-cmd is a double of a few
# thousand mm (1e-12 relative is ~1e-9 mm, far above its rounding, far below any real excess)
LIMIT_TOL = 1e-9
# a peak velocity or acceleration exceeds its limit when above limit * (1 + RATE_TOL): finite
# differences of doubles at 1 kHz carry ~1e-10 mm/s of rounding, the planner's own limits are met
# only to its arithmetic; 1e-6 relative is far above both and far below a real excess
RATE_TOL = 1e-6
# near a singularity: the wrist's s (the sine of the angle between its first and last axes)
# below the generated module's refusal threshold (sin 1 deg), the parallel part's inverse
# condition number 1/cond(J) below 1e-3; both from derive.envelope, which the configuration uses
WRIST_NEAR = whole.WRIST_NEAR
PARALLEL_NEAR = parallel.PARALLEL_NEAR
ERROR_WINDOW = 200  # rows either side of where an error was read in which its inv-status is looked for
SINGULAR_STATUS = 2  # the inv-status pin's value where the module refused a pose near the wrist singularity
KINDS = ("joint_limit", "joint_velocity", "joint_acceleration", "singularity", "unreachable", "linuxcnc_error")


class VerifyError(RuntimeError):
    """The run itself failed (LinuxCNC did not start, the module did not build): not the program's fault."""


def read_ini(path: Path) -> configparser.ConfigParser:
    cfg = configparser.ConfigParser(strict=False, interpolation=None, comment_prefixes=("#", ";"))
    cfg.optionxform = str
    cfg.read_string(Path(path).read_text(encoding="utf-8"))
    return cfg


@dataclass
class Joint:
    name: str  # q1.. for the legs, theta1.. for the wrist angles
    unit: str  # mm or deg
    lo: float
    hi: float
    velocity: float  # MAX_VELOCITY (unit/s)
    acceleration: float  # MAX_ACCELERATION (unit/s^2)


def joints_of(ini: configparser.ConfigParser) -> list[Joint]:
    out = []
    for j in range(int(ini["KINS"]["JOINTS"])):
        sec = ini[f"JOINT_{j}"]
        angular = sec.get("TYPE", "LINEAR").strip().upper() == "ANGULAR"
        out.append(
            Joint(
                f"theta{j - 2}" if j >= 3 else f"q{j + 1}",
                "deg" if angular else "mm",
                float(sec["MIN_LIMIT"]),
                float(sec["MAX_LIMIT"]),
                float(sec["MAX_VELOCITY"]),
                float(sec["MAX_ACCELERATION"]),
            )
        )
    return out


def columns(module: str, joints: int) -> list[tuple[str, str]]:
    """(pin, sampler type) recorded every servo cycle."""
    return [(f"joint.{j}.pos-cmd", "f") for j in range(joints)] + [
        ("motion.program-line", "s"),
        (f"{module}.inv-status", "s"),
    ]


def _scratch_config(folder: Path, scratch: Path) -> Path:
    work = scratch / "config"
    shutil.copytree(folder, work, ignore=shutil.ignore_patterns("*.so", "*.o", "__pycache__"))
    return work


def interpreter_error(folder: Path, name: str, program: Path) -> str | None:
    """LinuxCNC's standalone interpreter (rs274) over ``program`` with the configuration's INI,
    tool table and parameter file (in a scratch copy: it rewrites the parameter file): its
    message in one line when it rejects the program, else None.  Its HOME is the scratch folder:
    rs274 writes the tool table's memory map there (``.tool.mmap``), the file a LinuxCNC the user
    runs keeps in the user's home, which must not be touched."""
    text = program.read_text(encoding="utf-8", errors="replace").splitlines()
    with tempfile.TemporaryDirectory(prefix="derive-verify-rs274-") as tmp:
        work = _scratch_config(folder, Path(tmp))
        res = subprocess.run(
            [
                "rs274",
                "-i",
                f"{name}.ini",
                "-v",
                f"{name}.var",
                "-t",
                f"{name}.tbl",
                "-g",
                str(program),
                str(Path(tmp) / "canon.txt"),
            ],
            cwd=work,
            env={**os.environ, "HOME": tmp},
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=PROGRAM_TIMEOUT,
        )
    if res.returncode == 0:
        return None
    said = [s.strip() for s in (res.stdout + res.stderr).splitlines() if s.strip() and s.strip() != "executing"]
    if not said:
        return f"rs274 exit status {res.returncode}"
    message, echoed = said[0], said[1] if len(said) > 1 else None
    where = [k + 1 for k, line in enumerate(text) if echoed is not None and line.strip() == echoed]
    return f"line {where[0]}: {message} ({echoed})" if where else message


def _ini_for_run(text: str, name: str, display: str) -> str:
    out = []
    for line in world.with_display(text, display).splitlines():
        out.append(line)
        if line.strip() == f"HALFILE = {name}.hal":
            out.append("HALFILE = verify-sampler.hal")
    return "\n".join(out) + "\n"


def _netted_pins(hal: Path) -> dict[str, str]:
    """{pin: its signal} of every ``net`` line of a HAL file."""
    out: dict[str, str] = {}
    for line in hal.read_text(encoding="utf-8").splitlines() if hal.exists() else []:
        words = line.split("#")[0].split()
        if len(words) >= 3 and words[0] == "net":
            out.update({w: words[1] for w in words[2:] if w not in ("=>", "<=", "<=>")})
    return out


def record(folder: Path, name: str, program: Path, timeout: float = PROGRAM_TIMEOUT) -> dict:
    """Run ``program`` on the configuration in ``folder`` (``name``.ini, its module's .c beside it)
    headless in a private world and return what :mod:`derive.headless.sample` recorded, with
    "columns", "servo_period" (s) and "run_seconds"; VerifyError when the run itself failed."""
    ini = read_ini(folder / f"{name}.ini")
    module = ini["KINS"]["KINEMATICS"].split()[0]
    joints = int(ini["KINS"]["JOINTS"])
    cols = columns(module, joints)
    with tempfile.TemporaryDirectory(prefix="derive-verify-") as tmp:
        scratch = Path(tmp)
        work = _scratch_config(folder, scratch)
        so = []
        for source in [work / f"{module}.c", *world.hal_sources(work)]:
            built = world.build(source, scratch / "modules")
            if built.so is None:
                raise VerifyError(f"halcompile --compile {source.name} failed: {built.output.strip()[-300:]}")
            so.append(built.so)
        cfg = "".join(t for _, t in cols)
        hal = [
            f"loadrt sampler depth={SAMPLER_DEPTH} cfg={cfg}",
            "addf sampler.0 servo-thread",
            "setp sampler.0.enable 0",
        ]
        # a pin the configuration's HAL already nets (the effort feed-forward's joint commands) can
        # be on one signal only: the sampler joins that signal
        netted = _netted_pins(work / f"{name}.hal")
        hal += [
            f"net {netted[pin]} => sampler.0.pin.{i}" if pin in netted else f"net verify-{i} {pin} => sampler.0.pin.{i}"
            for i, (pin, _) in enumerate(cols)
        ]
        (work / "verify-sampler.hal").write_text("\n".join(hal) + "\n")
        shutil.copy(program, work / "program.ngc")
        result = scratch / "result.json"
        spec = scratch / "sample.json"
        spec.write_text(
            json.dumps(
                {
                    "out": str(result),
                    "program": str(work / "program.ngc"),
                    "cfg": cfg,
                    "columns": [p for p, _ in cols],
                    "joints": joints,
                    "timeout": timeout,
                }
            )
        )
        ini_path = work / f"{name}.ini"
        ini_path.write_text(_ini_for_run(ini_path.read_text(encoding="utf-8"), name, f"{SAMPLE} {spec}"))
        t0 = time.perf_counter()
        proc = world.run(
            ["linuxcnc", "-r", str(ini_path)],
            share=[scratch],
            modules=so,
            timeout=timeout + RUN_TIMEOUT_PAD,
            cwd=work,
        )
        seconds = time.perf_counter() - t0
        try:
            data = json.loads(result.read_text())
        except (OSError, ValueError):
            tail = (proc.stdout + proc.stderr).strip().splitlines()[-3:]
            raise VerifyError(
                f"LinuxCNC did not run the program (exit {proc.returncode}): {' | '.join(tail)}"
            ) from None
    if "driver_error" in data:
        raise VerifyError(data["driver_error"].strip().splitlines()[-1])
    data.update(
        columns=[p for p, _ in cols], servo_period=float(ini["EMCMOT"]["SERVO_PERIOD"]) * 1e-9, run_seconds=seconds
    )
    return data


# --- the report ----------------------------------------------------------------------------------


@dataclass
class Trace:
    """The recorded rows as arrays: t (s), q (rows, joints) in the joints' units, line, inv_status."""

    t: np.ndarray
    q: np.ndarray
    line: np.ndarray
    inv_status: np.ndarray
    dt: float

    @property
    def velocity(self) -> np.ndarray:  # (rows - 1, joints): between rows k and k + 1
        return np.diff(self.q, axis=0) / self.dt

    @property
    def acceleration(self) -> np.ndarray:  # (rows - 2, joints): at rows 1 .. rows - 2
        return np.diff(self.q, n=2, axis=0) / self.dt**2


def trace(data: dict) -> Trace:
    n = len(data["columns"]) - 2
    rows = np.array(data["rows"], dtype=float).reshape(-1, n + 2)
    dt = data["servo_period"]
    return Trace(np.arange(len(rows)) * dt, rows[:, :n], rows[:, n].astype(int), rows[:, n + 1].astype(int), dt)


def singularity_measures(tr: Trace, geo, py) -> dict[str, np.ndarray]:
    """Per row: "parallel" 1/cond(J) at the platform position of the sampled legs (dk_newton, then
    manipulability), and for a geometry with a [wrist] "wrist" s (derive.toolpath)."""
    from ..studies.toolpath import singularity_distance

    p, _, st = py.dk_newton(tr.q[:, :3], return_status=True)
    _, inv_cond, st2 = py.manipulability(p, return_status=True)
    out = {"parallel": np.where((st <= 1) & (st2 <= 1), inv_cond, np.nan)}
    if geo.wrist is not None and tr.q.shape[1] > 3:
        joints = np.array(tr.q)
        joints[:, 3:] = np.radians(joints[:, 3:])
        out["wrist"] = singularity_distance(geo, joints)
    return out


def _line(tr: Trace, row: int) -> int | None:
    """The program line at a row (motion.program-line; 0 before the first move of the program)."""
    if len(tr.line) == 0:
        return None
    k = min(max(row, 0), len(tr.line) - 1)
    line = int(tr.line[k])
    return line if line > 0 else None


def _error_problem(tr: Trace, err: dict, joints: list[Joint]) -> dict:
    msg = err["message"].strip()
    said = re.search(r"\bline (\d+)", msg)
    line = int(said.group(1)) if said else _line(tr, err["rows"] - 1) or (err["motion_line"] or None)
    kind, joint = "linuxcnc_error", None
    if "kinematicsinverse" in msg.lower():
        # the module says why on its inv-status pin: SINGULAR where it refused a pose within
        # WRIST_NEAR of the wrist singularity, anything else (outside the workspace or the limits)
        # (the pin is sampled every cycle; the error is read a few cycles after the refused call)
        k = int(err["rows"])
        window = tr.inv_status[max(k - ERROR_WINDOW, 0) : k + ERROR_WINDOW]
        kind = "singularity" if np.any(window == SINGULAR_STATUS) else "unreachable"
    m = re.search(r"soft limit.*joint (\d+)|joint (\d+).*limit", msg, re.IGNORECASE)
    if m:  # LinuxCNC numbers the joints from 0: "... would exceed joint 2's positive limit"
        number = int(m.group(1) or m.group(2))
        kind, joint = "joint_limit", joints[number].name if number < len(joints) else str(number)
    return {"line": line, "kind": kind, "joint": joint, "value": None, "limit": None, "message": msg}


def _near_passes(values: np.ndarray, near: float) -> list[int]:
    """Rows of the closest approach of each pass below ``near`` that the motion goes through: a
    run of rows below it with rows at or above it on both sides (the program's start and end at
    a singular pose, e.g. the home pose, are left out)."""
    below = np.nan_to_num(values, nan=np.inf) < near
    out, k, n = [], 0, len(values)
    while k < n:
        if not below[k]:
            k += 1
            continue
        j = k
        while j < n and below[j]:
            j += 1
        if k > 0 and j < n:
            out.append(k + int(np.nanargmin(values[k:j])))
        k = j
    return out


def analyse(data: dict, joints: list[Joint], geo, py, program: str) -> dict:
    """The report (the shape of ``python -m derive verify --json``), from :func:`record`'s data."""
    tr = trace(data)
    report = {
        "ok": True,
        "program": program,
        "geometry": geo.name,
        "cycles": int(len(tr.t)),
        "feed_scale": 1.0,
        "joints": [],
        "singularities": [],
        "problems": [],
    }
    problems = report["problems"]
    scale = 1.0
    for j, jt in enumerate(joints):
        entry, joint_scale = _joint_report(tr, j, jt, problems)
        report["joints"].append(entry)
        scale = min(scale, joint_scale)
    # a scale that keeps every joint within its velocity limit, rounded down to 0.001
    report["feed_scale"] = 1.0 if scale >= 1.0 else math.floor(scale * 1000) / 1000
    _singularity_report(tr, geo, py, report, problems)
    previous = None
    for err in data["errors"]:
        problem = _error_problem(tr, err, joints)
        if (
            problem["line"] is None
            and previous is not None
            and previous[1] is not None
            and np.all(np.isin(tr.line[previous[0] : err["rows"]], (0, previous[1])))
        ):
            problem["line"] = previous[1]  # a consequence of the error before it, nothing run between
        previous = (err["rows"], problem["line"])
        problems.append(problem)
    if not data.get("done", True):
        problems.append(
            {
                "line": _line(tr, len(tr.t) - 1),
                "kind": "linuxcnc_error",
                "joint": None,
                "value": None,
                "limit": None,
                "message": "the program did not end within the time allowed",
            }
        )
    problems.sort(key=lambda p: (p["line"] is None, p["line"] or 0, KINDS.index(p["kind"])))
    report["ok"] = not problems
    return report


def _joint_report(tr, j: int, jt: Joint, problems: list) -> tuple[dict, float]:
    """Joint j's entry of the report (range, peaks and where), its problems appended to
    ``problems``, and the feed scale that keeps it within its velocity limit."""
    q = tr.q[:, j]
    v, a = tr.velocity, tr.acceleration
    scale = 1.0
    entry = {
        "name": jt.name,
        "unit": jt.unit,
        "min": None,
        "max": None,
        "limit": [jt.lo, jt.hi],
        "peak_velocity": 0.0,
        "velocity_limit": jt.velocity,
        "peak_acceleration": 0.0,
        "acceleration_limit": jt.acceleration,
        "line_of_peak_velocity": None,
    }
    if len(q):
        entry["min"], entry["max"] = float(q.min()), float(q.max())
        for bad, bound in ((q < jt.lo - LIMIT_TOL, jt.lo), (q > jt.hi + LIMIT_TOL, jt.hi)):
            if bad.any():
                k = int(np.argmax(bad))
                extreme = float(q.min() if bound == jt.lo else q.max())
                problems.append(
                    {
                        "line": _line(tr, k),
                        "kind": "joint_limit",
                        "joint": jt.name,
                        "value": extreme,
                        "limit": bound,
                        "message": f"{jt.name} reaches {extreme:.6g} {jt.unit}, beyond its limit {bound:.6g} {jt.unit}",
                    }
                )
    if len(v):
        k = int(np.argmax(np.abs(v[:, j])))
        peak = float(abs(v[k, j]))
        entry.update(peak_velocity=peak, line_of_peak_velocity=_line(tr, k + 1))
        if peak > jt.velocity * (1 + RATE_TOL):
            scale = min(scale, jt.velocity / peak)
            problems.append(
                {
                    "line": _line(tr, k + 1),
                    "kind": "joint_velocity",
                    "joint": jt.name,
                    "value": peak,
                    "limit": jt.velocity,
                    "message": f"{jt.name} at {peak:.6g} {jt.unit}/s, beyond its "
                    f"MAX_VELOCITY {jt.velocity:.6g} {jt.unit}/s",
                }
            )
    if len(a):
        k = int(np.argmax(np.abs(a[:, j])))
        peak = float(abs(a[k, j]))
        entry["peak_acceleration"] = peak
        if peak > jt.acceleration * (1 + RATE_TOL):
            problems.append(
                {
                    "line": _line(tr, k + 1),
                    "kind": "joint_acceleration",
                    "joint": jt.name,
                    "value": peak,
                    "limit": jt.acceleration,
                    "message": f"{jt.name} at {peak:.6g} {jt.unit}/s^2, beyond its MAX_ACCELERATION "
                    f"{jt.acceleration:.6g} {jt.unit}/s^2",
                }
            )
    return entry, scale


def _singularity_report(tr, geo, py, report: dict, problems: list) -> None:
    """The closest approach to each singularity, and every pass near one as a problem."""
    for kind, values in (singularity_measures(tr, geo, py) if len(tr.t) else {}).items():
        near = WRIST_NEAR if kind == "wrist" else PARALLEL_NEAR
        if np.all(np.isnan(values)):
            report["singularities"].append({"kind": kind, "closest": None, "line": None})
            continue
        k = int(np.nanargmin(values))
        report["singularities"].append({"kind": kind, "closest": float(values[k]), "line": _line(tr, k)})
        for r in _near_passes(values, near):
            problems.append(
                {
                    "line": _line(tr, r),
                    "kind": "singularity",
                    "joint": None,
                    "value": float(values[r]),
                    "limit": near,
                    "message": f"the path passes the {kind} singularity at "
                    f"{'s' if kind == 'wrist' else '1/cond(J)'} = "
                    f"{values[r]:.3g} (near below {near:.3g})",
                }
            )


def text(report: dict, seconds: float) -> str:
    """The report as a few lines for a terminal."""
    out = [
        f"{report['program']} on '{report['geometry']}': {report['cycles']} servo cycles "
        f"({seconds:.1f} s headless run); feed scale {report['feed_scale']:g}"
    ]
    for j in report["joints"]:
        rng = "no samples" if j["min"] is None else f"{j['min']:.3f} .. {j['max']:.3f}"
        out.append(
            f"  {j['name']:7s} {rng} {j['unit']} (limits {j['limit'][0]:g} .. {j['limit'][1]:g}), "
            f"peak {j['peak_velocity']:.4g} / {j['velocity_limit']:g} {j['unit']}/s"
            f" (line {j['line_of_peak_velocity']}), {j['peak_acceleration']:.4g} / "
            f"{j['acceleration_limit']:g} {j['unit']}/s^2"
        )
    for s in report["singularities"]:
        out.append(
            f"  {s['kind']} singularity: closest {s['closest']:.4g} at line {s['line']}"
            if s["closest"] is not None
            else f"  {s['kind']} singularity: not evaluated"
        )
    for p in report["problems"]:
        out.append(
            f"  problem at line {p['line']}: {p['kind']}{' ' + p['joint'] if p['joint'] else ''}: {p['message']}"
        )
    out.append("ok: the program runs clean" if report["ok"] else f"{len(report['problems'])} problem(s) found")
    return "\n".join(out)


PNG_SOFTWARE = "tricept-derive verify"


def figure_png(data: dict, joints: list[Joint], title: str) -> bytes:
    """Each joint's commanded position and velocity against time, with its limits (PNG bytes)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = trace(data)
    n = len(joints)
    fig, ax = plt.subplots(n, 2, figsize=(11.0, 2.0 * n + 1.0), sharex=True, squeeze=False, constrained_layout=True)
    v = tr.velocity
    for j, jt in enumerate(joints):
        a, b = ax[j]
        a.plot(tr.t, tr.q[:, j], color="C0", lw=1)
        for lim in (jt.lo, jt.hi):
            a.axhline(lim, color="C3", ls="--", lw=0.8)
        a.set_ylabel(f"{jt.name} ({jt.unit})")
        if len(v):
            b.plot(tr.t[1:], v[:, j], color="C1", lw=1)
        for lim in (-jt.velocity, jt.velocity):
            b.axhline(lim, color="C3", ls="--", lw=0.8)
        b.set_ylabel(f"{jt.name} ({jt.unit}/s)")
        for x in (a, b):
            x.grid(True, alpha=0.3)
    ax[-1][0].set_xlabel("t (s)")
    ax[-1][1].set_xlabel("t (s)")
    ax[0][0].set_title("commanded position, limits dashed")
    ax[0][1].set_title("velocity, limits dashed")
    fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": PNG_SOFTWARE})
    plt.close(fig)
    return buf.getvalue()
