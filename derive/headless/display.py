"""What the headless display programs (``gcode.py``, ``sample.py``) share.  They run as scripts
under the Debian python (/usr/bin/python3, which has LinuxCNC's ``linuxcnc`` module) as LinuxCNC's
[DISPLAY] program, so they import this module by name from their own folder."""

import time

import linuxcnc


def connect():
    """LinuxCNC's status channel, polled once; ``linuxcnc.stat()`` can fail right at start-up."""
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
