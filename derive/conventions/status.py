"""The status every generated function returns: one enum, rendered into the C header's enum and
the Python module's ``Status``, and used by every check, analysis and command."""

from __future__ import annotations

import enum


class Status(enum.IntEnum):
    OK = 0
    OUTSIDE_WORKSPACE = 1
    SINGULAR = 2
    INVALID_INPUT = 3
    NOT_CONVERGED = 4

    @property
    def meaning(self) -> str:
        return MEANINGS[self]


MEANINGS = {
    Status.OK: "",
    Status.OUTSIDE_WORKSPACE: "outputs written; the pose is outside the geometry's workspace",
    Status.SINGULAR: "outputs untouched: a matrix to invert is singular here",
    Status.INVALID_INPUT: "outputs untouched: NaN/inf, a pose the parametrisation excludes, or a result "
    "that would overflow",
    Status.NOT_CONVERGED: "iterative solvers",
}

# The statuses after which a function's outputs are defined (written and finite).
DEFINED = (Status.OK, Status.OUTSIDE_WORKSPACE)


def name(code: int) -> str:
    """The status's name for a code, or the code itself when it is not one."""
    try:
        return Status(int(code)).name
    except ValueError:
        return str(code)
