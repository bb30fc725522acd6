"""The generated functions as straight-line programs: the IR (:mod:`.ir`), how each is built
from the model (:mod:`.builder`), what each must compute (:mod:`.references`) and the one list
of them (:mod:`.registry`)."""
from .builder import Builder
from .ir import ATAN2, SINGULAR_TOL2, Arg, Cond, Kernel, Let, Require, Workspace, finite, select
from .registry import BY_NAME, SPECS, KernelSpec, build

__all__ = ["ATAN2", "BY_NAME", "SINGULAR_TOL2", "SPECS", "Arg", "Builder", "Cond", "Kernel", "KernelSpec", "Let",
           "Require", "Workspace", "build", "finite", "select"]
