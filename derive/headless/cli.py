"""``python -m derive.headless INI``: run a LinuxCNC configuration in a private world.

The configuration's folder is copied into a scratch folder (LinuxCNC rewrites its .var file and
writes beside the INI; the user's folder is left as it is), its kinematics module ([KINS]
KINEMATICS, when its .c lies beside the INI) is built with ``halcompile --compile`` and placed in
the world's own module folder, and ``linuxcnc`` runs in the world (derive/headless/world.py) with
the display program given, or the INI's own display on the user's X display.  The exit status is
LinuxCNC's (its display program's); 2 with one line for bad input or a machine that cannot make
the world.
"""

from __future__ import annotations

import argparse
import configparser
import os
import shutil
import sys
import tempfile
from pathlib import Path

from ..conventions.errors import EXIT_BAD_INPUT, EXIT_FAILED, UsageError
from . import world

X11 = Path("/tmp/.X11-unix")  # the X server's sockets: shared into the world for a GUI
GCODE = Path(__file__).with_name("gcode.py")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m derive.headless",
        description="Run a LinuxCNC configuration (e.g. OUT/linuxcnc/NAME.ini) in a private world: its own PID, "
        "IPC, mount and network namespaces, its own /tmp (LinuxCNC's lock file) and its own view of "
        "the module folder holding the configuration's kinematics module, built with halcompile "
        "--compile. Nothing outside changes: not /usr/lib/linuxcnc/modules, not another LinuxCNC "
        "running on the machine. Runs on a scratch copy of the INI's folder. Needs root "
        "(rtapi_app then runs as nobody).",
        epilog="Inside, /tmp is the world's own: files the display program reads must lie outside /tmp, in the "
        "configuration's folder (copied) or in the current folder (shared). Exit status: LinuxCNC's "
        "(its display program's); 2 bad input or a machine without what the world needs.",
    )
    ap.add_argument("ini", metavar="INI", type=Path, help="the configuration's INI file")
    ap.add_argument(
        "--display",
        metavar="PROGRAM",
        help="run PROGRAM as [DISPLAY] DISPLAY instead of the INI's (a command line, absolute or relative "
        "to the INI's folder; LinuxCNC runs 'PROGRAM -ini FILE ARGS' and shuts down when it exits): "
        "headless. Without it, the INI's display (AXIS) "
        "on $DISPLAY, which then shares the machine's network",
    )
    ap.add_argument(
        "--gcode",
        metavar="FILE",
        type=Path,
        nargs="+",
        help="headless: home, run each G-code FILE to its end and print where the machine stopped and "
        "LinuxCNC's error messages (derive/headless/gcode.py as the display; exit 1 on an error)",
    )
    ap.add_argument(
        "--timeout",
        metavar="S",
        type=float,
        default=None,
        help="kill the whole run after S seconds (default: no limit)",
    )
    return ap


def _kinematics(ini: Path) -> str:
    cfg = configparser.ConfigParser(strict=False, interpolation=None, comment_prefixes=("#", ";"))
    try:
        cfg.read_string(ini.read_text(encoding="utf-8", errors="replace"))
        words = cfg.get("KINS", "KINEMATICS").split()
    except (configparser.Error, OSError) as exc:
        raise UsageError(f"{ini}: no [KINS] KINEMATICS ({exc.__class__.__name__})") from None
    if not words:
        raise UsageError(f"{ini}: [KINS] KINEMATICS is empty")
    return words[0]


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return _run(args)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # the world dies with its first process (unshare --kill-child)
        print("interrupted: the LinuxCNC run was stopped", file=sys.stderr)
        return 130


def _run(args) -> int:
    ini = args.ini.resolve()
    _check_arguments(args)
    display = args.display
    if args.gcode:
        display = " ".join([str(GCODE), *(str(g.resolve()) for g in args.gcode)])  # LinuxCNC puts -ini second
    gui = display is None
    if gui and not os.environ.get("DISPLAY"):
        raise UsageError("no X display ($DISPLAY unset): give --display PROGRAM for a headless run")
    reason = world.missing()
    if reason:
        raise UsageError(reason)
    kins = _kinematics(ini)
    with tempfile.TemporaryDirectory(prefix="derive-headless-") as tmp:
        scratch = Path(tmp)
        work = scratch / ini.parent.name
        shutil.copytree(ini.parent, work, ignore=shutil.ignore_patterns("*.so", "*.o"))
        modules = _modules(work, scratch, kins)
        if modules is None:
            return EXIT_FAILED
        copy = work / ini.name
        env = world.environment()
        share = _shared_folders(scratch, args)
        if gui:
            share += _give_x_display(env, scratch)
        else:
            copy.write_text(world.with_display(copy.read_text(encoding="utf-8"), display), encoding="utf-8")
        os.chmod(scratch, 0o755)
        res = world.run(
            ["linuxcnc", "-r", str(copy)],
            share=share,
            modules=modules,
            timeout=args.timeout,
            cwd=work,
            env=env,
            network=not gui,
            capture=False,
        )
        return res.returncode


def _check_arguments(args) -> None:
    """Refuse a missing INI or G-code file, an absurd timeout or both --display and --gcode, by name,
    before the world is entered."""
    if not args.ini.resolve().is_file():
        raise UsageError(f"{args.ini}: no such INI file")
    if args.timeout is not None and not 0 < args.timeout < 1e7:
        raise UsageError(f"--timeout {args.timeout:g}: must be between 0 and 1e7 s")
    if args.display is not None and args.gcode:
        raise UsageError("--display and --gcode: give one")
    for g in args.gcode or ():
        if not g.is_file():
            raise UsageError(f"--gcode {g}: no such file")


def _modules(work: Path, scratch: Path, kins: str) -> list | None:
    """The configuration's own kinematics module and the modules its HAL files load whose sources lie
    beside them (the effort feed-forward) compiled into the scratch folder (none when it ships no
    source); None, with halcompile's output on stderr, when it does not compile."""
    modules = []
    sources = [work / f"{kins}.c"] if (work / f"{kins}.c").is_file() else []
    for source in sources + world.hal_sources(work):
        built = world.build(source, scratch / "modules")
        if built.so is None:
            print(built.output, end="", file=sys.stderr)
            print(f"error: halcompile --compile {source.name} failed", file=sys.stderr)
            return None
        modules.append(built.so)
    return modules


def _shared_folders(scratch: Path, args) -> list:
    """The folders the world sees: the scratch copy, and the working folder and the G-code's folders
    when they are under /tmp (the rest of the file system is the world's own)."""
    return [
        scratch,
        *[
            p
            for p in (Path.cwd(), *(g.resolve().parent for g in args.gcode or ()))
            if p.is_relative_to("/tmp") and p != Path("/tmp")
        ],
    ]


def _give_x_display(env: dict, scratch: Path) -> list:
    """The X display for a GUI run: $DISPLAY and a copy of the cookie where the world sees it set in
    ``env``; the folders of its sockets returned, to be shared."""
    env["DISPLAY"] = os.environ["DISPLAY"]
    if os.path.isfile(os.environ.get("XAUTHORITY", "")):
        env["XAUTHORITY"] = str(shutil.copy(os.environ["XAUTHORITY"], scratch / "Xauthority"))
    return [X11] if X11.is_dir() else []
