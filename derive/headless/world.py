"""A private world for one LinuxCNC run, so that it neither sees nor touches anything of another
LinuxCNC on the machine (a user's session, another run beside it).

LinuxCNC 2.9 is written for one instance per machine: its shutdown stops its daemons by name
(``pidof``) across the machine, it keeps a fixed lock file ``/tmp/linuxcnc.lock`` (and, finding
one, "cleans up the other instance" and deletes it), fixed SysV shared-memory keys, an NML server
on TCP port 5005, and ``rtapi_app`` loads modules only from the system's folder
(/usr/lib/linuxcnc/modules), where ``halcompile --install`` writes.  :func:`run` starts a command
(``linuxcnc -r X.ini``) in fresh PID, IPC, mount and network namespaces under ``timeout``, whose
first process (derive/headless/inside.py) gives it

* an empty /tmp and /dev/shm of its own (tmpfs), with the ``share`` folders bound back at their
  own paths (the configuration, the results);
* its own view of the module folder: a copy of the system's with the given modules added;
* the loopback interface of its own network namespace, HOME a folder of its /tmp (LinuxCNC
  copies its logs to $HOME/linuxcnc_*.txt when a run fails), and as root rtapi_app's fallback uid.

Outside, nothing changes: no lock file, no shared memory, no module, no process is left, and
every process of the world dies with it (a hung run is killed whole).  Any number of worlds can
run at once.  :func:`build` compiles a module with ``halcompile --compile`` into a folder of the
caller's, never into the system's (:func:`hal_sources`: the configuration's other modules to
build).  Needs root (new mount namespaces), ``unshare`` and ``mount``
(util-linux) and LinuxCNC 2.9 (uspace); :func:`missing` says what is lacking.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

SYSTEM_MODULES = Path("/usr/lib/linuxcnc/modules")  # the only folder rtapi_app loads modules from
SYSTEM_PYTHON = "/usr/bin/python3"  # the Debian python, with LinuxCNC's linuxcnc and hal
NOBODY = 65534  # rtapi_app's fallback uid when we are root
INSIDE = Path(__file__).with_name("inside.py")
# this package's display programs (gcode.py, sample.py), which LinuxCNC runs from here: always
# shared, as the world's /tmp hides them when the package itself lies under /tmp (a clone there)
HEADLESS = Path(__file__).resolve().parent
PRIVATE = (Path("/tmp"), Path("/dev/shm"))  # the world's own (tmpfs)
KILL_AFTER = 10  # s after the timeout's SIGTERM, SIGKILL
# what a LinuxCNC run must not inherit: a display (the runs are headless), another Python's paths
# (the [DISPLAY] program runs under the system python)
UNINHERITED = ("DISPLAY", "PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")
SYSTEM_PATH = "/usr/sbin:/usr/bin:/sbin:/bin"


def missing() -> str | None:
    """Why a private LinuxCNC world cannot be made here, or None."""
    for tool in ("linuxcnc", "halcompile", "unshare", "mount", "timeout"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (apt-get install linuxcnc-uspace linuxcnc-uspace-dev util-linux)"
    if not SYSTEM_MODULES.is_dir():
        return f"{SYSTEM_MODULES} is missing (LinuxCNC 2.9 uspace installs it)"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import linuxcnc, hal"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"{SYSTEM_PYTHON} cannot import LinuxCNC's linuxcnc and hal modules"
    if os.geteuid() != 0:
        return "not root: a private LinuxCNC world needs new mount namespaces (run as root)"
    return None


@dataclass
class Built:
    """A module compiled by :func:`build`: halcompile's output, its seconds, the .so (None on failure)."""

    process: subprocess.CompletedProcess
    seconds: float
    so: Path | None

    @property
    def output(self) -> str:
        return self.process.stdout + self.process.stderr


def build(source: Path, dest: Path) -> Built:
    """``halcompile --compile`` ``source`` (a kinematics module's .c, with the headers beside it) in
    a scratch copy of its folder, and the .so moved into ``dest`` (made if new).  Nothing is
    written beside ``source`` nor into the system's module folder."""
    source = Path(source)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="derive-halcompile-") as tmp:
        work = Path(tmp) / "src"
        shutil.copytree(source.parent, work)
        t0 = time.perf_counter()
        res = subprocess.run(["halcompile", "--compile", source.name], cwd=work, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        so = work / f"{source.stem}.so"
        if res.returncode != 0 or not so.is_file():
            return Built(res, seconds, None)
        target = dest / so.name
        shutil.move(so, target)
    return Built(res, seconds, target)


LOADRT = re.compile(r"^[ \t]*loadrt[ \t]+([A-Za-z0-9_-]+)", re.MULTILINE)


def hal_sources(folder: Path) -> list[Path]:
    """The sources NAME.c lying in ``folder`` of the modules its HAL files load by name
    (``loadrt NAME``; the kinematics module, loaded as ``[KINS]KINEMATICS``, is not among them):
    a generated configuration's effort feed-forward component, for :func:`build`."""
    names = sorted({m for hal in Path(folder).glob("*.hal") for m in LOADRT.findall(hal.read_text(encoding="utf-8"))})
    return [Path(folder) / f"{m}.c" for m in names if (Path(folder) / f"{m}.c").is_file()]


def environment(base: dict | None = None) -> dict:
    """The environment for a headless LinuxCNC: ``base`` (os.environ) less :data:`UNINHERITED`,
    with the system's PATH."""
    env = {k: v for k, v in (os.environ if base is None else base).items() if k not in UNINHERITED}
    env["PATH"] = SYSTEM_PATH
    return env


def command(
    argv: list[str],
    share: list[Path] = (),
    modules: list[Path] = (),
    timeout: float | None = 120.0,
    network: bool = True,
) -> list[str]:
    """The argv that runs ``argv`` in a private world (see the module's docstring); ``network``
    False keeps the machine's network namespace (an X display over TCP needs it)."""
    spec = {
        "share": [str(p) for p in dict.fromkeys(hidden([*share, HEADLESS]))],
        "modules": [str(Path(m).resolve()) for m in modules],
        "system_modules": str(SYSTEM_MODULES),
        "nobody": NOBODY,
        "network": network,
    }
    ns = ["--pid", "--ipc", "--mount", *(["--net"] if network else []), "--fork", "--mount-proc", "--kill-child"]
    limit = ["timeout", "-k", str(KILL_AFTER), str(timeout)] if timeout is not None else []
    return [*limit, "unshare", *ns, sys.executable, str(INSIDE), json.dumps(spec), *map(str, argv)]


def hidden(share: list[Path]) -> list[Path]:
    """Of the folders ``share``, those the world's own /tmp and /dev/shm would hide (the others
    are seen as they are); ValueError for /tmp, /dev/shm or a folder holding them."""
    out = []
    for p in (Path(p).resolve() for p in share):
        for private in PRIVATE:
            if p == private or private.is_relative_to(p):
                raise ValueError(f"{p}: cannot be shared into a world (it holds the world's own {private})")
            if p.is_relative_to(private):
                out.append(p)
    return out


def run(
    argv: list[str],
    share: list[Path] = (),
    modules: list[Path] = (),
    timeout: float | None = 120.0,
    cwd: Path | None = None,
    env: dict | None = None,
    network: bool = True,
    capture: bool = True,
) -> subprocess.CompletedProcess:
    """Run ``argv`` (e.g. ``["linuxcnc", "-r", ini]``) in a private world and wait for it: the
    folders ``share`` visible at their own paths, the ``modules`` (.so files) loadable by rtapi_app
    beside the system's, killed whole after ``timeout`` s (exit status 124; None: no limit)."""
    return subprocess.run(
        command(argv, share, modules, timeout, network),
        cwd=cwd,
        env=environment() if env is None else env,
        capture_output=capture,
        text=True,
    )


def with_display(ini_text: str, display: str) -> str:
    """An INI file's text with ``[DISPLAY] DISPLAY = display`` (the program LinuxCNC runs last, as
    ``display -ini FILE``, and whose exit ends the run)."""
    out, section = [], ""
    for line in ini_text.splitlines():
        if line.startswith("["):
            section = line.strip()
        if section == "[DISPLAY]" and re.match(r"^DISPLAY\s*=", line):
            line = f"DISPLAY = {display}"
        out.append(line)
    return "\n".join(out) + "\n"


def folder_digest(folder: Path = SYSTEM_MODULES) -> dict[str, str]:
    """Every entry under ``folder`` (the system's module folder unless given), by its relative
    path: a file's sha256, a symbolic link's target, "folder" for a folder."""
    out = {}
    for p in sorted(Path(folder).rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif p.is_dir():
            out[rel] = "folder"
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out
