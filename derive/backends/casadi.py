"""The CasADi backend: a geometry's exported kernels as differentiable CasADi functions
(:mod:`derive.autodiff.sx`), saved with ``Function.save`` as ``casadi/<name>_<function>.casadi``,
and :func:`load_saved`, which reads them back (the verification calls them)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import casadi as ca

from ..autodiff.sx import EXPORTED, exported, functions
from ..geometry import Geometry
from ..lowering import Lowered
from ..model import parallel as M
from .common import RenderContext

NAME = "casadi"


def saved(fn: ca.Function) -> bytes:
    """``Function.save`` output as bytes (CasADi writes only to a file)."""
    with tempfile.TemporaryDirectory(prefix="derive-casadi-") as tmp:
        path = os.path.join(tmp, "f.casadi")
        fn.save(path)
        return Path(path).read_bytes()


def files(deriv: M.Derivation, lowered: dict[str, Lowered] | None = None) -> dict[str, bytes]:
    """{``casadi/<name>_<function>.casadi``: serialised function} for the output folder."""
    return {f"casadi/{fn.name()}.casadi": saved(fn) for fn in functions(deriv, lowered).values()}


def render(ctx: RenderContext) -> dict[str, bytes]:
    if ctx.derivation is None:
        raise ValueError("the CasADi backend saves the derivation's functions: the render context has none")
    return files(ctx.derivation, ctx.by_name)


def load_saved(out_dir: str | Path, name: str, geo: Geometry | None = None) -> dict[str, ca.Function]:
    """The saved functions of an output folder, by function name (for derive.verification): those
    of ``geo`` (default: the parallel structure's)."""
    folder = Path(out_dir) / "casadi"
    return {
        fn: ca.Function.load(str(folder / f"{name}_{fn}.casadi")) for fn in (EXPORTED if geo is None else exported(geo))
    }
