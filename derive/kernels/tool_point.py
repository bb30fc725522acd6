"""Constants of a rigid tool's point solve (``<name>_p_of_tool_point`` and its Python twin).

With a tool length L the controlled point is P = T(p) + L a(p), T(p) and a(p) the tool point and
tool z axis of ``tool_pose``; a(p) turns with the platform, so p is found by the fixed-point step
p <- p + (P - T(p) - L a(p)) from p = P (|P| - t0_z - L) / |P| (exact when the tool lies along the
radial link).  The step contracts because the platform turns by about |dp| / |p| per |dp|, which
moves the tool point by about |t0 + L e_z| / |p| |dp|, well below |dp| for a tool shorter than the
platform's distance from the base.  An iteration does not fit a straight-line kernel: the function
is written in templates (``templates/c/tool_point.*.j2``, ``templates/python/tool_point.py.j2``),
as dk_newton is, on the generated ``tool_pose``.
"""

from __future__ import annotations

from typing import Any

MAX_ITER = 100  # fixed-point steps at most
TOL = {"double": "1e-9", "float": "1e-3"}  # mm, max |P - T(p) - L a(p)| to reach (float: rounding of ~1e3 mm)


def applies(geo: Any) -> bool:
    """A rigid tool: a [tool] without a [wrist]."""
    return geo.tool is not None and geo.wrist is None


def template_context(geo: Any) -> dict[str, Any]:
    """What the templates print (``tool_z``: t0_z, None without a rigid tool)."""
    return {"max_iter": MAX_ITER, "tol": TOL, "tool_z": repr(float(geo.tool.position[2])) if applies(geo) else None}
