"""What each kernel must compute, in the model's own terms: the reference outputs, the size of
what each output sums (its error scale) and kappa, evaluated in mpmath by
:mod:`derive.verification` at the very inputs the kernel received.

Each function takes ``m``, the model's values at the call's pose (``x``, ``p``, ``R``, ``q``,
``JA``, ``TA``, ``Ji`` = J^-1, ``J``, ``kappa`` = cond_inf(J^-1), flat lists or mpmath matrices;
see :class:`derive.verification.reference.Reference`), and ``args`` (the call's arguments as
mpmath column vectors), and returns ``(outputs, scales, kappa)``: one flat list and one scale
per output argument.  ``scale`` is the size of what is summed, not of the result: for
e = q_d - q it is |q|, for v and p_next it includes the terms that form them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import mpmath

Values = Mapping[str, Any]  # the model's values, or the call's arguments
Result = tuple[list[Any], list[Any], Any]  # (outputs, scales, kappa)


def norm(v: Sequence[Any]) -> Any:
    return max(abs(c) for c in v)


def flat(m: Any) -> list[Any]:
    return [m[i, j] for i in range(m.rows) for j in range(m.cols)]


def model_value(key: str) -> Callable[[Values, Values], Result]:
    """A kernel that evaluates one of the model's quantities directly (kappa 1)."""

    def reference(m: Values, args: Values) -> Result:
        out = m[key]
        return [out], [norm(out)], 1.0

    reference.__doc__ = f"the model's {key}"
    return reference


def x_of_p(m: Values, args: Values) -> Result:
    x = m["x"]
    return [x], [[x[0], 1, 1]], 1.0


def jinv(m: Values, args: Values) -> Result:
    out = flat(m["Ji"])
    return [out], [norm(out)], 1.0


def jacobian(m: Values, args: Values) -> Result:
    out = flat(m["J"])
    return [out], [norm(out)], m["kappa"]


def statics(m: Values, args: Values) -> Result:
    Ji, tau = m["Ji"], args["tau"]
    return [list(Ji.T * tau)], [mpmath.mnorm(Ji, "inf") * norm(list(tau))], 1.0


def _cldk(m: Values, args: Values) -> tuple[Any, ...]:
    q, Ji, J = m["q"], m["Ji"], m["J"]
    K = mpmath.matrix([[args["K"][3 * i + j] for j in range(3)] for i in range(3)])
    e = args["qd"] - mpmath.matrix(q)
    return q, Ji, J, K, e, mpmath.mnorm(K, "inf")


def cldk_step_inverse(m: Values, args: Values) -> Result:
    q, Ji, J, K, e, sK = _cldk(m, args)
    v = J * (args["qd_dot"] + K * e)
    sv = mpmath.mnorm(J, "inf") * (norm(list(args["qd_dot"])) + sK * norm(q))
    return _cldk_outputs(args, v, e, sv, q), _cldk_scales(args, sv, q), m["kappa"]


def cldk_step_transpose(m: Values, args: Values) -> Result:
    q, Ji, J, K, e, sK = _cldk(m, args)
    v = Ji.T * (K * e)
    sv = mpmath.mnorm(Ji, "inf") * sK * norm(q)
    return _cldk_outputs(args, v, e, sv, q), _cldk_scales(args, sv, q), 1.0


def _cldk_outputs(args: Values, v: Any, e: Any, sv: Any, q: Any) -> list[Any]:
    return [list(args["p"] + args["dt"][0] * v), list(v), list(e)]


def _cldk_scales(args: Values, sv: Any, q: Any) -> list[Any]:
    return [norm(list(args["p"])) + args["dt"][0] * sv, sv, norm(q)]


def ratios(m: Values, args: Values) -> Result:
    """nu = |u| / |J^-1 u|: the product's rounding, relative to |J^-1| |u|, gives
    |d nu| <= u nu^2 |J^-1|; phi = |u| / |J^T u| likewise with |J|, and J carries kappa."""
    Ji, J, u = m["Ji"], m["J"], args["u"]
    nu = mpmath.norm(u) / mpmath.norm(Ji * u)
    phi = mpmath.norm(u) / mpmath.norm(J.T * u)
    return [[nu], [phi]], [nu**2 * mpmath.mnorm(Ji, "inf"), phi**2 * mpmath.mnorm(J, "inf")], m["kappa"]


def manipulability(m: Values, args: Values) -> Result:
    """w = 1/|det J^-1|: det's rounding is relative to the product of the row norms (Hadamard);
    inv_cond in (0, 1] absolutely: Jacobi's eigenvalues of the Gram matrix are accurate to
    u lmax, so 1/cond = sqrt(lmin/lmax) to u cond / 2 (cond = kappa within a factor 3)."""
    Ji = m["Ji"]
    w = 1 / abs(mpmath.det(Ji))
    rows = mpmath.mpf(1)
    for i in range(3):
        rows *= sum(abs(Ji[i, j]) for j in range(3))
    return [[w], [m["inv_cond"]]], [w**2 * rows, 1], m["kappa"]
