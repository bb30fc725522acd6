"""What every backend shares: the render context, the templates and the printed view of a
lowered kernel that the templates read."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jinja2
import sympy as sp

from .. import __version__
from ..conventions.status import Status
from ..geometry import Geometry, GeometryError
from ..kernels import TOLERANCES, Flag, Let, Require, Workspace, dk_newton, templated, tool_point
from ..kernels.ir import printed_conditions
from ..lowering import OPS_COLUMNS, Lowered
from ..model.parallel import Derivation


class NotServed(GeometryError):
    """A geometry a backend cannot serve; ``key`` names the reason (see backends.render)."""


# the top-level templates/ folder, shipped inside the package as derive/templates
TEMPLATES = Path(__file__).resolve().parent.parent / "templates"


@dataclass
class RenderContext:
    """Everything a backend may render from: the geometry, its lowered kernels, the derivation,
    and the paper check's findings and identities (for the report)."""

    geo: Geometry
    lowered: list[Lowered]
    derivation: Derivation | None = None
    findings: list[Any] = field(default_factory=list)
    identities: list[Any] = field(default_factory=list)
    # the generated Python kernels, imported, for a backend that evaluates them (LinuxCNC's limits
    # and axis box): the pipeline supplies them, so that no backend runs another's output itself
    numeric: object = None
    # each backend's files, rendered once per context (the LinuxCNC backend copies the C backend's
    # files, the pipeline imports the Python backend's module), and the CPU seconds each render took
    rendered: dict[str, dict[str, str | bytes]] = field(default_factory=dict, repr=False)
    seconds: dict[str, float] = field(default_factory=dict, repr=False)

    def files_of(self, backend: Any) -> dict[str, str | bytes]:
        """``backend.render(self)``, rendered on the first call and remembered (a copy each time)."""
        if backend.NAME not in self.rendered:
            t0 = time.process_time()
            self.rendered[backend.NAME] = backend.render(self)
            self.seconds[backend.NAME] = time.process_time() - t0
        return dict(self.rendered[backend.NAME])

    @property
    def by_name(self) -> dict[str, Lowered]:
        return {low.kernel.name: low for low in self.lowered}

    def template_context(self, kernels: list[dict[str, Any]] | None = None) -> dict[str, Any]:
        """The banner's and headers' values, plus ``kernels`` (printed views, or the operation
        table when a backend prints no kernel)."""
        geo = self.geo
        return {
            "name": geo.name,
            "NAME": geo.name.upper(),
            "version": __version__,
            "geometry": geo,
            "geometry_hash": geo.sha256,
            "geometry_file": Path(geo.source).name if geo.source else "(inline)",
            "statuses": list[Any](Status),
            "ops_columns": OPS_COLUMNS,
            "geometry_py": repr(geo.canonical()),
            "dk": dk_newton.template_context(geo, geo.name.upper()),
            "fp": tool_point.template_context(geo),
            "kernels": kernels if kernels is not None else ops_table(self.lowered),
            "machine": machine_context(geo),
            "dynamics": dynamics_context(geo),
            "tolerances": TOLERANCES,
            "templated": templated(geo),
        }


def machine_context(geo: Geometry) -> dict[str, Any] | None:
    """What the templates print for the whole machine (None for the 3-dof parallel machine, whose
    files stay as they were): the number of wrist axes and of joints."""
    if not geo.has_machine:
        return None
    n = len(geo.wrist) if geo.wrist is not None else 0
    return {"wrist_axes": n, "joints": 3 + n}


def dynamics_context(geo: Geometry) -> dict[str, Any] | None:
    """What the templates print for the dynamics (None without a [dynamics]): the state's size."""
    if geo.dynamics is None:
        return None
    return {"dof": 3 + len(geo.wrist or ())}


def environment(root: Path = TEMPLATES) -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(root)),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


def ops_table(lowered: list[Lowered]) -> list[dict[str, Any]]:
    return [{"name": low.kernel.name, "ops": low.op_counts()} for low in lowered]


def kernel_views(lowered: list[Lowered], printer: Any) -> list[dict[str, Any]]:
    return [kernel_view(low, printer) for low in lowered]


def statement_views(statements: list[Any], pr: Any) -> list[dict[str, Any]]:
    """Assignments and checks printed by ``pr``, in order."""
    stmts = []
    for st in statements:
        if isinstance(st, Let):
            stmts.append({"kind": "let", "name": st.sym.name, "expr": pr.doprint(st.expr)})
        else:
            kind = "require" if isinstance(st, Require) else "flag" if isinstance(st, Flag) else "workspace"
            first = st.first if isinstance(st, Require) else ()
            stmts.append(
                {
                    "kind": kind,
                    "cond": pr.conditions(st.conds),
                    "status": st.status.name if not isinstance(st, Workspace) else "",
                    "why": getattr(st, "why", ""),
                    # the conditions of a finiteness test taken off the common path (derive.lowering)
                    "first": pr.conditions(first) if first else "",
                    "first_why": getattr(st, "first_why", ""),
                }
            )
    return stmts


def _used(statements: list[Any], stores: list[Any]) -> set[str]:
    """The names the statements and stores read."""
    used = set()
    for st in statements:
        if isinstance(st, Let):
            free = st.expr.free_symbols
        else:
            free = set().union(*(c.lhs.free_symbols | sp.sympify(c.rhs).free_symbols for c in printed_conditions(st)))
        used |= {x.name for x in free}
    for _, _, e in stores:
        used |= {x.name for x in e.free_symbols}
    return used


def _store_views(low: Lowered, stores: list[Any], pr: Any) -> list[dict[str, Any]]:
    shaped = {a.name: bool(a.shape) for a in low.kernel.outputs}
    return [{"arg": a, "index": j, "array": shaped[a], "expr": pr.doprint(e)} for a, j, e in stores]


def box_view(low: Lowered, pr: Any) -> dict[str, Any] | None:
    """The box path of a kernel whose checks of p are proven in the box (derive.envelope.box_proof), printed
    by ``pr``: the assignments the box test reads, the test, then the rest; None without a proof."""
    box = low.box
    if box is None or not box.proven:
        return None
    after = statement_views(box.statements, pr)
    return {
        "prelude": statement_views(box.prelude, pr),
        "gate": pr.conditions(box.gate),
        "statements": after,
        "stores": _store_views(low, box.stores, pr),
        "used": _used(box.prelude + box.statements + [Workspace(box.gate)], box.stores),
        "tolerance": box.uses_tolerance,
    }


def kernel_view(low: Lowered, pr: Any) -> dict[str, Any]:
    """What a template needs of one lowered kernel, printed by ``pr``."""
    k = low.kernel
    stmts = statement_views(low.statements, pr)
    used = _used(low.statements, low.stores)
    stores = _store_views(low, low.stores, pr)
    return {
        "name": k.name,
        "summary": k.summary,
        "equation": k.equation,
        "inputs": k.inputs,
        "outputs": k.outputs,
        "statements": stmts,
        "stores": stores,
        "used": used,
        "ops": low.op_counts(),
        "notes": k.notes,
        "flags": any(st["kind"] == "flag" for st in stmts),
        "written_on": [s.name for s in k.written_on],
        "box": box_view(low, pr),
    }
