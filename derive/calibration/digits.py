"""The digits of the numbers the calibration writes, so that the same data give the same files on
any machine.

A least-squares solve is not bit-reproducible: BLAS kernels (OpenBLAS picks one per CPU), libm
and the compiler's use of fused multiply-adds change the last bits of every result.  The spread
is absolute, about 1e-12 mm for the 21 parameters of the worked example between OpenBLAS's
Haswell, Sandybridge and generic kernels, so a count of significant digits per number would keep
that noise in the small ones (an offset of 0.05 mm).  Instead:

* every length of a geometry (the calibrated and the ``--simulate`` truth's points and offsets,
  the report's parameter estimates, changes and errors) is rounded to LENGTH_DECIMALS = 6
  decimals of a millimetre (1 nm; 9 to 10 significant digits at the machine's size of hundreds
  of mm), as ``measured.csv`` is.  That is 1e-4 of a tracker's noise of 0.01 mm and far below
  the parameters' standard deviations (hundredths of a mm), so no accuracy is lost; and it lies
  six orders above the machines' spread, so a value is written differently on another machine
  only when it lies within ~1e-12 mm of a rounding boundary (21 numbers: fewer than 1 file in
  10^4);
* every other number the report computes (residuals, noise, condition numbers, singular values,
  shares, angles) carries REPORT_DIGITS = 6 significant digits: they are statistics whose own
  uncertainty is percent-sized (sigma from 180 degrees of freedom: 5 %), and their spread between
  machines is below 1e-9 relatively.

The calibration rounds its estimate before it evaluates the residuals it reports, so that the
report describes the file it wrote.  Python's ``round`` and ``format`` round correctly (exact
decimal conversion), the same on every platform.
"""

from __future__ import annotations

import math

import numpy as np

LENGTH_DECIMALS = 6
REPORT_DIGITS = 6
# the keys of a calibration result below which every number is a length of the geometry
LENGTH_KEYS = frozenset(
    {"theta", "target", "nominal", "estimate", "change", "parameter_error", "nominal_parameter_error"}
)


def length(value) -> float:
    """A length (mm) as the calibration writes it: LENGTH_DECIMALS decimals; -0.0 reads 0.0."""
    return round(float(value), LENGTH_DECIMALS) + 0.0


def lengths(values) -> np.ndarray:
    return np.array([length(v) for v in np.ravel(values)]).reshape(np.shape(values))


def significant(value) -> float:
    """Any other computed number: REPORT_DIGITS significant digits (inf and nan unchanged)."""
    value = float(value)
    if not math.isfinite(value):
        return value
    return float(f"{value:.{REPORT_DIGITS}g}") + 0.0


def rounded(obj, rule=significant):
    """A calibration result with every float rounded: lengths below LENGTH_KEYS, the rest to
    significant digits.  Integers, booleans and strings are unchanged."""
    if isinstance(obj, dict):
        return {k: rounded(v, length if k in LENGTH_KEYS else rule) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(v, rule) for v in obj]
    if isinstance(obj, float):
        return rule(obj)
    return obj
