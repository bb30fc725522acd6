"""The whole pipeline for one geometry: derive, build the kernels, lower them, render every
default backend's files and the manifest that lists them; and the CPU seconds each stage took
(``Generated.phases``, which ``regenerate --phases`` writes and ``make bench`` tabulates)."""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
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
    # the generated Python kernels, imported (None when the LinuxCNC backend was not rendered)
    numeric: object = None
    # CPU seconds (time.process_time) of each stage, in the order they ran
    phases: dict[str, float] = field(default_factory=dict)

    def __getstate__(self) -> dict:
        """A pickled result leaves the imported module out (a module cannot be pickled; the
        generated Python file is in ``files`` and :mod:`derive.runtime` loads it again)."""
        return {**self.__dict__, "numeric": None}


@contextmanager
def timed(phases: dict[str, float], name: str) -> Iterator[None]:
    """Add the CPU seconds the block takes to ``phases[name]``."""
    t0 = time.process_time()
    try:
        yield
    finally:
        phases[name] = phases.get(name, 0.0) + time.process_time() - t0


def generate(geo: Geometry, only=None) -> Generated:
    """Every default backend's files and the manifest; with ``only`` (backend names), just those
    backends' files."""
    phases: dict[str, float] = {}
    with timed(phases, "derivation and the kernels' IR"):
        deriv = model.derive(geo)
        ks = kernels.build(deriv)
    with timed(phases, "lowering (CSE, scheduling)"):
        lowered = [lower(k) for k in ks]
    with timed(phases, "the box proof (interval arithmetic)"):
        box_proof.prove_all(geo, lowered)
    report = only is None or "report" in only
    with timed(phases, "the paper check (for REPORT.md)"):
        ctx = backends.RenderContext(
            geo,
            lowered,
            deriv,
            paper_check.compare_paper() if report else [],
            paper_check.symbolic_identities(deriv.numeric) if report else [],
        )
    if only is None or "linuxcnc" in only:
        ctx.files_of(python)  # rendered here (its own phase below), then imported
        with timed(phases, "the generated Python imported"):
            ctx.numeric = numeric_kernels(ctx)
    files = backends.render(ctx, only)
    for name, seconds in ctx.seconds.items():
        phases[f"backend {name}"] = seconds
    if only is None:
        with timed(phases, "manifest.json"):
            files[MANIFEST] = manifest(geo, lowered, files)
    return Generated(deriv, ks, lowered, ctx.findings, ctx.identities, files, ctx.numeric, phases)


def numeric_kernels(ctx: backends.RenderContext):
    """The geometry's generated Python kernels (the Python backend's file, rendered once per
    context), imported, for the backends that evaluate them (the LinuxCNC configuration's joint
    limits, home pose and axis box) and for the figures."""
    with tempfile.TemporaryDirectory(prefix="derive-numeric-") as tmp:
        path = Path(tmp) / f"{ctx.geo.name}.py"
        path.write_text(ctx.files_of(python)[f"python/{ctx.geo.name}.py"], encoding="utf-8")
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
