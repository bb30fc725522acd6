"""Building the generated LinuxCNC module and running LinuxCNC headless, for tests/test_linuxcnc.py.

* :func:`missing` says what this machine lacks to run the tests (None when nothing).
* :func:`install` builds ``<name>kins.c`` with ``halcompile --install`` (root: it writes
  /usr/lib/linuxcnc/modules, the only folder rtapi_app loads from).
* :func:`run` copies a generated configuration into a scratch folder, adds a HAL file that feeds
  the ``sampler`` FIFO, makes tests/linuxcnc/driver.py its [DISPLAY] program, and runs
  ``linuxcnc`` in its own PID, IPC and mount namespaces under ``timeout``, as the note on
  LinuxCNC 2.9 found necessary: rtapi_app refuses to run as root without a fallback uid
  (RTAPI_UID) and a socket path that uid can write (RTAPI_FIFO_PATH); LinuxCNC's shutdown kills
  its daemons by name machine-wide and uses fixed SysV keys and /tmp/linuxcnc.lock, hence the
  namespaces and one instance at a time (an fcntl lock on /tmp/derive-linuxcnc.lock).
"""
from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "driver.py"
SYSTEM_PYTHON = "/usr/bin/python3"        # Debian's python: the one with LinuxCNC's modules
MODULES = Path("/usr/lib/linuxcnc/modules")
LOCK = Path("/tmp/derive-linuxcnc.lock")
NOBODY = 65534
RUN_TIMEOUT = 120                         # s, the whole LinuxCNC run (timeout -k 10)


def missing() -> str | None:
    """Why the LinuxCNC tests cannot run here, or None."""
    for tool in ("linuxcnc", "halcompile", "unshare", "timeout"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (apt-get install linuxcnc-uspace linuxcnc-uspace-dev)"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import linuxcnc, hal"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"{SYSTEM_PYTHON} cannot import LinuxCNC's linuxcnc and hal modules"
    if os.geteuid() != 0:
        return "not root: halcompile --install writes /usr/lib/linuxcnc/modules and linuxcnc needs namespaces"
    return None


@contextmanager
def one_at_a_time():
    """Hold the machine-wide LinuxCNC lock (blocking)."""
    with open(LOCK, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def install(folder: Path, module: str) -> tuple[subprocess.CompletedProcess, float]:
    """halcompile --install folder/<module>.c, from a copy of the folder (the tests never write into
    a generated folder); returns the process and the seconds it took.  The caller holds
    :func:`one_at_a_time`: every xdist worker installs the modules it needs into the one system
    folder, so whoever installs a module copies or runs it before anyone else installs."""
    with tempfile.TemporaryDirectory(prefix="derive-halcompile-") as tmp:
        work = Path(tmp) / "linuxcnc"
        shutil.copytree(folder, work)
        t0 = time.perf_counter()
        res = subprocess.run(["halcompile", "--install", f"{module}.c"], cwd=work, capture_output=True, text=True)
        return res, time.perf_counter() - t0


def install_private(folder: Path, module: str, dest: Path) -> tuple[subprocess.CompletedProcess, float, Path]:
    """:func:`install`, then a private copy of the installed .so in ``dest`` (for ctypes), taken
    under the same lock so that it is this folder's module and no later install changes it."""
    dest.mkdir(parents=True, exist_ok=True)
    with one_at_a_time():
        res, seconds = install(folder, module)
        private = dest / f"{module}.so"
        if res.returncode == 0:
            shutil.copy(MODULES / f"{module}.so", private)
    return res, seconds, private


def modinc_flags(scratch: Path) -> list[str]:
    """The compiler flags of a realtime module, as halcompile's Makefile.modinc sets them."""
    modinc = subprocess.run(["halcompile", "--print-modinc"], capture_output=True, text=True, check=True).stdout.strip()
    mk = scratch / "flags.mk"
    mk.write_text(f"include {modinc}\nprint-flags:\n\t@echo $(EXTRA_CFLAGS)\n")
    out = subprocess.run(["make", "-s", "-f", str(mk), "print-flags"], cwd=scratch, capture_output=True, text=True,
                         check=True).stdout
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
    cols += [(f"{module}.fwd-iterations", "s"), (f"{module}.fwd-status", "s"), (f"{module}.fwd-calls", "u"),
             (f"{module}.fwd-failures", "u"), ("motion.program-line", "s")]
    return cols


def _sampler_hal(cols, depth: int) -> str:
    cfg = "".join(t for _, t in cols)
    lines = ["# written by tests/linuxcnc/lcnc.py: every servo cycle of these pins into the sampler FIFO",
             f"loadrt sampler depth={depth} cfg={cfg}", "addf sampler.0 servo-thread",
             "setp sampler.0.enable 0"]
    lines += [f"net smp-{i} {pin} => sampler.0.pin.{i}" for i, (pin, _) in enumerate(cols)]
    return "\n".join(lines) + "\n"


def _ini_for_test(text: str, name: str, display: str) -> str:
    """The generated INI with the driver as [DISPLAY] DISPLAY and the sampler's HAL file added."""
    out, section = [], ""
    for line in text.splitlines():
        if line.startswith("["):
            section = line.strip()
        if section == "[DISPLAY]" and re.match(r"^DISPLAY\s*=", line):
            line = f"DISPLAY = {display}"
        out.append(line)
        if line.strip() == f"HALFILE = {name}.hal":
            out.append("HALFILE = sampler.hal")
    return "\n".join(out) + "\n"


def run(config: Path, name: str, programs: list[Path], scratch: Path, depth: int = 4000, joints: int = 3,
        axes: str = "xyz", hal_lines: tuple[str, ...] = ()) -> tuple[dict, dict]:
    """Run LinuxCNC on a copy of ``config`` with the driver executing ``programs``.  Returns
    (the driver's result, facts about the run: exit code, seconds, output).  ``hal_lines`` are
    added to the sampler's HAL file (e.g. a setp)."""
    module = f"{name}kins"
    work = scratch / "config"
    shutil.copytree(config, work)
    cols = columns(module, joints, axes)
    (work / "sampler.hal").write_text(_sampler_hal(cols, depth) + "".join(line + "\n" for line in hal_lines))
    for p in programs:
        shutil.copy(p, work / p.name)
    result = scratch / "result.json"
    spec = scratch / "driver.json"
    spec.write_text(json.dumps({"out": str(result), "kins": module, "cfg": "".join(t for _, t in cols),
                                "columns": [pin for pin, _ in cols], "programs": [str(work / p.name) for p in programs],
                                "joints": joints, "axes": len(axes)}))
    display = f"{DRIVER} {spec}"
    ini = work / f"{name}.ini"
    ini.write_text(_ini_for_test(ini.read_text(), name, display))
    for path in [scratch, work, *work.iterdir()]:
        os.chmod(path, 0o777 if path.is_dir() else 0o666)
    # rtapi_app (as NOBODY) binds its socket here: a folder of its own directly under /tmp, since
    # pytest's temporary folders are closed to other users
    fifo = Path(tempfile.mkdtemp(prefix="derive-linuxcnc-", dir="/tmp"))
    os.chown(fifo, NOBODY, -1)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(RTAPI_UID=str(NOBODY), RTAPI_FIFO_PATH=str(fifo / "rtapi_fifo"),
               PATH="/usr/sbin:/usr/bin:/sbin:/bin")
    cmd = ["timeout", "-k", "10", str(RUN_TIMEOUT), "unshare", "--pid", "--ipc", "--mount", "--fork",
           "--mount-proc", "--kill-child", "linuxcnc", "-r", str(ini)]
    try:
        with one_at_a_time():
            # this configuration's own module, whatever another geometry of the same name installed
            built, _ = install(config, module)
            if built.returncode != 0:
                raise RuntimeError(f"halcompile --install {module}.c failed:\n{built.stdout}{built.stderr}")
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
            seconds = time.perf_counter() - t0
    finally:
        shutil.rmtree(fifo, ignore_errors=True)
    facts = {"returncode": proc.returncode, "seconds": seconds, "stdout": proc.stdout, "stderr": proc.stderr}
    try:
        data = json.loads(result.read_text())
    except (OSError, ValueError):
        data = {"driver_error": "no result written"}
    return data, facts
