"""The whole pipeline for one geometry: derive, build the kernels, lower them, render every
default backend's files and the manifest that lists them."""

from __future__ import annotations

import hashlib
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

from . import __version__, backends, kernels, runtime
from .backends import python
from .envelope import box_proof
from .geometry import Geometry
from .lowering import Lowered, lower
from .model import parallel as model
from .output import MANIFEST, MARKER, as_bytes
from .paper import check as paper_check


@dataclass
class Generated:
    derivation: model.Derivation
    kernels: list
    lowered: list[Lowered]
    findings: list
    identities: list
    files: dict


def generate(geo: Geometry, only=None) -> Generated:
    """Every default backend's files and the manifest; with ``only`` (backend names), just those
    backends' files."""
    deriv = model.derive(geo)
    ks = kernels.build(deriv)
    lowered = [lower(k) for k in ks]
    box_proof.prove_all(geo, lowered)
    report = only is None or "report" in only
    ctx = backends.RenderContext(
        geo,
        lowered,
        deriv,
        paper_check.compare_paper() if report else [],
        paper_check.symbolic_identities(deriv.numeric) if report else [],
    )
    if only is None or "linuxcnc" in only:
        ctx.numeric = numeric_kernels(ctx)
    files = backends.render(ctx, only)
    if only is None:
        files[MANIFEST] = manifest(geo, lowered, files)
    return Generated(deriv, ks, lowered, ctx.findings, ctx.identities, files)


def numeric_kernels(ctx: backends.RenderContext):
    """The geometry's generated Python kernels, rendered and imported, for the backends that
    evaluate them (the LinuxCNC configuration's joint limits, home pose and axis box)."""
    with tempfile.TemporaryDirectory(prefix="derive-numeric-") as tmp:
        path = Path(tmp) / f"{ctx.geo.name}.py"
        path.write_text(python.render(ctx)[f"python/{ctx.geo.name}.py"], encoding="utf-8")
        return runtime.import_python(path)


def manifest(geo: Geometry, lowered: list[Lowered], files: dict) -> str:
    """What made the folder, from which geometry, each function's operation counts, each file's hash."""
    data = {
        "made_by": MARKER,
        "generator": f"derive {__version__}",
        "geometry": {
            "name": geo.name,
            "sha256": geo.sha256,
            "file": Path(geo.source).name if geo.source else "(inline)",
        },
        "functions": {low.kernel.name: low.op_counts() for low in lowered},
        "paths": {low.kernel.name: low.box.summary() for low in lowered if low.box is not None},
        "files": {p: hashlib.sha256(as_bytes(t)).hexdigest() for p, t in sorted(files.items())},
    }
    return json.dumps(data, indent=2, sort_keys=True) + "\n"
