"""The model evaluated in mpmath: the reference every generated kernel is held to.

The reference evaluates the model's own expressions (trig form, before any rewriting, CSE or
printing) at 40 significant digits, at the very inputs the kernel received (already rounded to
the kernel's precision); what each kernel must compute from those values is its spec's
reference (:mod:`derive.kernels.references`).
"""

from __future__ import annotations

import mpmath
import numpy as np
import sympy as sp

from ..conventions.tolerances import REFERENCE_DIGITS
from ..kernels import BY_NAME
from ..kernels.references import flat as _flat
from ..machine import Machine, MachineReference
from ..model import parallel as M

DIGITS = REFERENCE_DIGITS


class Reference:
    """The model evaluated with mpmath."""

    def __init__(self, model: M.Model, geo):
        self.geo = geo
        lam = lambda m: sp.lambdify(M.X, m, modules="mpmath", cse=True)  # noqa: E731
        self._cache = {}
        self._p, self._R, self._q = lam(model.p), lam(model.R), lam(model.q)
        self._JA, self._TA, self._Ji = lam(model.jinv_analytic), lam(model.ta), lam(model.jinv)
        self._tool = None

    @property
    def tool(self) -> MachineReference:
        """The whole machine in mpmath (geometries with a [wrist] or [tool]), made on first use."""
        if self._tool is None:
            self._tool = MachineReference(Machine(self.geo))
        return self._tool

    def evaluate_tool(self, fn: str, inp: dict, precision: str):
        """What the whole-machine kernel ``fn`` must return for one call (a
        :class:`derive.kernels.tool_references.Outcome`)."""
        args = {name: None if v is None else [float(c) for c in np.ravel(v)] for name, v in inp.items()}
        return BY_NAME[fn].reference(self.tool, args, precision)

    def x_of_p(self, p):
        X, Y, Z = (mpmath.mpf(float(c)) for c in p)
        return [mpmath.sqrt(X * X + Y * Y + Z * Z), mpmath.atan2(X, Z), mpmath.atan2(Y, mpmath.sqrt(X * X + Z * Z))]

    def inside(self, x) -> tuple[bool, float]:
        """In the workspace box, and the relative margin to the nearest bound."""
        g = self.geo
        margins = []
        for v, (lo, hi), s in ((x[0], g.r_range, g.r_range[1]), (x[1], g.alpha_range, 1.0), (x[2], g.beta_range, 1.0)):
            margins.append(min(float(v - lo), float(hi - v)) / s)
        return min(margins) >= 0, min(abs(m) for m in margins)

    def base(self, key):
        """The model's values at one input, cached: key ('x' | 'p', floats)."""
        if key not in self._cache:
            with mpmath.workdps(DIGITS):
                kind, vals = key
                x = [mpmath.mpf(v) for v in vals] if kind == "x" else self.x_of_p(vals)
                Ji = self._Ji(*x)
                J = Ji**-1
                self._cache[key] = ModelValues(
                    {
                        # q: the joint values, encoder readings |d_i| - o_i (the lengths when o_i = 0)
                        "x": x,
                        "p": list(self._p(*x)),
                        "R": _flat(self._R(*x)),
                        "q": [
                            qi - mpmath.mpf(repr(float(o))) for qi, o in zip(_flat(self._q(*x)), self.geo.leg_offsets)
                        ],
                        "JA": _flat(self._JA(*x)),
                        "TA": _flat(self._TA(*x)),
                        "Ji": Ji,
                        "J": J,
                        "kappa": float(mpmath.mnorm(Ji, "inf") * mpmath.mnorm(J, "inf")),
                    }
                )
        return self._cache[key]

    def evaluate(self, fn: str, inp: dict):
        """Reference outputs (flat lists), their scales, kappa and x for one call of kernel ``fn``."""
        with mpmath.workdps(DIGITS):
            key = ("x", tuple(float(v) for v in inp["x"])) if "x" in inp else ("p", tuple(float(v) for v in inp["p"]))
            values = self.base(key)
            args = {name: mpmath.matrix([mpmath.mpf(float(c)) for c in np.ravel(v)]) for name, v in inp.items()}
            refs, scales, kappa = BY_NAME[fn].reference(values, args)
            return refs, scales, kappa, values["x"]


def inverse_condition(m) -> mpmath.mpf:
    """sigma_min / sigma_max of a real 3x3 in mpmath, from the eigenvalues of its Gram matrix in
    closed form (trigonometric solution of the characteristic cubic).  At the working 40 digits the
    only loss is at a repeated eigenvalue, where acos near +-1 costs half the digits: still 1e-20,
    far below the double rounding the kernels are held to.  Four times faster than mpmath.svd_r,
    against which tests/test_manipulability.py checks it."""
    g = m * m.T
    mean = (g[0, 0] + g[1, 1] + g[2, 2]) / 3
    b = g - mean * mpmath.eye(3)
    p = mpmath.sqrt(sum(b[i, j] ** 2 for i in range(3) for j in range(3)) / 6)
    if p == 0:
        return mpmath.mpf(1)
    c = max(-1, min(1, mpmath.det(b) / (2 * p**3)))
    angle = mpmath.acos(c) / 3
    lmax = mean + 2 * p * mpmath.cos(angle)
    lmin = mean + 2 * p * mpmath.cos(angle + 2 * mpmath.pi / 3)
    return mpmath.sqrt(lmin / lmax)


class ModelValues(dict):
    """The model's values at one pose; ``inv_cond`` (1/cond_2 J^-1) is computed on first use."""

    def __missing__(self, key):
        if key != "inv_cond":
            raise KeyError(key)
        self[key] = inverse_condition(self["Ji"])
        return self[key]
