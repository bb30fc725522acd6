"""The kinds of machine the LinuxCNC module serves and the HAL pins it makes: one table, which
the module's template renders in one loop for each of its four uses (the header comment, the
pin structure, making the pins and setting them to zero)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any


class MachineKind(Enum):
    """What the module drives (the value names it in the module's header comment)."""

    PARALLEL = "parallel"  # the 3-dof parallel machine: world X, Y, Z = O_3
    RIGID_TOOL = "rigid"  # a [tool] on the platform, no wrist
    HEAD = "head"  # a two-axis wrist: A, B
    WRIST = "wrist"  # a three-axis wrist: A, B, C

    @classmethod
    def of(cls, geo: Any) -> MachineKind:
        if geo.wrist is not None:
            return cls.WRIST if len(geo.wrist) == 3 else cls.HEAD
        return cls.RIGID_TOOL if geo.tool is not None else cls.PARALLEL

    @property
    def template(self) -> str:
        """The module's template: kins_base.c.j2 with this kind's blocks (a head and a wrist share)."""
        return {MachineKind.PARALLEL: "kins_parallel.c.j2", MachineKind.RIGID_TOOL: "kins_rigid.c.j2"}.get(
            self, "kins_wrist.c.j2"
        )

    @property
    def has_tool(self) -> bool:
        """X, Y, Z are a tool point (moved by the tool-length pin), not O_3."""
        return self is not MachineKind.PARALLEL

    @property
    def orientation(self) -> str:
        """The world's orientation axes."""
        return {MachineKind.WRIST: "ABC", MachineKind.HEAD: "AB"}.get(self, "")


# HAL type -> (C type of the pin's pointer, the hal_pin_*_newf infix, its zero)
HAL_TYPES = {
    "s32": ("hal_s32_t", "s32", "0"),
    "u32": ("hal_u32_t", "u32", "0u"),
    "float": ("hal_float_t", "float", "0.0"),
}


@dataclass(frozen=True)
class Pin:
    name: str  # after "<module>.": "fwd-status"
    hal_type: str  # s32, u32, float
    direction: str  # out, in
    doc: str  # for the header comment

    @property
    def field(self) -> str:
        return self.name.replace("-", "_")

    @property
    def c_type(self) -> str:
        return HAL_TYPES[self.hal_type][0]

    @property
    def new(self) -> str:
        return HAL_TYPES[self.hal_type][1]

    @property
    def zero(self) -> str:
        return HAL_TYPES[self.hal_type][2]

    @property
    def hal_dir(self) -> str:
        return "HAL_OUT" if self.direction == "out" else "HAL_IN"


def pins(kind: MachineKind, macro: str, turn_limit_deg: float) -> tuple[Pin, ...]:
    """The module's pins for a machine kind, in the order they are made (``macro``: the geometry's
    macro prefix, ``turn_limit_deg``: the largest wrist joint move kinematicsInverse accepts)."""
    world = "the tool point's" if kind.has_tool else "O_3's"
    rows = [
        Pin("fwd-status", "s32", "out", f"status of the last forward call ({macro}_OK = 0, ...)"),
        Pin("fwd-iterations", "s32", "out", "Newton steps of the last forward call, over its attempts"),
        Pin("fwd-iterations-max", "s32", "out", "the most Newton steps any forward call took"),
        Pin("fwd-calls", "u32", "out", "forward calls"),
        Pin("fwd-fallbacks", "u32", "out", "forward calls that needed the workspace-centre attempt"),
        Pin("fwd-failures", "u32", "out", "forward calls that returned -1"),
    ]
    rows += [
        Pin(f"fwd-{c}", "float", "out", f"{world} {c.upper()} from the last successful forward call (mm)")
        for c in "xyz"
    ]
    rows += [
        Pin(f"fwd-{c}", "float", "out", f"the orientation's {c.upper()} from that call (deg)")
        for c in kind.orientation.lower()
    ]
    rows += [
        Pin("inv-status", "s32", "out", "status of the last inverse call"),
        Pin("inv-failures", "u32", "out", "inverse calls that returned -1"),
    ]
    if kind is MachineKind.RIGID_TOOL:
        rows.append(Pin("inv-steps-max", "s32", "out", "the most fixed-point steps an inverse call took (L != 0)"))
    if kind in (MachineKind.HEAD, MachineKind.WRIST):
        rows += [
            Pin("inv-singular", "u32", "out", "inverse calls refused near the wrist singularity (inv-status SINGULAR)"),
            Pin(
                "inv-turns",
                "u32",
                "out",
                f"inverse calls refused for a joint's move of more than {turn_limit_deg:g} deg",
            ),
        ]
    if kind.has_tool:
        rows.append(
            Pin(
                "tool-length",
                "float",
                "in",
                "L (mm): the controlled point lies L beyond the [tool] position "
                "along the tool z axis (0 when unconnected)",
            )
        )
    return tuple(rows)
