"""The model as CasADi SX functions, translated from the SymPy expressions (one source of truth).

Nothing is written twice: each function is the SymPy matrix of :mod:`derive.model` walked
node by node into SX.  The check uses them to set SymPy's Jacobians beside CasADi's automatic
differentiation.
"""
from __future__ import annotations

import casadi as ca
import sympy as sp

from . import model as M

_FUNCTIONS = {sp.sin: ca.sin, sp.cos: ca.cos, sp.atan2: ca.atan2, sp.tan: ca.tan}


def to_sx(expr, env: dict):
    """Translate one SymPy expression into SX, with ``env`` mapping SymPy symbols to SX."""
    memo = {}

    def walk(e):
        if e in memo:
            return memo[e]
        if e.is_Symbol:
            out = env[e]
        elif e.is_Number:
            out = ca.SX(float(e))
        elif e is sp.pi:
            out = ca.SX(ca.pi)
        elif e.is_Add:
            out = walk(e.args[0])
            for arg in e.args[1:]:
                out = out + walk(arg)
        elif e.is_Mul:
            out = walk(e.args[0])
            for arg in e.args[1:]:
                out = out * walk(arg)
        elif e.is_Pow:
            base, exp = walk(e.base), e.exp
            if exp == sp.Rational(1, 2):
                out = ca.sqrt(base)
            elif exp == -sp.Rational(1, 2):
                out = 1 / ca.sqrt(base)
            elif exp.is_Integer:
                out = base ** int(exp)
            else:
                out = base ** walk(exp)
        elif isinstance(e, sp.Piecewise):
            (a, cond), (b, _) = e.args
            out = ca.if_else(walk(cond), walk(a), walk(b))
        elif isinstance(e, sp.logic.boolalg.ITE):
            out = ca.if_else(*[walk(a) for a in e.args])
        elif isinstance(e, (sp.And, sp.Or)):
            join = ca.logic_and if isinstance(e, sp.And) else ca.logic_or
            out = walk(e.args[0])
            for arg in e.args[1:]:
                out = join(out, walk(arg))
        elif isinstance(e, sp.Not):
            out = ca.logic_not(walk(e.args[0]))
        elif e is sp.true or e is sp.false:
            out = ca.SX(1.0 if e is sp.true else 0.0)
        elif e.is_Relational:
            lhs, rhs = walk(e.lhs), walk(e.rhs)
            out = {">=": lhs >= rhs, "<=": lhs <= rhs, ">": lhs > rhs, "<": lhs < rhs,
                   "!=": lhs != rhs, "==": lhs == rhs}[e.rel_op]
        elif type(e) in _FUNCTIONS or e.func in _FUNCTIONS:
            out = _FUNCTIONS[e.func](*[walk(a) for a in e.args])
        else:
            raise ValueError(f"no CasADi translation for {e.func}")
        memo[e] = out
        return out

    return walk(sp.sympify(expr))


def matrix_to_sx(mat: sp.Matrix, env: dict) -> ca.SX:
    rows = [[to_sx(mat[i, j], env) for j in range(mat.cols)] for i in range(mat.rows)]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def functions(model: M.Model) -> dict[str, ca.Function]:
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
