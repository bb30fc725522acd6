"""The paper beside the derivation: every printed entry judged against the symbolic model, and
the derivation's symbolic identities (both rendered into REPORT.md).

Paper discrepancies are findings about the paper and never fail the check; a failed identity
does.  The numerical checks (identities in mpmath and CasADi, the kernels, freshness) are in
:mod:`derive.verification`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import sympy as sp

from ..model import parallel as M
from ..model.algebra import decide, is_zero, name_radicals, witness
from . import equations as paper

R1, R2 = sp.symbols("R_1 R_2", positive=True)
P_RADICALS = [(R1, M.px**2 + M.py**2 + M.pz**2), (R2, M.px**2 + M.pz**2)]


@dataclass
class Finding:
    equation: str
    entry: tuple | None
    status: str  # consistent | inconsistent | unreadable
    printed: str  # LaTeX as in the source text
    derived: str  # LaTeX of the derivation
    printed_expr: str = ""
    derived_expr: str = ""
    note: str = ""
    witness: dict = field(default_factory=dict)
    method: str = ""

    def witness_text(self) -> str:
        """The side-by-side values of an inconsistent entry, as a sentence."""
        if not self.witness:
            return ""
        at = lambda d: ", ".join(f"{k} = {v:g}" for k, v in sorted(d.items()))  # noqa: E731
        w = self.witness
        text = f"At {at(w['at'])}: printed {w['printed']:.10g}, derived {w['derived']:.10g}."
        if "printed_value_is_attained_at" in w:
            text += f" The printed value is attained at {at(w['printed_value_is_attained_at'])}."
        return text

    def as_json(self):
        return {
            "equation": self.equation,
            "entry": list(self.entry) if self.entry else None,
            "status": self.status,
            "printed": self.printed,
            "derived": self.derived,
            "printed_sympy": self.printed_expr,
            "derived_sympy": self.derived_expr,
            "note": self.note,
            "method": self.method,
            **({"witness": self.witness} if self.witness else {}),
        }


def _leg_radicals(model):
    return [(q, model.Q[i]) for i, q in enumerate(paper.LEG_SYMBOLS)]


def _derived_entry(model: M.Model, pe: paper.Printed):
    """The derivation's counterpart of a printed entry, and the radicals it involves."""
    i = pe.entry[0] - 1
    j = pe.entry[1] - 1 if len(pe.entry) > 1 else None
    if pe.equation == "2":
        return model.p[i], []
    if pe.equation == "3":
        return model.R[i, j], []
    if pe.equation == "4":
        return model.Q[i], []
    if pe.equation == "6":
        return name_radicals(model.jinv_analytic[i, j], _leg_radicals(model)), _leg_radicals(model)
    if pe.equation == "9":
        return model.ta_p[i, j], P_RADICALS
    if pe.equation == "10":
        return _paper_extent()[i][j], []
    raise KeyError(pe.equation)


@cache
def _paper_extent() -> list[list]:
    """:func:`workspace_extent` of the paper's box (a constant), computed once for its six entries
    (each nsimplify is a PSLQ search: 0.1 s a call)."""
    return workspace_extent(paper.EQ10_WORKSPACE)


def workspace_extent(ws) -> list[list]:
    """Exact min and max of x, y, z of p(x) over a box of (r, alpha, beta).

    Each coordinate is a product of one-variable factors (r, sin or cos of alpha, of beta) whose
    extremes on an interval lie at its ends or, for a cosine, at 0; so the extremes of the product
    lie on the grid of those candidates.
    """
    _, coords = _extent_candidates(ws)
    return [[sp.nsimplify(min(c, key=float)), sp.nsimplify(max(c, key=float))] for c in coords]


def _extent_candidates(ws):
    rs = list(ws["r"])
    angles = lambda lo, hi: [lo, hi] + ([sp.Integer(0)] if lo < 0 < hi else [])  # noqa: E731
    als, bes = angles(*ws["alpha"]), angles(*ws["beta"])
    pts = [(r, al, be) for r in rs for al in als for be in bes]
    coords = [
        [r * sp.sin(al) * sp.cos(be) for r, al, be in pts],
        [r * sp.sin(be) for r, al, be in pts],
        [r * sp.cos(al) * sp.cos(be) for r, al, be in pts],
    ]
    return pts, coords


def compare_paper(model: M.Model | None = None) -> list[Finding]:
    """Every transcribed entry against the symbolic equilateral derivation."""
    model = model or M.symbolic_equilateral()
    out = []
    for eq in paper.EQUATIONS.values():
        for pe in eq:
            derived, radicals = _derived_entry(model, pe)
            dtex = sp.latex(_tidy(derived))
            if pe.expr is None:
                note = pe.note
                if pe.reading is not None:
                    agrees = is_zero(pe.reading - derived, radicals)
                    note += (
                        f"; read as ${sp.latex(_tidy(pe.reading))}$ it "
                        f"{'agrees' if agrees else 'disagrees'} with the derivation"
                    )
                out.append(
                    Finding(pe.equation, pe.entry, "unreadable", pe.latex, dtex, derived_expr=str(derived), note=note)
                )
                continue
            ok, method = decide(pe.expr - derived, radicals)
            f = Finding(
                pe.equation,
                pe.entry,
                "consistent" if ok else "inconsistent",
                pe.latex,
                dtex,
                str(pe.expr),
                str(derived),
                pe.note,
                method=method,
            )
            if not ok:
                f.witness = _extent_witness(pe) if pe.equation == "10" else _witness(pe.expr, derived, radicals)
            out.append(f)
    return out


def _extent_witness(pe: paper.Printed):
    """Where the true extreme of the coordinate lies, and where the printed value is attained."""
    i, j = pe.entry[0] - 1, pe.entry[1] - 1
    pts, coords = _extent_candidates(paper.EQ10_WORKSPACE)
    pick = (min if j == 0 else max)(range(len(pts)), key=lambda k: float(coords[i][k]))
    at_printed = [pts[k] for k in range(len(pts)) if sp.simplify(coords[i][k] - pe.expr) == 0]

    def show(pt):
        return {"r": float(pt[0]), "alpha_deg": float(pt[1] * 180 / sp.pi), "beta_deg": float(pt[2] * 180 / sp.pi)}

    out = {"at": show(pts[pick]), "derived": float(coords[i][pick]), "printed": float(pe.expr)}
    if at_printed:
        out["printed_value_is_attained_at"] = show(at_printed[0])
    return out


def _tidy(expr):
    return expr.subs(
        {
            sp.sin(M.alpha): sp.Symbol("s_alpha"),
            sp.cos(M.alpha): sp.Symbol("c_alpha"),
            sp.sin(M.beta): sp.Symbol("s_beta"),
            sp.cos(M.beta): sp.Symbol("c_beta"),
        }
    )


def _witness(printed, derived, radicals):
    """Both sides at one point (a = 600, b = 173, r = 1000, alpha = 0.5, beta = 0.3, p = p(x))."""
    x = {M.a: 600, M.b: 173, M.r: 1000, M.alpha: sp.Rational(1, 2), M.beta: sp.Rational(3, 10)}
    p = M.symbolic_equilateral().p.subs(x)
    point = {**x, M.px: p[0], M.py: p[1], M.pz: p[2]}
    for sym, rad in radicals:
        point[sym] = sp.sqrt(rad.subs(point))
    at = {str(k): float(v) for k, v in point.items() if k in (M.r, M.alpha, M.beta, M.a, M.b)}
    _, vp, vd = witness(printed.subs(point), derived.subs(point), [])
    return {"at": at, "printed": float(vp), "derived": float(vd)}


# --- identities ---------------------------------------------------------------------------


@dataclass
class Identity:
    name: str
    passed: bool
    method: str
    detail: str = ""

    def as_json(self):
        return {
            "name": self.name,
            "status": "pass" if self.passed else "fail",
            "method": self.method,
            "detail": self.detail,
        }


def symbolic_identities(model: M.Model) -> list[Identity]:
    R = model.R
    ez = sp.Matrix([0, 0, 1])
    sub = dict(zip(M.X, model.x_of_p))
    dpdx_at_p = model.dp_dx.subs(sub, simultaneous=True)
    checks = [
        ("R^T R = I (R orthonormal)", R.T * R - sp.eye(3), []),
        ("det R = 1", sp.Matrix([R.det() - 1]), []),
        ("R e_z parallel to p (R e_z x p = 0)", (R * ez).cross(model.p), []),
        ("T_A dp/dx = I (T_A = dx/dp)", model.ta_p * dpdx_at_p - sp.eye(3), P_RADICALS),
        ("T_A(x) = (dp/dx)^-1: T_A(x) dp/dx = I", model.ta * model.dp_dx - sp.eye(3), []),
    ]
    return [Identity(name, all(is_zero(e, rads) for e in m), "symbolic zero test") for name, m, rads in checks]


def errata(findings: list[Finding]) -> list[Finding]:
    return [f for f in findings if f.status != "consistent"]
