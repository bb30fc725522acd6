#!/usr/bin/python3
"""A headless display program that records one G-code program's run, servo cycle by servo cycle:
LinuxCNC runs it last (``sample.py SPEC.json -ini FILE.ini``) and shuts down when it exits.
:mod:`derive.headless.verify` makes it the [DISPLAY] program.

SPEC.json: {"out": RESULT.json, "program": the G-code file, "cfg": the sampler's type string,
"columns": [the sampled pins], "joints": how many joints, "timeout": s for the program}.

It turns the machine on, homes all joints (no switches: they home at once), switches to AUTO,
enables the HAL ``sampler`` (fed by the HAL file :mod:`derive.headless.verify` adds, one row per
servo cycle) and runs the program to its end or until LinuxCNC stops it.  RESULT.json holds the
rows (full double precision through hal.stream), the sampler's overruns, every message of the
error channel with the number of rows read when it arrived and the status's motion line then,
and the seconds the program ran.  A failure of this program is recorded as "driver_error" (exit 1).
Runs under the Debian python (/usr/bin/python3), which has LinuxCNC's ``linuxcnc`` and ``hal``.
"""

import json
import sys
import time
import traceback

import hal
import linuxcnc
from display import connect  # this folder's (the script's own)

STEP_TIMEOUT = 30.0  # s for the machine to come on and to home
SETTLE = 0.05  # s recorded at rest after the program ended


class _Session:
    """LinuxCNC's status, command and error channels and the sampler's stream, drained together."""

    def __init__(self, spec):
        self.stat, self.cmd, self.err = connect(), linuxcnc.command(), linuxcnc.error_channel()
        comp = hal.component("derive-verify")
        comp.ready()
        self.comp = comp
        self.stream = hal.stream(comp, hal.sampler_base, spec["cfg"])
        self.rows, self.errors = [], []

    def drain(self):
        """Every sampled row and error message so far (each message with the rows before it)."""
        while (row := self.stream.read()) is not None:
            self.rows.append(list(row))
        while msg := self.err.poll():
            self.stat.poll()
            self.errors.append({"message": msg[1], "rows": len(self.rows), "motion_line": self.stat.motion_line})

    def until(self, cond, timeout, what):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            self.stat.poll()
            self.drain()
            if cond():
                return
            time.sleep(0.002)
        raise RuntimeError(f"timeout waiting for {what}; errors: {[e['message'] for e in self.errors]}")

    def home_and_open(self, spec):
        """Machine on, homed, the program opened; returns the errors homing raised."""
        stat, cmd = self.stat, self.cmd
        cmd.state(linuxcnc.STATE_ESTOP_RESET)
        cmd.state(linuxcnc.STATE_ON)
        self.until(lambda: stat.task_state == linuxcnc.STATE_ON, STEP_TIMEOUT, "the machine to come on")
        cmd.mode(linuxcnc.MODE_MANUAL)
        cmd.wait_complete()
        cmd.home(-1)
        self.until(lambda: all(stat.homed[: spec["joints"]]), STEP_TIMEOUT, "homing")
        cmd.mode(linuxcnc.MODE_AUTO)
        cmd.wait_complete()
        cmd.program_open(spec["program"])
        cmd.wait_complete()
        self.drain()
        self.rows.clear()
        homing_errors = list(self.errors)
        self.errors.clear()
        return homing_errors

    def run(self, timeout):
        """Run the open program to its end (or the timeout); (seconds, whether it ended)."""
        stat = self.stat
        t0 = time.monotonic()
        self.cmd.auto(linuxcnc.AUTO_RUN, 0)
        started = done = False
        while time.monotonic() - t0 < timeout:
            stat.poll()
            self.drain()
            if stat.interp_state != linuxcnc.INTERP_IDLE:
                started = True
            elif (started or time.monotonic() - t0 > 1.0) and stat.queue == 0 and stat.inpos:
                done = True
                break
            time.sleep(0.001)
        return time.monotonic() - t0, done


def record(spec):
    session = _Session(spec)
    homing_errors = session.home_and_open(spec)
    hal.set_p("sampler.0.enable", "1")
    seconds, done = session.run(spec["timeout"])
    settle = time.monotonic()
    while time.monotonic() - settle < SETTLE:
        session.drain()
        time.sleep(0.001)
    hal.set_p("sampler.0.enable", "0")
    time.sleep(0.01)
    session.drain()
    return {
        "rows": session.rows,
        "errors": session.errors,
        "homing_errors": homing_errors,
        "seconds": seconds,
        "done": done,
        "overruns": hal.get_value("sampler.0.overruns"),
    }


def main(argv):
    spec_path = next(a for i, a in enumerate(argv) if a != "-ini" and (i == 0 or argv[i - 1] != "-ini"))
    with open(spec_path, encoding="utf-8") as fh:
        spec = json.load(fh)
    try:
        result, code = record(spec), 0
    except Exception:  # noqa: BLE001 (recorded for the caller)
        result, code = {"driver_error": traceback.format_exc()}, 1
    with open(spec["out"], "w", encoding="utf-8") as fh:
        json.dump(result, fh)
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
