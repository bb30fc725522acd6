"""Work run beside this process: a forked child computes a list while the caller goes on (the
check's two precisions hold to the reference independently, and each costs about half).

The child inherits everything by fork (nothing is pickled on the way in); its result comes back
through a pipe.  Where fork is not available the work runs at once, in this process."""

from __future__ import annotations

import multiprocessing
import traceback
from collections.abc import Callable
from typing import Any


class Beside:
    """``fn()`` (a list) computed in a forked child; :meth:`result` waits for it."""

    def __init__(self, fn: Callable[[], list[Any]]):
        self._value: list[Any] | None = None
        if "fork" not in multiprocessing.get_all_start_methods():
            self._value = fn()
            return
        ctx = multiprocessing.get_context("fork")
        self._recv, send = ctx.Pipe(duplex=False)

        def child() -> None:
            try:
                send.send(("ok", fn()))
            except BaseException:  # noqa: BLE001 (any failure is the caller's to report)
                send.send(("error", traceback.format_exc()))

        self._proc = ctx.Process(target=child, daemon=True)
        self._proc.start()
        send.close()

    def result(self) -> list[Any]:
        if self._value is not None:
            return self._value
        try:
            kind, value = self._recv.recv()
        except EOFError:
            kind, value = "error", "the child process died without a result"
        self._proc.join()
        if kind != "ok":
            raise RuntimeError(f"verification beside this process failed:\n{value}")
        self._value = value
        return value
