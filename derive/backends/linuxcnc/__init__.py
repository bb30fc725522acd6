"""The LinuxCNC backend: a kinematics module and a simulation configuration in ``linuxcnc/``.

``python -m derive regenerate`` writes it with the rest of the output folder; ``python -m
derive linuxcnc`` rewrites it alone.  The folder has its own ``manifest.json``:

* ``<name>kins.c``: a LinuxCNC 2.9 kinematics module for ``halcompile --install``, built on the
  generated C kernels, which sit beside it byte for byte (``<name>.h``, ``<name>.c``) and which it
  ``#include``s.  Without a wrist: world X, Y, Z are the position of O_3 in frame 0 (mm), joints
  0, 1, 2 the leg lengths q1, q2, q3 (mm).  ``kinematicsInverse`` is ``<name>_ik_p``; ``kinematicsForward`` is
  ``<name>_dk_newton`` warm-started from the pose LinuxCNC passes in (its previous result), then
  from the workspace centre if that fails, each attempt at most :data:`FORWARD_MAX_ITER` steps.
* ``<name>.ini``, ``<name>.hal``, ``<name>.tbl``, ``<name>.var``: a simulation configuration
  (simulated motors: each joint's command loops back as its feedback), with the limits
  :func:`derive.envelope.parallel.configuration` computes from the geometry with the generated Python kernels.
* ``README.md``: installing the module into one's own LinuxCNC and adapting the configuration.
* ``<name>dyn.c`` (a geometry with ``[dynamics]`` only): a realtime HAL component computing every
  joint's effort feed-forward from the joints' commanded position, velocity and acceleration each
  servo cycle (``templates/linuxcnc/dynamics.c.j2``: dk_newton seeded by its last p, p_motion,
  inverse_dynamics), loaded and fed by the ``.hal`` file.

For a geometry with a ``[wrist]`` the folder configures the whole machine (:mod:`derive.envelope.whole`: joints,
axes, home and the tool-point box; ``templates/linuxcnc/kins_wrist.c.j2``: the module on
``tool_ik`` and ``tool_fk``): X, Y, Z the tool point (moved by the ``<name>kins.tool-length`` pin
along the tool axis), A, B, C in degrees with R_tool = Rz(C) Ry(B) Rx(A) for a three-axis wrist,
A, B the tool axis Ry(B) Rx(A) e_z for a two-axis head, joints 3.. the wrist angles in degrees.
For a rigid tool (a ``[tool]`` without a ``[wrist]``) the same module template serves with no
wrist (:func:`.whole.rigid_configuration`): X, Y, Z the tool point (the pin as above), three joints the
leg readings, kinematicsInverse ``<name>_tool_ik`` (at a tool length L != 0 a fixed-point solve
for the platform position, then ``<name>_ik_p``), kinematicsForward ``<name>_dk_newton`` then
``<name>_tool_pose``.  The 3-axis machine's limits are in :mod:`derive.envelope.parallel`.  A geometry it cannot
configure (a three-axis wrist whose first or last axis cannot turn a full circle, no box around
the home pose) raises :class:`~derive.backends.common.NotServed` naming the key: ``regenerate`` leaves
``linuxcnc/`` out, ``python -m derive linuxcnc`` exits 2.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

from ... import __version__
from ...conventions.status import DEFINED
from ...envelope import whole
from ...envelope.parallel import (  # noqa: F401
    AXIS_CHECK_MM,
    AXIS_MARGIN_MM,
    AXIS_ROUND_MM,
    HOME_CLEARANCE_MM,
    JOINT_MARGIN_MM,
    SIM_SERVO_PERIOD_NS,
    Axis,
    Configuration,
    Joint,
    box_inside,
    configuration,
)
from ...kernels import dk_newton
from ...output import MANIFEST, MARKER, as_bytes
from .. import c
from ..common import NotServed, RenderContext, environment
from .pins import MachineKind, pins

NAME = FOLDER = "linuxcnc"
TEMPLATES = "linuxcnc"

# Forward kinematics per call: at most this many Newton steps from the pose LinuxCNC passes in,
# then as many from the workspace centre if needed.  Documented in the module's header comment,
# the folder's README and docs/linuxcnc.md.
FORWARD_MAX_ITER = dk_newton.MAX_ITER

# --- rendering ------------------------------------------------------------------------------------


def _num(v: float, digits: int = 3) -> str:
    """A limit for the INI file: fixed decimals, no negative zero."""
    text = f"{v:.{digits}f}"
    return text.lstrip("-") if float(text) == 0.0 else text


def _exact(v: float) -> str:
    """A value read back exactly (shortest repr)."""
    return repr(float(v) + 0.0)


def render(ctx: RenderContext) -> dict[str, bytes]:
    """Every file of ``linuxcnc/``: the module and the configuration, on the C backend's kernels
    (copied beside the module unchanged), with limits computed from the generated Python kernels
    that the pipeline supplies (``ctx.numeric``), by the machine's envelope (:mod:`derive.envelope`).
    Raises :class:`NotServed` (naming the key) for a geometry it cannot configure."""
    try:
        whole.precheck(ctx.geo)
        if ctx.numeric is None:
            raise ValueError("the LinuxCNC backend reads the generated Python kernels from the render context")
        files = folder(
            ctx.geo, {k: as_bytes(v) for k, v in ctx.files_of(c).items()}, ctx.numeric, ctx.template_context([])
        )
    except whole.NotConfigurable as exc:
        raise NotServed(exc.key, exc.problem, exc.source) from None
    return {f"{FOLDER}/{rel}": data for rel, data in files.items()}


def folder(geo: Any, c_files: dict[str, bytes], kernels: Any, banner: dict[str, Any]) -> dict[str, bytes]:
    """The files of the folder, from the generated C (``c_files``) and Python module (``kernels``)."""
    name = geo.name
    header, source = f"c/{name}.h", f"c/{name}.c"
    kind = MachineKind.of(geo)
    mach = configuration(geo, kernels) if kind is MachineKind.PARALLEL else whole.configuration(geo, kernels)
    env = environment()
    ctx: dict[str, Any] = dict(
        banner,
        machine=mach,
        kind=kind,
        Kind=MachineKind,
        defined=DEFINED,
        pins=pins(kind, name.upper(), whole.TURN_LIMIT_DEG),
        joints_c="3" if kind in (MachineKind.PARALLEL, MachineKind.RIGID_TOOL) else f"{name.upper()}_JOINTS",
        num=_num,
        exact=_exact,
        module=f"{name}kins",
        max_iter=FORWARD_MAX_ITER,
        servo_period=SIM_SERVO_PERIOD_NS,
        joint_margin=JOINT_MARGIN_MM,
        axis_margin=AXIS_MARGIN_MM,
        axis_round=AXIS_ROUND_MM,
        axis_check=AXIS_CHECK_MM,
        home_clearance=HOME_CLEARANCE_MM,
        c_sha={p: hashlib.sha256(c_files[p]).hexdigest() for p in (header, source)},
        w=mach.whole,
        w_angular_velocity=whole.SIM_ANGULAR_VELOCITY,
        w_angular_acceleration=whole.SIM_ANGULAR_ACCELERATION,
        turn_deg=whole.TURN_LIMIT_DEG,
        turn_rad=math.radians(whole.TURN_LIMIT_DEG),
        near=whole.WRIST_NEAR,
        near_deg=whole.WRIST_NEAR_DEG,
        singular_terms=whole.singular_terms(geo).tolist() if geo.wrist is not None else None,
        home_distance_deg=whole.home_wrist_distance_deg(geo) if geo.wrist is not None else None,
        fp_max_iter=whole.RIGID_FP_MAX_ITER,
        fp_tol=whole.RIGID_FP_TOL,
        dynamics=geo.dynamics is not None,
        dyn_module=f"{name}dyn",
        dyn_n=len(geo.wrist or ()),
    )
    files: dict[str, bytes] = {
        f"{name}.h": c_files[header],
        f"{name}.c": c_files[source],
    }
    kins = kind.template
    for template, target in (
        (kins, f"{name}kins.c"),
        ("machine.ini.j2", f"{name}.ini"),
        ("machine.hal.j2", f"{name}.hal"),
        ("tool.tbl.j2", f"{name}.tbl"),
        ("machine.var.j2", f"{name}.var"),
        ("README.md.j2", "README.md"),
        *((("dynamics.c.j2", f"{name}dyn.c"),) if geo.dynamics is not None else ()),
    ):
        files[target] = as_bytes(env.get_template(f"{TEMPLATES}/{template}").render(**ctx))
    manifest = {
        "made_by": MARKER,
        "generator": f"derive {__version__}",
        "geometry": {"name": name, "sha256": geo.sha256, "file": ctx["geometry_file"]},
        "kernels": {p: ctx["c_sha"][p] for p in (header, source)},
        "files": {p: hashlib.sha256(t).hexdigest() for p, t in sorted(files.items())},
    }
    files[MANIFEST] = as_bytes(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return files
