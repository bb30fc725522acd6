"""The report backend: ``REPORT.md``, each printed equation of the paper beside the derived one,
with verdicts, the errata and the derivation's identities, from ``templates/report/``."""

from __future__ import annotations

from collections import Counter

from ..paper import check as paper_check
from ..paper import equations as paper
from .common import RenderContext, environment

NAME = "report"


def render(ctx: RenderContext) -> dict[str, str]:
    counts = Counter(f.status for f in ctx.findings)
    text = (
        environment()
        .get_template("report/REPORT.md.j2")
        .render(
            **ctx.template_context(),
            findings=ctx.findings,
            errata=paper_check.errata(ctx.findings),
            counts={s: counts.get(s, 0) for s in ("consistent", "inconsistent", "unreadable")},
            titles=list(paper.TITLES.items()),
            identities=ctx.identities,
            paper_geometry=paper.is_paper_geometry(ctx.geo),
            paths=[low.box for low in ctx.lowered if low.box is not None],
        )
    )
    return {"REPORT.md": text}
