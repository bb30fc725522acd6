"""Table I of the paper recomputed from the generated kernels, cell by cell, with the cause of
each disagreement tested numerically.

Every value comes from the generated Python module (``ratios``, ``p_of_x``, ``x_of_p``,
``jinv_analytic``); nothing is computed here that the kernels do not compute.  A printed cell
agrees when the computed value rounds to it at the printed precision.  Otherwise the
alternatives a reader might suspect are evaluated (truncation instead of rounding, the exact
pose the printed p stands for, u not normalised, u exactly radial, nu and phi swapped, another
row's pose or direction, the analytic Jacobian J_A in place of J, a one-digit misprint) and
those that reproduce the printed value are reported.

The printed values belong to the paper's robot (:func:`derive.paper.equations.is_paper_geometry`).  On
any other geometry Table I's configurations are taken at the same places relative to that
geometry's workspace (the rule in :mod:`derive.paper.equations`: r, alpha and beta of each printed pose
mapped affinely from the paper's ranges into the geometry's, clamped inside the box), so that
row 1 is at r_max in the middle of the angle ranges, row 3 at r_min + 0.2 (r_max - r_min) there,
and rows 4 to 6 next to the corner (r_max, alpha_max, beta_max).  The directions e_z and -e_y
stay; row 6's direction, printed as p/|p| to three digits, is the mapped pose's own radial
direction.  The ratios are computed with the geometry's kernels; ``printed_nu``, ``printed_phi``
and ``cells`` are null (nothing is compared), and ``paper_row`` names the row mapped.
"""

from __future__ import annotations

import math
from decimal import Decimal

import numpy as np

from . import equations as paper


def _decimals(text: str) -> int:
    return -Decimal(text).as_tuple().exponent


def _rounds_to(value: float, text: str) -> bool:
    d = _decimals(text)
    return f"{value:.{d}f}" == text


def _truncates_to(value: float, text: str) -> bool:
    d = _decimals(text)
    return f"{math.trunc(value * 10**d) / 10**d:.{d}f}" == text


def _one_digit_off(value: float, text: str) -> bool:
    shown = f"{value:.{_decimals(text)}f}"
    return (
        len(shown) == len(text)
        and sum(a != b for a, b in zip(shown, text)) == 1
        and abs(float(shown) - float(text)) > 1.5 * 10.0 ** -_decimals(text)
    )


def _ratios(kern, p, u):
    nu, phi, status = kern.ratios(np.asarray(p, float), np.asarray(u, float), return_status=True)
    return float(nu), float(phi), int(status)


def _snapped_pose(kern, p):
    """The pose the printed p rounds: x(p) with r to 10 mm and the angles to whole degrees."""
    x = kern.x_of_p(np.asarray(p, float))
    snapped = np.array(
        [round(x[0], -1), math.radians(round(math.degrees(x[1]))), math.radians(round(math.degrees(x[2])))]
    )
    return kern.p_of_x(snapped), snapped


def _analytic_ratios(kern, p, u):
    """(16), (17) with J_A (x-space, mixed units) in place of J: the ratios of J_A^-1."""
    x = kern.x_of_p(np.asarray(p, float))
    ja_inv = kern.jinv_analytic(x)
    u = np.asarray(u, float)
    nu = np.linalg.norm(u) / np.linalg.norm(ja_inv @ u)
    phi = np.linalg.norm(u) / np.linalg.norm(np.linalg.solve(ja_inv, np.eye(3)).T @ u)
    return float(nu), float(phi)


def _alternatives(kern, row_index: int, rows):
    """Each alternative reading of one row as {description: (nu, phi)}."""
    row = rows[row_index]
    p, u = np.array(row["p"], float), np.array(row["u"], float)
    nu, phi, _ = _ratios(kern, p, u)
    alt = {"nu and phi swapped": (phi, nu)}
    norm_u = float(np.linalg.norm(u))
    if abs(norm_u - 1) > 1e-12:
        alt[f"u as printed, not normalised (|u| = {norm_u:.6f})"] = (nu / norm_u, phi / norm_u)
    radial = p / np.linalg.norm(p)
    if np.max(np.abs(radial - u / norm_u)) < 1e-3:
        alt["u exactly along p (p/|p|)"] = _ratios(kern, p, radial)[:2]
    p_snap, x_snap = _snapped_pose(kern, p)
    if np.max(np.abs(p_snap - p)) > 1e-9:
        where = f"r = {x_snap[0]:g} mm, alpha = {math.degrees(x_snap[1]):g} deg, beta = {math.degrees(x_snap[2]):g} deg"
        alt[f"the exact pose the printed p rounds ({where})"] = _ratios(kern, p_snap, u)[:2]
    alt["J_A (spherical coordinates) in place of J"] = _analytic_ratios(kern, p, u)
    for j, other in enumerate(rows):
        if j == row_index:
            continue
        for what, pp, uu in (
            ("pose", other["p"], row["u"]),
            ("direction", row["p"], other["u"]),
            ("pose and direction", other["p"], other["u"]),
        ):
            if (what == "pose" and tuple(pp) == tuple(row["p"])) or (
                what == "direction" and tuple(uu) == tuple(row["u"])
            ):
                continue
            alt[f"row {j + 1}'s {what}"] = _ratios(kern, pp, uu)[:2]
    return alt


def _cell(kern, name, value, printed, alternatives):
    diff = value - float(printed)
    cell = {"computed": value, "printed": printed, "difference": diff}
    if _rounds_to(value, printed):
        cell.update(verdict="agrees", cause="")
        return cell
    unit = 10.0 ** -_decimals(printed)
    fits = [desc for desc, vals in alternatives.items() if _rounds_to(vals[0 if name == "nu" else 1], printed)]
    if _truncates_to(value, printed):
        fits.insert(0, "truncated instead of rounded (but other cells of the table are rounded, not truncated)")
    if _one_digit_off(value, printed):
        fits.append(f"a one-digit misprint: computed {value:.{_decimals(printed)}f}, printed {printed}")
    cell["verdict"] = "last digit" if abs(diff) <= 1.5 * unit else "disagrees"
    cell["cause"] = "; ".join(fits) if fits else "no tested alternative reproduces the printed value"
    cell["tested"] = sorted(alternatives) + ["truncation instead of rounding", "a one-digit misprint"]
    return cell


def _is_axis(u) -> bool:
    return sorted(abs(c) for c in u) == [0.0, 0.0, 1.0]


def mapped_configurations(geo) -> list[tuple[np.ndarray, np.ndarray]]:
    """Table I's (p, u) at the same places in another geometry's workspace (module docstring)."""
    out = []
    for row in paper.TABLE1:
        p = paper.map_pose(geo, row["p"])
        u = np.array(row["u"], float) if _is_axis(row["u"]) else p / np.linalg.norm(p)
        out.append((p, u))
    return out


def _x_json(kern, p) -> dict:
    x = kern.x_of_p(np.asarray(p, float))
    return {"r": float(x[0]), "alpha_deg": math.degrees(x[1]), "beta_deg": math.degrees(x[2])}


def compute_mapped(kern, geo) -> list[dict]:
    """Table I's configurations mapped into ``geo``'s workspace, computed with its kernels."""
    out = []
    for i, (p, u) in enumerate(mapped_configurations(geo)):
        nu, phi, status = _ratios(kern, p, u)
        out.append(
            {
                "p": [float(c) for c in p],
                "u": [float(c) for c in u],
                "nu": nu,
                "phi": phi,
                "printed_nu": None,
                "printed_phi": None,
                "status": _STATUS[status],
                "x": _x_json(kern, p),
                "cells": None,
                "paper_row": i + 1,
            }
        )
    return out


_STATUS = ["OK", "OUTSIDE_WORKSPACE", "SINGULAR", "INVALID_INPUT", "NOT_CONVERGED"]


def compute(kern, geo) -> list[dict]:
    """Every row of Table I: the inputs, the computed and printed cells, verdicts and causes; on
    a geometry other than the paper's, the configurations mapped (:func:`compute_mapped`)."""
    if not paper.is_paper_geometry(geo):
        return compute_mapped(kern, geo)
    rows = paper.TABLE1
    out = []
    for i, row in enumerate(rows):
        nu, phi, status = _ratios(kern, row["p"], row["u"])
        alternatives = _alternatives(kern, i, rows)
        x = kern.x_of_p(np.array(row["p"], float))
        out.append(
            {
                "p": list(row["p"]),
                "u": list(row["u"]),
                "nu": nu,
                "phi": phi,
                "printed_nu": float(row["nu"]),
                "printed_phi": float(row["phi"]),
                "status": ["OK", "OUTSIDE_WORKSPACE", "SINGULAR", "INVALID_INPUT", "NOT_CONVERGED"][status],
                "x": {"r": float(x[0]), "alpha_deg": math.degrees(x[1]), "beta_deg": math.degrees(x[2])},
                "cells": {
                    "nu": _cell(kern, "nu", nu, row["nu"], alternatives),
                    "phi": _cell(kern, "phi", phi, row["phi"], alternatives),
                },
            }
        )
    return out


def text_mapped(rows, geo) -> str:
    lines = [
        f"Table I's configurations mapped into the workspace of '{geo.name}' (r, alpha, beta at the same "
        "places relative to its box; row 6's u is its pose's radial direction), from its generated kernels.",
        "The printed nu and phi belong to the paper's robot (the Comau Tricept HP1: a = 600 mm, b = 173 mm, "
        "workspace (1)); they are not this robot's and are not compared.",
        f"{'row':>3s} {'p (mm)':>28s} {'u':>24s} | {'r (mm)':>8s} {'alpha':>7s} {'beta':>7s} | "
        f"{'nu':>7s} {'phi':>7s}  status",
    ]
    for r in rows:
        p = "[" + " ".join(f"{c:.1f}" for c in r["p"]) + "]"
        u = "[" + " ".join(f"{c:.3g}" for c in r["u"]) + "]"
        x = r["x"]
        lines.append(
            f"{r['paper_row']:3d} {p:>28s} {u:>24s} | "
            f"{x['r']:8.1f} {x['alpha_deg']:7.2f} {x['beta_deg']:7.2f} | "
            f"{r['nu']:7.4f} {r['phi']:7.4f}  {r['status']}"
        )
    return "\n".join(lines)


def text(rows, geo=None) -> str:
    if rows and rows[0]["printed_nu"] is None:
        return text_mapped(rows, geo)
    lines = [
        "Table I: transformation ratios, computed by the generated kernels beside the printed values",
        f"{'p (mm)':>24s} {'u':>20s} | {'nu':>7s} {'printed':>7s} {'verdict':>10s} | "
        f"{'phi':>7s} {'printed':>7s} {'verdict':>10s}",
    ]
    causes = []
    for i, r in enumerate(rows, 1):
        p = "[" + " ".join(f"{c:g}" for c in r["p"]) + "]"
        u = "[" + " ".join(f"{c:g}" for c in r["u"]) + "]"
        cn, cp = r["cells"]["nu"], r["cells"]["phi"]
        lines.append(
            f"{p:>24s} {u:>20s} | {r['nu']:7.4f} {cn['printed']:>7s} {cn['verdict']:>10s} | "
            f"{r['phi']:7.4f} {cp['printed']:>7s} {cp['verdict']:>10s}"
        )
        for name, c in (("nu", cn), ("phi", cp)):
            if c["verdict"] != "agrees":
                causes.append(
                    f"  row {i} {name}: computed {c['computed']:.5f}, printed {c['printed']} "
                    f"(difference {c['difference']:+.5f}): {c['cause']}"
                )
    agree = sum(c["verdict"] == "agrees" for r in rows for c in r["cells"].values())
    lines.append(f"{agree} of {2 * len(rows)} cells agree to the printed precision.")
    if causes:
        lines.append(
            "Disagreements (alternatives tested for each: truncation, exact pose, u normalisation, "
            "u radial, nu/phi swapped, other rows' poses and directions, J_A for J, one-digit misprint):"
        )
        lines.extend(causes)
    return "\n".join(lines)
