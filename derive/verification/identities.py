"""Identities of the derivation whose symbolic test would nest radicals, checked numerically:
in mpmath at random workspace points, and SymPy's Jacobians against CasADi's automatic
differentiation of the same expressions."""

from __future__ import annotations

import random

import casadi as ca
import mpmath
import numpy as np
import sympy as sp

from ..autodiff.sx import matrix_to_sx
from ..geometry import p_of_x
from ..model import parallel as M
from ..paper.check import Identity


def numeric_identities(model: M.Model, geo, n: int = 100, digits: int = 50, seed: int = 7) -> list[Identity]:
    """Identities whose symbolic test would nest radicals: at random workspace points, in mpmath."""
    rng = random.Random(seed)
    lam = lambda m, v: sp.lambdify(v, m, modules="mpmath", cse=True)  # noqa: E731
    jinv, direct = lam(model.jinv, M.X), lam(model.jinv_direct, M.P)
    ta_x, ta_p, p_of_x = lam(model.ta, M.X), lam(model.ta_p, M.P), lam(model.p, M.X)
    worst = {"jinv": mpmath.mpf(0), "ta": mpmath.mpf(0)}
    with mpmath.workdps(digits):
        for _ in range(n):
            x = [
                mpmath.mpf(rng.uniform(*geo.r_range)),
                mpmath.mpf(rng.uniform(*geo.alpha_range)),
                mpmath.mpf(rng.uniform(*geo.beta_range)),
            ]
            p = list(p_of_x(*x))
            for key, lhs, rhs in (("jinv", jinv(*x), direct(*p)), ("ta", ta_x(*x), ta_p(*p))):
                worst[key] = max(worst[key], mpmath.mnorm(lhs - rhs, "inf") / mpmath.mnorm(rhs, "inf"))
    limit = mpmath.mpf(10) ** (-(digits - 10))
    method = f"mpmath at {digits} digits, {n} random workspace points, relative error < 1e-{digits - 10}"
    return [
        Identity(
            "J_A^-1 T_A = dq/dp (eq. (8) against direct differentiation)",
            worst["jinv"] < limit,
            method,
            f"max relative difference {mpmath.nstr(worst['jinv'], 3)}",
        ),
        Identity(
            "T_A(x) = T_A(p(x)) (both derivations of eq. (9))",
            worst["ta"] < limit,
            method,
            f"max relative difference {mpmath.nstr(worst['ta'], 3)}",
        ),
    ]


def casadi_identities(model: M.Model, geo, n: int = 200, seed: int = 11) -> list[Identity]:
    """SymPy's Jacobians against CasADi's automatic differentiation of the same expressions.

    Both sides are double evaluations of expressions of about a hundred operations, so they agree
    to some 1e-14 relative; the bound 1e-11 leaves a thousandfold margin and still catches any
    wrong derivative (which shows as an O(1) difference)."""
    f = model_functions(model)
    rng = np.random.default_rng(seed)
    worst = {"q": 0.0, "x": 0.0, "qp": 0.0}
    for _ in range(n):
        x = np.array([rng.uniform(*geo.r_range), rng.uniform(*geo.alpha_range), rng.uniform(*geo.beta_range)])
        p = p_of_x(x)
        pairs = {
            "q": (f["ik_x_jacobian"](x), f["jinv_analytic"](x)),
            "x": (f["x_of_p_jacobian"](p), f["ta_p"](p)),
            "qp": (f["ik_p_jacobian"](p), f["jinv"](x)),
        }
        for key, (ad, sym) in pairs.items():
            ad, sym = np.array(ad), np.array(sym)
            worst[key] = max(worst[key], float(np.max(np.abs(ad - sym)) / np.max(np.abs(sym))))
    method = f"CasADi SX jacobian() at {n} random workspace points, double, relative error < 1e-11"
    return [
        Identity("AD of q(x) = J_A^-1 (eq. (6))", worst["q"] < 1e-11, method, f"max {worst['q']:.2e}"),
        Identity("AD of x(p) = T_A (eq. (9))", worst["x"] < 1e-11, method, f"max {worst['x']:.2e}"),
        Identity("AD of q(p) = J_A^-1 T_A (eq. (8))", worst["qp"] < 1e-11, method, f"max {worst['qp']:.2e}"),
    ]


def model_functions(model: M.Model) -> dict[str, ca.Function]:
    """ik_x(x), x_of_p(p), ik_p(p) and the SymPy Jacobians jinv_analytic(x), ta_p(p), jinv_direct(p)."""
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 3)
    ex = {M.r: x[0], M.alpha: x[1], M.beta: x[2]}
    ep = {M.px: p[0], M.py: p[1], M.pz: p[2]}
    q_x = matrix_to_sx(model.q, ex)
    x_p = matrix_to_sx(model.x_of_p, ep)
    q_p = matrix_to_sx(model.q_p, ep)
    return {
        "ik_x": ca.Function("ik_x", [x], [q_x]),
        "ik_x_jacobian": ca.Function("ik_x_jacobian", [x], [ca.jacobian(q_x, x)]),
        "jinv_analytic": ca.Function("jinv_analytic", [x], [matrix_to_sx(model.jinv_analytic, ex)]),
        "x_of_p_jacobian": ca.Function("x_of_p_jacobian", [p], [ca.jacobian(x_p, p)]),
        "ta_p": ca.Function("ta_p", [p], [matrix_to_sx(model.ta_p, ep)]),
        "ik_p_jacobian": ca.Function("ik_p_jacobian", [p], [ca.jacobian(q_p, p)]),
        "jinv": ca.Function("jinv", [x], [matrix_to_sx(model.jinv, ex)]),
    }
