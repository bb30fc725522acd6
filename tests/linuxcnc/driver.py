#!/usr/bin/python3
"""The test driver: LinuxCNC runs it as the [DISPLAY] program and shuts down when it exits.

    driver.py -ini FILE.ini SPEC.json

SPEC.json: {"out": RESULT.json, "kins": module name, "cfg": the sampler's type string,
"columns": [the sampled pins], "programs": [G-code files], optionally "joints" and "axes": how
many joints and world axes the status reports, 3 and 3 unless given, and "more": [{"cfg", "columns"}]
of the further samplers (sampler.1, ..), whose rows are joined to the first's} (a file, since
LinuxCNC cuts long INI values).
It runs under the Debian python (/usr/bin/python3), which has LinuxCNC's `linuxcnc` and `hal`
modules.  It turns the machine on, homes all joints (no switches: they home at once), then for
each program: switches to AUTO, opens and runs it, and records every servo cycle of the run
from the `sampler` FIFO (full double precision through hal.stream; `sampler.0.enable` is set
only while the program runs), every message of the error channel, and the status at the end.
Everything goes into RESULT.json; a failure of the driver itself is recorded there too
("driver_error") and makes it exit 1.
"""

import argparse
import contextlib
import json
import sys
import time
import traceback

import hal
import linuxcnc

HOME_TIMEOUT = 10.0
PROGRAM_TIMEOUT = 30.0
SETTLE = 0.05  # s recorded at rest after the program ended


def connect():
    """linuxcnc.stat() can fail once right at start-up: retry for a while.  (derive/headless/
    display.py has the same loop.  The driver runs under the Debian python from this folder, where
    ``derive`` is not importable, and tests/test_verify.py holds verify's run against this one, so
    it keeps its own.)"""
    last = None
    for _ in range(100):
        try:
            stat = linuxcnc.stat()
            stat.poll()
            return stat
        except Exception as exc:  # noqa: BLE001 (linuxcnc raises SystemError)
            last = exc
            time.sleep(0.05)
    raise RuntimeError(f"cannot connect to LinuxCNC: {last}")


class Run:
    def __init__(self, args):
        self.args = args
        self.stat = connect()
        self.cmd = linuxcnc.command()
        self.err = linuxcnc.error_channel()
        self.comp = hal.component("derive-driver")
        self.more = list(getattr(args, "more", []))
        if self.more:
            self.comp.newpin("enable", hal.HAL_BIT, hal.HAL_OUT)
        self.comp.ready()
        self.stream = hal.stream(self.comp, hal.sampler_base, args.cfg)
        self.streams = [hal.stream(self.comp, hal.sampler_base + 1 + k, g["cfg"]) for k, g in enumerate(self.more)]
        if self.more:
            # one signal enables every sampler: they start and stop in the same servo cycle
            hal.new_sig("derive-sampling", hal.HAL_BIT)
            hal.connect("derive-driver.enable", "derive-sampling")
            for k in range(1 + len(self.more)):
                hal.connect(f"sampler.{k}.enable", "derive-sampling")
        self.columns = list(args.columns) + [c for g in self.more for c in g["columns"]]
        self.kins = args.kins
        self.joints = getattr(args, "joints", 3)
        self.axes = getattr(args, "axes", 3)
        self.errors = []

    def drain_errors(self):
        while True:
            msg = self.err.poll()
            if not msg:
                return
            self.errors.append(msg[1])

    def pins(self):
        names = (
            "fwd-calls",
            "fwd-failures",
            "fwd-fallbacks",
            "fwd-iterations-max",
            "fwd-status",
            "inv-failures",
            "inv-status",
        )
        if self.joints > 3:
            names += ("inv-singular", "inv-turns", "tool-length")
        got = {n: hal.get_value(f"{self.kins}.{n}") for n in names}
        for n in ("tool-length", "inv-steps-max"):  # a rigid tool's module has these, the 3-axis one not
            if n not in got:
                with contextlib.suppress(Exception):  # hal raises a plain exception for a missing pin
                    got[n] = hal.get_value(f"{self.kins}.{n}")
        return got

    def status(self):
        s = self.stat
        s.poll()
        n, j = self.axes, self.joints
        return {
            "position": list(s.position[:n]),
            "actual_position": list(s.actual_position[:n]),
            "joint_position": list(s.joint_position[:j]),
            "joint_actual_position": list(s.joint_actual_position[:j]),
            "homed": list(s.homed[:j]),
            "task_state": s.task_state,
            "interp_state": s.interp_state,
            "motion_mode": s.motion_mode,
            "pins": self.pins(),
        }

    def wait(self, cond, timeout, what):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            self.stat.poll()
            if cond(self.stat):
                return
            self.drain_errors()
            time.sleep(0.005)
        raise RuntimeError(f"timeout waiting for {what}; errors: {self.errors}")

    def home(self):
        self.cmd.state(linuxcnc.STATE_ESTOP_RESET)
        self.cmd.wait_complete()
        self.cmd.state(linuxcnc.STATE_ON)
        self.cmd.wait_complete()
        self.wait(lambda s: s.task_state == linuxcnc.STATE_ON, HOME_TIMEOUT, "machine on")
        before = self.status()
        self.cmd.mode(linuxcnc.MODE_MANUAL)
        self.cmd.wait_complete()
        self.cmd.home(-1)
        self.cmd.wait_complete()
        self.wait(lambda s: all(s.homed[: self.joints]), HOME_TIMEOUT, "homing")
        time.sleep(0.1)
        self.drain_errors()
        return {"before": before, "after": self.status(), "errors": list(self.errors)}

    def read_samples(self, rows, more=None):
        """Append the first sampler's rows to ``rows`` and each further one's to ``more[k]``."""
        while True:
            row = self.stream.read()
            if row is None:
                break
            rows.append((self.stream.sampleno,) + tuple(row))
        for k, stream in enumerate(self.streams):
            while True:
                row = stream.read()
                if row is None:
                    break
                if more is not None:
                    more[k].append((stream.sampleno,) + tuple(row))

    def enable(self, on):
        if self.more:
            self.comp["enable"] = on
        else:
            hal.set_p("sampler.0.enable", "1" if on else "0")

    def joined(self, rows, more):
        """Each row of the first sampler with the further samplers' rows of the same cycle."""
        for k, extra in enumerate(more):
            if [r[0] for r in extra] != [r[0] for r in rows]:
                raise RuntimeError(f"sampler {k + 1}: {len(extra)} rows, the first {len(rows)}, or numbered apart")
        return [row + tuple(v for extra in more for v in extra[i][1:]) for i, row in enumerate(rows)]

    def program(self, path):
        self.errors = []
        self.cmd.mode(linuxcnc.MODE_AUTO)
        self.cmd.wait_complete()
        self.cmd.program_open(path)
        self.cmd.wait_complete()
        rows, more = [], [[] for _ in self.streams]
        self.read_samples([])  # anything left from before
        self.enable(True)
        t0 = time.monotonic()
        self.cmd.auto(linuxcnc.AUTO_RUN, 0)
        started = False
        while time.monotonic() - t0 < PROGRAM_TIMEOUT:
            self.read_samples(rows, more)
            self.stat.poll()
            self.drain_errors()
            if self.stat.interp_state != linuxcnc.INTERP_IDLE:
                started = True
            elif (started or time.monotonic() - t0 > 1.0) and self.stat.queue == 0 and self.stat.inpos:
                break
            time.sleep(0.001)
        else:
            raise RuntimeError(f"{path}: still running after {PROGRAM_TIMEOUT} s; errors: {self.errors}")
        elapsed = time.monotonic() - t0
        settle = time.monotonic()
        while time.monotonic() - settle < SETTLE:
            self.read_samples(rows, more)
            time.sleep(0.001)
        self.enable(False)
        time.sleep(0.01)
        self.read_samples(rows, more)
        self.drain_errors()
        return {
            "file": path,
            "columns": ["sampleno"] + self.columns,
            "samples": self.joined(rows, more),
            "overruns": sum(hal.get_value(f"sampler.{k}.overruns") for k in range(1 + len(self.streams))),
            "seconds": elapsed,
            "errors": list(self.errors),
            "final": self.status(),
        }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("-ini", required=True)
    ap.add_argument("spec")
    ns = ap.parse_args()
    with open(ns.spec, encoding="utf-8") as fh:
        args = argparse.Namespace(ini=ns.ini, **json.load(fh))
    result = {"ini": args.ini, "programs": []}
    code = 0
    try:
        run = Run(args)
        result["home"] = run.home()
        for path in args.programs:
            result["programs"].append(run.program(path))
        result["end"] = run.status()
    except Exception:  # noqa: BLE001 (recorded for the test)
        result["driver_error"] = traceback.format_exc()
        code = 1
    with open(args.out, "w", encoding="utf-8") as fh:
        json.dump(result, fh)
    return code


if __name__ == "__main__":
    sys.exit(main())
