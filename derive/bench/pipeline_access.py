"""The benchmark's one door into the generator: every internal of ``derive`` that the bench uses.

The rest of ``derive.bench`` imports the pipeline only through this module, so that a change of
the generator's layout (module names, where the C printer or the runtime loader live) needs new
import lines here and nowhere else.  What each name is:

ROOT, TEMPLATES       the repository root; the bench's templates (``templates/bench/``)
MARKER                the ``made_by`` value of a folder or file this generator wrote
geometry, model       loading a geometry file; the SymPy derivation
Machine               the whole machine's model (wrist axes, tool) of a geometry with a [wrist]
build_kernels         the kernels' IR, ours (``structured=True``) or in the model's formulation
Kernel, Arg, Let, ... the IR's statements; NEAREST, present, the tolerance symbols and TOLERANCES
lower, c_view         CSE and scheduling of one kernel; what the C template prints of it
random_inputs         random workspace poses with matching CLDK inputs
import_python         import a generated Python module from its path
build_c               compile a generated C file into a shared library
to_sx                 SymPy expression -> CasADi SX
check_folder, ...     the output-safety rule of ``derive.output``; UsageError, EXIT_BAD_INPUT
"""

from __future__ import annotations

from pathlib import Path

from .. import geometry  # noqa: F401  (re-exported)
from ..autodiff.sx import to_sx  # noqa: F401
from ..backends.c import CPrinter
from ..backends.common import TEMPLATES as _TEMPLATES
from ..backends.common import kernel_view
from ..conventions.errors import EXIT_BAD_INPUT, UsageError  # noqa: F401
from ..kernels import (  # noqa: F401  # noqa: F401
    ATAN2,
    NEAREST,
    ORTHONORMAL_TOL,
    REACH_TOL,
    SINGULAR_TOL2,
    TOLERANCES,
    Arg,
    Builder,
    Kernel,
    Let,
    Require,
    Workspace,
    present,
)
from ..kernels import build as build_kernels  # noqa: F401
from ..kernels.builder import Spherical  # noqa: F401
from ..lowering import lower  # noqa: F401
from ..machine.model import Machine  # noqa: F401
from ..model import parallel as model  # noqa: F401  (re-exported)
from ..output import MARKER, check_file, check_folder, read_tree, write_file, write_tree  # noqa: F401
from ..runtime import compile_library as build_c  # noqa: F401
from ..runtime import import_python  # noqa: F401
from ..verification import random_inputs  # noqa: F401

ROOT = Path.cwd()
TEMPLATES = _TEMPLATES / "bench"


def c_view(low, prefix: str) -> dict:
    """What the C template prints of a lowered kernel (statements, stores, inputs read)."""
    return kernel_view(low, CPrinter(prefix))


def spherical(deriv, p_syms) -> tuple[Spherical, dict]:
    """The kernels' own trig-free rewriter for functions of p (sin/cos of alpha and beta, and r, in
    terms of p, rho and r), and the assignments that define rho and r ({symbol: expression}, in
    order: rho2, r2, rho, r, ...), taken from the prelude every p-kernel starts with."""
    k = Kernel("scratch", "", "", [Arg("p", tuple(p_syms), "")])
    sph = Builder(deriv).from_p(k, p_syms)
    return sph, {st.sym: st.expr for st in k.body if isinstance(st, Let)}


def constants(k: Kernel) -> dict:
    """{symbol: number} of what a kernel reads besides its inputs: the tolerance macros (double's
    values) and ``has_<arg>`` = 1 of each optional input (the rivals are always given it)."""
    tol = {n: float(v) for n, v in TOLERANCES["double"].items()}
    out = {
        SINGULAR_TOL2: tol["SINGULAR_TOL"] ** 2,
        ORTHONORMAL_TOL: tol["ORTHONORMAL_TOL"],
        REACH_TOL: tol["REACH_TOL"],
    }
    out.update({present(a.name): 1.0 for a in k.inputs if getattr(a, "optional", False)})
    return out
