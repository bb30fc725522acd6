#!/usr/bin/python3
"""The bystander's display program: a stand-in for a user working in their own LinuxCNC.

    bystander.py -ini FILE.ini STATE.json STOP

LinuxCNC runs it as the [DISPLAY] program (the test passes STATE and STOP through the INI's
DISPLAY line) and shuts down when it exits.  It turns the machine on, homes, then moves X back and
forth by MDI between -50 and 50 mm until the file STOP exists.  After every move it rewrites
STATE.json: the moves completed, the task state, whether all joints are homed, the position and
every error-channel message; on a failure of its own, "failure" (and exit 1).
"""
import json
import os
import sys
import time
import traceback

import linuxcnc

TIMEOUT = 30.0           # s for one step (machine on, homing, one move); the test waits longer


def write(path, state):
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(state, fh)
    os.replace(tmp, path)


def main():
    args = [a for a in sys.argv[1:]]
    ini = args.pop(args.index("-ini") + 1)
    args.remove("-ini")
    state_path, stop = args
    state = {"ini": ini, "moves": 0, "errors": [], "pid": os.getpid()}
    code = 0
    try:
        for _ in range(100):                       # linuxcnc.stat() can fail once at start-up
            try:
                stat = linuxcnc.stat()
                stat.poll()
                break
            except Exception:                      # noqa: BLE001
                time.sleep(0.05)
        cmd, err = linuxcnc.command(), linuxcnc.error_channel()

        def until(cond, what):
            t0 = time.monotonic()
            while time.monotonic() - t0 < TIMEOUT:
                stat.poll()
                msg = err.poll()
                if msg:
                    state["errors"].append(msg[1])
                if cond():
                    return
                time.sleep(0.005)
            raise RuntimeError(f"timeout waiting for {what}")

        cmd.state(linuxcnc.STATE_ESTOP_RESET)
        cmd.state(linuxcnc.STATE_ON)
        until(lambda: stat.task_state == linuxcnc.STATE_ON, "machine on")
        cmd.mode(linuxcnc.MODE_MANUAL)
        cmd.wait_complete()
        cmd.home(-1)
        until(lambda: all(stat.homed[:3]), "homing")
        cmd.mode(linuxcnc.MODE_MDI)
        cmd.wait_complete()
        x = 50.0
        while not os.path.exists(stop):
            cmd.mdi(f"G1 X{x:.1f} F6000")
            cmd.wait_complete()
            until(lambda: stat.interp_state == linuxcnc.INTERP_IDLE and stat.inpos
                  and abs(stat.position[0] - x) < 1e-9, f"the move to X{x}")
            state.update(moves=state["moves"] + 1, task_state=stat.task_state, homed=list(stat.homed[:3]),
                         position=list(stat.position[:3]))
            write(state_path, state)
            x = -x
    except Exception:                              # noqa: BLE001 (recorded for the test)
        state["failure"] = traceback.format_exc()
        code = 1
    write(state_path, state)
    return code


if __name__ == "__main__":
    sys.exit(main())
