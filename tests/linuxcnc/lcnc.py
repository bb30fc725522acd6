"""Building the generated LinuxCNC module and running LinuxCNC headless, for tests/test_linuxcnc.py,
on the package's private worlds (derive/headless/world.py).

* :func:`missing` says what this machine lacks to run the tests (None when nothing).
* :func:`build` compiles ``<name>kins.c`` with ``halcompile --compile`` into a private folder (for
  ctypes and for the runs): the system's module folder is never written.
* :func:`run` copies a generated configuration into a scratch folder, adds a HAL file that feeds
  the ``sampler`` FIFO, makes tests/linuxcnc/driver.py its [DISPLAY] program, and runs
  ``linuxcnc -r`` in a private world (its own PID, IPC, mount and network namespaces, /tmp and
  view of the module folder, holding the module): no lock is needed, any number run at once.
* :class:`Bystander` is a LinuxCNC started beside them as a user's session is: on the machine's
  /tmp, SysV IPC, network and module folder.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from derive.headless import world

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "driver.py"
BYSTANDER = HERE / "bystander"
RUN_TIMEOUT = 120  # s, the whole LinuxCNC run (then killed whole)
MACHINE_LOCK = Path("/tmp/linuxcnc.lock")  # LinuxCNC's own lock file: a LinuxCNC runs on the machine


def missing() -> str | None:
    """Why the LinuxCNC tests cannot run here, or None."""
    return world.missing()


def build(folder: Path, module: str, dest: Path) -> tuple[subprocess.CompletedProcess, float, Path]:
    """``halcompile --compile folder/<module>.c`` (in a scratch copy: the tests never write into a
    generated folder), the .so in ``dest``; returns the process, the seconds it took and the .so."""
    built = world.build(folder / f"{module}.c", dest)
    return built.process, built.seconds, dest / f"{module}.so"


def modinc_flags(scratch: Path) -> list[str]:
    """The compiler flags of a realtime module, as halcompile's Makefile.modinc sets them."""
    modinc = subprocess.run(["halcompile", "--print-modinc"], capture_output=True, text=True, check=True).stdout.strip()
    mk = scratch / "flags.mk"
    mk.write_text(f"include {modinc}\nprint-flags:\n\t@echo $(EXTRA_CFLAGS)\n")
    out = subprocess.run(
        ["make", "-s", "-f", str(mk), "print-flags"], cwd=scratch, capture_output=True, text=True, check=True
    ).stdout
    return out.split()


# --- running LinuxCNC ---------------------------------------------------------------------------


def columns(module: str, joints: int = 3, axes: str = "xyz") -> list[tuple[str, str]]:
    """(pin, sampler type) recorded every servo cycle: at most 20, sampler's limit.  The whole
    machine (more joints or axes): each joint's coarse command and feedback, each axis's command,
    the forward call's Newton steps and status and the program line."""
    if joints != 3 or axes != "xyz":
        cols = [(f"joint.{j}.coarse-pos-cmd", "f") for j in range(joints)]
        cols += [(f"joint.{j}.pos-fb", "f") for j in range(joints)]
        cols += [(f"axis.{a}.pos-cmd", "f") for a in axes]
        cols += [(f"{module}.fwd-iterations", "s"), ("motion.program-line", "s")]
        if len(cols) < 20:
            cols.insert(-1, (f"{module}.fwd-status", "s"))
        return cols
    cols = [(f"joint.{j}.pos-cmd", "f") for j in range(3)]
    cols += [(f"joint.{j}.coarse-pos-cmd", "f") for j in range(3)]
    cols += [(f"joint.{j}.pos-fb", "f") for j in range(3)]
    cols += [(f"axis.{a}.pos-cmd", "f") for a in "xyz"]
    cols += [(f"{module}.fwd-{a}", "f") for a in "xyz"]
    cols += [
        (f"{module}.fwd-iterations", "s"),
        (f"{module}.fwd-status", "s"),
        (f"{module}.fwd-calls", "u"),
        (f"{module}.fwd-failures", "u"),
        ("motion.program-line", "s"),
    ]
    return cols


SAMPLER_PINS = 21  # HAL_STREAM_MAX_PINS of LinuxCNC 2.9's hal.h: the most pins one sampler records


def _sampler_hal(groups, depth: int, signals=None) -> str:
    """One sampler per group of (pin, type), all in the servo thread after everything else (the
    driver enables them in the same cycle, through one signal when there are several).  A pin
    that the configuration already links to a signal (``signals``: pin -> its signal) is sampled
    through that signal (HAL links a pin to one signal only)."""
    signals = signals or {}
    lines = [
        "# written by tests/linuxcnc/lcnc.py: every servo cycle of these pins into the sampler FIFOs",
        f"loadrt sampler depth={','.join([str(depth)] * len(groups))} cfg={','.join(_cfg(g) for g in groups)}",
    ]
    for k, cols in enumerate(groups):
        assert len(cols) <= SAMPLER_PINS, len(cols)
        lines += [f"addf sampler.{k} servo-thread", f"setp sampler.{k}.enable 0"]
        lines += [
            f"net {signals.get(pin, f'smp-{k}-{i} {pin}')} => sampler.{k}.pin.{i}" for i, (pin, _) in enumerate(cols)
        ]
    return "\n".join(lines) + "\n"


def _cfg(cols) -> str:
    return "".join(t for _, t in cols)


def _ini_for_test(text: str, name: str, display: str) -> str:
    """The generated INI with the driver as [DISPLAY] DISPLAY and the sampler's HAL file added."""
    out = []
    for line in world.with_display(text, display).splitlines():
        out.append(line)
        if line.strip() == f"HALFILE = {name}.hal":
            out.append("HALFILE = sampler.hal")
    return "\n".join(out) + "\n"


def run(
    config: Path,
    name: str,
    programs: list[Path],
    scratch: Path,
    so: Path,
    depth: int = 4000,
    joints: int = 3,
    axes: str = "xyz",
    hal_lines: tuple[str, ...] = (),
    more_columns: tuple[tuple[str, str], ...] = (),
    more_modules: tuple[Path, ...] = (),
    signals: dict | None = None,
) -> tuple[dict, dict]:
    """Run LinuxCNC on a copy of ``config`` with the driver executing ``programs``, the module ``so``
    (from :func:`build`) and ``more_modules`` loadable in its world.  Returns (the driver's result,
    facts about the run: exit code, seconds, output).  ``hal_lines`` are added to the sampler's HAL
    file (e.g. a setp); ``more_columns`` (pin, sampler type) are recorded besides :func:`columns`,
    by further samplers of at most :data:`SAMPLER_PINS` pins each, each row joined to the first's;
    ``signals`` (pin -> signal) names the signals of those pins the configuration links already."""
    module = f"{name}kins"
    work = scratch / "config"
    shutil.copytree(config, work)
    cols = columns(module, joints, axes)
    more = [list(more_columns[i : i + SAMPLER_PINS]) for i in range(0, len(more_columns), SAMPLER_PINS)]
    (work / "sampler.hal").write_text(
        _sampler_hal([cols, *more], depth, signals) + "".join(line + "\n" for line in hal_lines)
    )
    for p in programs:
        shutil.copy(p, work / p.name)
    result = scratch / "result.json"
    spec = scratch / "driver.json"
    spec.write_text(
        json.dumps(
            {
                "out": str(result),
                "kins": module,
                "cfg": _cfg(cols),
                "columns": [pin for pin, _ in cols],
                "more": [{"cfg": _cfg(g), "columns": [pin for pin, _ in g]} for g in more],
                "programs": [str(work / p.name) for p in programs],
                "joints": joints,
                "axes": len(axes),
            }
        )
    )
    display = f"{DRIVER} {spec}"
    ini = work / f"{name}.ini"
    ini.write_text(_ini_for_test(ini.read_text(), name, display))
    t0 = time.perf_counter()
    # HERE: the driver and the programs, which the world's /tmp hides in a clone under /tmp
    proc = world.run(
        ["linuxcnc", "-r", str(ini)], share=[scratch, HERE], modules=[so, *more_modules], timeout=RUN_TIMEOUT, cwd=work
    )
    seconds = time.perf_counter() - t0
    facts = {"returncode": proc.returncode, "seconds": seconds, "stdout": proc.stdout, "stderr": proc.stderr}
    try:
        data = json.loads(result.read_text())
    except (OSError, ValueError):
        data = {"driver_error": "no result written"}
    return data, facts


class Bystander:
    """A LinuxCNC running beside the tests as a user's session does: ``linuxcnc -r`` of
    tests/linuxcnc/bystander/ (LinuxCNC's own trivkins, its display bystander.py moving X back and
    forth) on the machine's /tmp (so its lock file is /tmp/linuxcnc.lock), SysV IPC, network and
    module folder.  Only its PID namespace is its own: its shutdown stops LinuxCNC's daemons by
    name, which from the machine's PID namespace would reach every headless run of the suite."""

    def __init__(self, scratch: Path):
        self.work = scratch / "bystander"
        shutil.copytree(BYSTANDER, self.work)
        self.state, self.stop_file = scratch / "bystander-state.json", scratch / "bystander-stop"
        ini = self.work / "bystander.ini"
        ini.write_text(world.with_display(ini.read_text(), f"./bystander.py {self.state} {self.stop_file}"))
        # rtapi_app (as world.NOBODY) binds its socket here: a folder of its own directly under /tmp,
        # since pytest's temporary folders are closed to other users
        self.fifo = Path(tempfile.mkdtemp(prefix="derive-bystander-", dir="/tmp"))
        os.chown(self.fifo, world.NOBODY, -1)
        env = world.environment()
        env.update(RTAPI_UID=str(world.NOBODY), RTAPI_FIFO_PATH=str(self.fifo / "rtapi_fifo"))
        self.proc = subprocess.Popen(
            [
                "timeout",
                "-k",
                "10",
                "600",
                "unshare",
                "--pid",
                "--fork",
                "--mount-proc",
                "--kill-child",
                "linuxcnc",
                "-r",
                str(ini),
            ],
            cwd=self.work,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def read(self) -> dict:
        try:
            return json.loads(self.state.read_text())
        except (OSError, ValueError):
            return {}

    def wait_moves(self, n: int, timeout: float = 60.0) -> dict:
        """Its state once it has made ``n`` moves (or failed, exited, or ``timeout`` s passed)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            state = self.read()
            if state.get("moves", 0) >= n or "failure" in state or self.proc.poll() is not None:
                return state
            time.sleep(0.1)
        return self.read()

    def stop(self) -> tuple[int, str]:
        """Ask its display to exit (LinuxCNC then shuts down); its exit code and output."""
        self.stop_file.touch()
        try:
            out, _ = self.proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        shutil.rmtree(self.fifo, ignore_errors=True)
        return self.proc.returncode, out
