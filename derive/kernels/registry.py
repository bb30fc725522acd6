"""The one list of generated functions: each kernel's name, how it is built, what it must
compute (its reference) and where else it goes.

Adding a kernel means adding its builder (a method of :class:`derive.kernels.builder.Builder`,
or a function of one, as in :mod:`derive.kernels.tool`), its reference
(:mod:`derive.kernels.references`), one row here and its op budget (``tests/op_budget.json``);
the backends, the verification, the harnesses and the benchmark all take the list from here.

A row may apply to some geometries only (``applies``): the whole machine's kernels exist for a
geometry with a ``[wrist]`` (or a rigid ``[tool]``), so the 3-dof geometries' files are as they
were.  :data:`TEMPLATED` lists the public functions written in templates instead (an iteration
does not fit a straight-line kernel): ``dk_newton`` always, ``tool_fk`` with a wrist,
``p_of_tool_point`` for a rigid tool.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..geometry import Geometry
from ..model import parallel as M
from . import dynamics, tool, tool_point, world
from . import references as ref
from . import tool_references as tref
from . import world_references as wref
from .builder import Builder
from .ir import Kernel


def _always(geo: Geometry) -> bool:
    return True


@dataclass(frozen=True)
class KernelSpec:
    name: str
    build: Callable[[Builder], Kernel]
    reference: Callable[..., Any] | None  # (model values, args) -> (outputs, scales, kappa); machine:
    # (machine reference, args, precision) -> tool_references.Outcome
    casadi: bool = False  # exported as a saved CasADi function
    bench: bool = False  # timed by `make bench`
    applies: Callable[[Geometry], bool] = _always  # generated for this geometry
    machine: bool = False  # the reference reads the whole machine's model
    dynamics: bool = False  # verified by derive.verification.dynamics (its own references)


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
    KernelSpec("cldk_step_inverse", lambda b: b.cldk_step("inverse"), ref.cldk_step_inverse, casadi=True, bench=True),
    KernelSpec(
        "cldk_step_transpose", lambda b: b.cldk_step("transpose"), ref.cldk_step_transpose, casadi=True, bench=True
    ),
    KernelSpec("ratios", Builder.ratios, ref.ratios, casadi=True),
    KernelSpec("manipulability", Builder.manipulability, ref.manipulability),
    KernelSpec("tool_pose", tool.tool_pose, tref.tool_pose, casadi=True, applies=tool.applies, machine=True),
    KernelSpec("tool_ik", tool.tool_ik, tref.tool_ik, casadi=True, applies=tool.applies, machine=True),
    KernelSpec(
        "tool_jacobian", tool.tool_jacobian, tref.tool_jacobian, casadi=True, applies=tool.has_wrist, machine=True
    ),
    KernelSpec("p_of_pose", tool.p_of_pose, tref.p_of_pose, applies=tool.has_wrist, machine=True),
    KernelSpec("world_rotation", world.world_rotation, wref.world_rotation, applies=world.applies, machine=True),
    KernelSpec("world_angles", world.world_angles, wref.world_angles, applies=world.applies, machine=True),
    KernelSpec(
        "inverse_dynamics", dynamics.inverse_dynamics, None, casadi=True, applies=dynamics.applies, dynamics=True
    ),
    KernelSpec(
        "forward_dynamics", dynamics.forward_dynamics, None, casadi=True, applies=dynamics.applies, dynamics=True
    ),
    KernelSpec("gravity_forces", dynamics.gravity_forces, None, casadi=True, applies=dynamics.applies, dynamics=True),
    KernelSpec("inertia_matrix", dynamics.inertia_matrix, None, casadi=True, applies=dynamics.applies, dynamics=True),
    KernelSpec("p_motion", dynamics.p_motion, None, applies=dynamics.applies, dynamics=True),
)
BY_NAME = {s.name: s for s in SPECS}


@dataclass(frozen=True)
class TemplatedSpec:
    """A public function written in templates: its C declaration and definition, its Python twin."""

    name: str
    header: str
    source: str
    python: str
    applies: Callable[[Geometry], bool] = _always


TEMPLATED = (
    TemplatedSpec("dk_newton", "c/dk_newton.h.j2", "c/dk_newton.c.j2", "python/dk_newton.py.j2"),
    TemplatedSpec("tool_fk", "c/tool_fk.h.j2", "c/tool_fk.c.j2", "python/tool_fk.py.j2", tool.has_wrist),
    TemplatedSpec(
        "p_of_tool_point", "c/tool_point.h.j2", "c/tool_point.c.j2", "python/tool_point.py.j2", tool_point.applies
    ),
)


def specs(geo: Geometry) -> list[KernelSpec]:
    """The rows of the list that apply to ``geo``, in the order of the C API."""
    return [s for s in SPECS if s.applies(geo)]


def templated(geo: Geometry) -> list[TemplatedSpec]:
    return [t for t in TEMPLATED if t.applies(geo)]


def build(deriv: M.Derivation, structured: bool = True, names: Any = None) -> list[Kernel]:
    """The kernels of one geometry, in the order of the C API (``names``: only those)."""
    builder = Builder(deriv, structured)
    return [s.build(builder) for s in specs(deriv.geometry) if names is None or s.name in names]
