"""Every tolerance and precision constant of the package, in one place.

The generated kernels' tolerances are written once, as the text the C macros and the Python
module print (:data:`KERNEL`, per precision; each C macro overridable with ``-D``), and read as
numbers by the Python code that mirrors the kernels (:func:`kernel`).  The templates receive
:data:`KERNEL` through the render context and print it; nothing else spells these values.

Kernel tolerances:

* ``SINGULAR_TOL``: J^-1 counts as singular when |det J^-1| <= SINGULAR_TOL * (product of its row
  norms); the wrist is singular where the sine of the angle between its first and last axes is at
  most this.
* ``ORTHONORMAL_TOL``: a target rotation is accepted when max |R^T R - I| <= this (float gets a
  wider one: a rotation written in float is orthonormal only to a few 1e-7).
* ``REACH_TOL``: how far below 0 the wrist's reach N may round (N is O(1); float rounds at a few
  1e-7).
* ``DK_TOL``: dk_newton's default tolerance on the leg readings (mm): met by double at the
  rounding of q(p) of a metre-sized machine, by float at its 1e-3 mm.
"""

from __future__ import annotations

# The generated kernels' defaults, as printed (C: the macros' defaults; Python: double).
KERNEL = {
    "double": {"SINGULAR_TOL": "1.0e-10", "ORTHONORMAL_TOL": "1.0e-6", "REACH_TOL": "1.0e-12", "DK_TOL": "1.0e-9"},
    "float": {"SINGULAR_TOL": "1.0e-5", "ORTHONORMAL_TOL": "1.0e-4", "REACH_TOL": "1.0e-5", "DK_TOL": "1.0e-3"},
}


def kernel(name: str, precision: str = "double") -> float:
    """A kernel tolerance as a number (the value the generated code of that precision uses)."""
    return float(KERNEL[precision][name])


# Unit roundoff u of each precision: the accuracy bounds are multiples of u kappa.
UNIT_ROUNDOFF = {"double": 2.0**-53, "float": 2.0**-24}

# mpmath's working precision (decimal digits) for every reference value.
REFERENCE_DIGITS = 40

# The geometry file's own checks (relative to the geometry's size where the loader says so):
GEOMETRY_PARALLEL_TOL = 1e-6  # wrist axes counted parallel (sine of their angle)
GEOMETRY_MEET_TOL = 1e-9  # wrist axes counted as meeting in one point (mm per mm of size)
GEOMETRY_ORTHONORMAL_TOL = 1e-9  # [tool] rotation: max |R^T R - I| accepted in the file

# Calibration: |reading(p) - q| (mm) at which the per-pose Newton of the measurement model stops.
CALIBRATION_POSE_TOL = 1e-10

# The dynamics: mpmath's working precision of its second formulation (it differentiates by central
# differences of step H, so it carries more digits than the other references), and the [dynamics]
# inertias' own test (symmetry and the triangle inequality, relative to the largest entry).
DYNAMICS_REFERENCE_DIGITS = 60
GEOMETRY_INERTIA_TOL = 1e-9
