"""The whole pipeline for one geometry: derive, rewrite into kernels, compare, render files."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from . import casadi_export, check, emit, kernels, model, paper
from .geometry import Geometry


@dataclass
class Generated:
    derivation: model.Derivation
    kernels: list
    findings: list
    identities: list
    files: dict


def generate(geo: Geometry) -> Generated:
    deriv = model.derive(geo)
    ks = kernels.build(deriv)
    findings = check.compare_paper()
    identities = check.symbolic_identities(deriv.numeric)
    lowered = [emit.lower(k) for k in ks]
    report = render_report(geo, lowered, findings, identities)
    exported = casadi_export.files(deriv, {low.kernel.name: low for low in lowered})
    return Generated(deriv, ks, findings, identities, emit.render(geo, lowered, report, exported))


def render_report(geo, lowered, findings, identities) -> str:
    counts = Counter(f.status for f in findings)
    return emit.environment().get_template("report/REPORT.md.j2").render(
        **emit.banner_context(geo), kernels=emit.ops_table(lowered), findings=findings, errata=check.errata(findings),
        counts={s: counts.get(s, 0) for s in ("consistent", "inconsistent", "unreadable")},
        titles=list(paper.TITLES.items()), identities=identities, paper_geometry=paper.is_paper_geometry(geo))
