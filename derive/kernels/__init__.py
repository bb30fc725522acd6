"""The generated functions as straight-line programs: the IR (:mod:`.ir`), how each is built
from the model (:mod:`.builder`), what each must compute (:mod:`.references`) and the one list
of them (:mod:`.registry`)."""

from .builder import Builder
from .ir import (
    ATAN2,
    NEAREST,
    ORTHONORMAL_TOL,
    REACH_TOL,
    SINGULAR_TOL2,
    TOLERANCES,
    Arg,
    Cond,
    Flag,
    Kernel,
    Let,
    Require,
    Workspace,
    finite,
    present,
    select,
)
from .registry import BY_NAME, SPECS, TEMPLATED, KernelSpec, TemplatedSpec, build, specs, templated

__all__ = [
    "ATAN2",
    "BY_NAME",
    "NEAREST",
    "ORTHONORMAL_TOL",
    "REACH_TOL",
    "SINGULAR_TOL2",
    "SPECS",
    "TOLERANCES",
    "Arg",
    "Builder",
    "Cond",
    "Flag",
    "Kernel",
    "KernelSpec",
    "Let",
    "Require",
    "Workspace",
    "build",
    "finite",
    "present",
    "select",
    "specs",
    "TEMPLATED",
    "TemplatedSpec",
    "templated",
]
