"""Constants of the start-up direct kinematics (``<name>_dk_newton`` and its Python twin).

The C function and its twin are written in the templates (``templates/c/dk_newton.*.j2``,
``templates/python/dk_newton.py.j2``): an iteration does not fit the straight-line kernels.
They call the generated ``ik_p`` and ``jacobian`` kernels.  This module fixes what they need
from the geometry:

* the default seed, "the workspace centre": p(x_mid), with x_mid the middle of the r, alpha
  and beta ranges (for the paper's HP1: r = 1230 mm, alpha = beta = 0, so p = (0, 0, 1230));
* the longest step, half the r range, so that one step cannot cross the workspace
  (and jump to another solution branch) even when J is poorly conditioned;
* the bounds of the loops: Newton steps (default) and step halvings per step.
"""

from __future__ import annotations

from ..geometry import Geometry, p_of_x
from .ir import float_text

HALVINGS = 30  # the step shrinks at most to 2^-30 of the Newton step
MAX_ITER = 50  # default bound; the measured worst case on a dense grid is in the README


def centre(geo: Geometry) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in p_of_x(geo.centre_x))
    return x, y, z


def max_step(geo: Geometry) -> float:
    return 0.5 * (geo.r_range[1] - geo.r_range[0])


def template_context(geo: Geometry, macro: str) -> dict[str, object]:
    seed = centre(geo)
    offsets = [float(o) for o in geo.leg_offsets]
    return {
        "seed_text": ", ".join(float_text(v) for v in seed),
        "seed_c": ", ".join(f"{macro}_R({float_text(v)})" for v in seed),
        "max_step": float_text(max_step(geo)),
        "halvings": HALVINGS,
        "max_iter": MAX_ITER,
        # the [legs] offsets: a reading q_i is a leg of length q_i + o_i, which must be > 0
        "offsets": offsets if any(offsets) else None,
        "offsets_text": ", ".join(float_text(v) for v in offsets),
        "offsets_c": ", ".join(f"{macro}_R({float_text(v)})" for v in offsets),
    }
