#!/usr/bin/python3
"""A headless display program: LinuxCNC runs it last (``gcode.py FILE.ngc ... -ini FILE.ini``) and
shuts down when it exits.  ``python -m derive.headless --gcode`` makes it the [DISPLAY] program.

It turns the machine on, homes all joints, then runs each G-code file in AUTO mode to its end and
prints one line for it: the file, the seconds it ran and where the machine stopped (the
commanded position, [TRAJ] COORDINATES' axes) and every message of LinuxCNC's error channel
after it.  Exit 0 when every file ran without an error message, 1 otherwise, 2 when the machine
could not be brought up.  It runs under the Debian python (/usr/bin/python3), which has
LinuxCNC's ``linuxcnc`` module; only the standard library otherwise.
"""

import sys
import time

import linuxcnc
from display import connect  # this folder's (the script's own)

STEP_TIMEOUT = 30.0  # s for the machine to come on and to home
PROGRAM_TIMEOUT = 3600.0  # s for one program


def main(argv):
    files = [a for i, a in enumerate(argv) if a != "-ini" and (i == 0 or argv[i - 1] != "-ini")]
    try:
        stat = connect()
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cmd, err = linuxcnc.command(), linuxcnc.error_channel()
    errors = []

    def until(cond, timeout):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            stat.poll()
            msg = err.poll()
            if msg:
                errors.append(msg[1])
            if cond():
                return True
            time.sleep(0.005)
        return False

    cmd.state(linuxcnc.STATE_ESTOP_RESET)
    cmd.state(linuxcnc.STATE_ON)
    if not until(lambda: stat.task_state == linuxcnc.STATE_ON, STEP_TIMEOUT):
        print(f"error: the machine did not come on; {errors}", file=sys.stderr)
        return 2
    cmd.mode(linuxcnc.MODE_MANUAL)
    cmd.wait_complete()
    cmd.home(-1)
    if not until(lambda: all(stat.homed[: stat.joints]), STEP_TIMEOUT):
        print(f"error: homing did not finish; {errors}", file=sys.stderr)
        return 2
    letters = [a for a in "XYZABCUVW" if stat.axis_mask & (1 << "XYZABCUVW".index(a))]
    failed = False
    for path in files:
        errors.clear()
        cmd.mode(linuxcnc.MODE_AUTO)
        cmd.wait_complete()
        cmd.program_open(path)
        cmd.wait_complete()
        t0 = time.monotonic()
        cmd.auto(linuxcnc.AUTO_RUN, 0)
        until(lambda: stat.interp_state != linuxcnc.INTERP_IDLE, 1.0)
        done = until(
            lambda: stat.interp_state == linuxcnc.INTERP_IDLE and stat.queue == 0 and stat.inpos, PROGRAM_TIMEOUT
        )
        until(lambda: False, 0.05)  # messages that follow the end
        at = " ".join(f"{a}{round(stat.position['XYZABCUVW'.index(a)], 6) + 0.0:.6f}" for a in letters)
        state = "done" if done else f"still running after {PROGRAM_TIMEOUT:g} s"
        print(f"{path}: {state} in {time.monotonic() - t0:.2f} s, at {at}; {len(errors)} error(s)", flush=True)
        for e in errors:
            print(f"  {e}", flush=True)
        failed |= bool(errors) or not done
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
