"""The backends: each output kind is one module here plus its template folder ``templates/<name>/``.

A backend module defines ``NAME`` and ``render(ctx: RenderContext) -> {relative path: text or
bytes}``; a module setting ``DEFAULT = False`` is rendered only by its own command (as LinuxCNC's
is, by ``python -m derive linuxcnc``).  Backends are found by scanning this package, so adding
one touches only its module and its template folder.  A backend that cannot serve a geometry
raises :class:`NotServed` (naming the key): the default render leaves its files out, a render of
that backend alone (its own command) fails with the message.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Collection
from types import ModuleType

from .common import NotServed, RenderContext

_SHARED = {"common", "printing"}


def discover() -> list[ModuleType]:
    """Every backend module of this package, by name (deterministic order)."""
    names = sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name not in _SHARED)
    return [importlib.import_module(f"{__name__}.{n}") for n in names]


def render(ctx: RenderContext, only: Collection[str] | None = None) -> dict[str, str | bytes]:
    """The files of every default backend (or of the backends named in ``only``)."""
    files: dict[str, str | bytes] = {}
    for backend in discover():
        if (only is None and getattr(backend, "DEFAULT", True)) or (only is not None and backend.NAME in only):
            try:
                files.update(ctx.files_of(backend))
            except NotServed:
                if only is not None:  # its own command says why (exit 2, naming the key)
                    raise
    return files


__all__ = ["NotServed", "RenderContext", "discover", "render"]
