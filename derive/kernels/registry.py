"""The one list of generated functions: each kernel's name, how it is built, what it must
compute (its reference) and where else it goes.

Adding a kernel means adding its builder (a method of :class:`derive.kernels.builder.Builder`),
its reference (:mod:`derive.kernels.references`), one row here and its op budget
(``tests/op_budget.json``); the backends, the verification, the harnesses and the benchmark all
take the list from here.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .. import model as M
from . import references as ref
from .builder import Builder
from .ir import Kernel


@dataclass(frozen=True)
class KernelSpec:
    name: str
    build: Callable[[Builder], Kernel]
    reference: Callable                 # (model values, args) -> (outputs, scales, kappa)
    casadi: bool = False                # exported as a saved CasADi function
    bench: bool = False                 # timed by `make bench`


SPECS = (
    KernelSpec("p_of_x", Builder.p_of_x, ref.model_value("p")),
    KernelSpec("x_of_p", Builder.x_of_p, ref.x_of_p),
    KernelSpec("rotation", Builder.rotation, ref.model_value("R")),
    KernelSpec("ik_x", Builder.ik_x, ref.model_value("q"), casadi=True),
    KernelSpec("ik_p", Builder.ik_p, ref.model_value("q"), casadi=True, bench=True),
    KernelSpec("jinv_analytic", Builder.jinv_analytic, ref.model_value("JA")),
    KernelSpec("ta", Builder.ta, ref.model_value("TA"), casadi=True),
    KernelSpec("jinv", Builder.jinv, ref.jinv, casadi=True, bench=True),
    KernelSpec("jacobian", Builder.jacobian, ref.jacobian, casadi=True, bench=True),
    KernelSpec("statics", Builder.statics, ref.statics),
    KernelSpec("cldk_step_inverse", lambda b: b.cldk_step("inverse"), ref.cldk_step_inverse, casadi=True,
               bench=True),
    KernelSpec("cldk_step_transpose", lambda b: b.cldk_step("transpose"), ref.cldk_step_transpose, casadi=True,
               bench=True),
    KernelSpec("ratios", Builder.ratios, ref.ratios, casadi=True),
    KernelSpec("manipulability", Builder.manipulability, ref.manipulability),
)
BY_NAME = {s.name: s for s in SPECS}


def build(deriv: M.Derivation, structured: bool = True, names=None) -> list[Kernel]:
    """The kernels of one geometry, in the order of the C API (``names``: only those)."""
    builder = Builder(deriv, structured)
    return [s.build(builder) for s in SPECS if names is None or s.name in names]
