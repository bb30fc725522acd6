"""The paper's figures 2, 5, 6, 9 and 10, and maps of the whole workspace, drawn from the generated
Python kernels into ``<out>/figures/`` (matplotlib, Agg, fixed dpi, no timestamps: the PNGs are
byte-stable for the pinned matplotlib and pillow).

The folder belongs to this module: ``python -m derive regenerate`` draws it from the new kernels
before it swaps them in, unless the folder it replaces holds figures drawn from exactly these
kernels (:func:`up_to_date`), which it carries over; ``python -m derive figures`` redraws it
alone.  Its ``manifest.json`` names everything the figures are drawn from (:func:`drawn_from`:
the sha256 of the kernel module, the geometry, the modules that compute and draw them, and the
versions of the libraries they call), so that ``check`` can tell stale figures without drawing
them, and records per figure the radii (``r_mm``), fixed poses (``p_mm``) and planes z
(``z_mm``) it was drawn at.  The data are in :mod:`derive.studies.manipulability`.

Every figure belongs to the geometry drawn: on the paper's robot its slices and poses are the
paper's; on another they are taken at the same place relative to its workspace (the rule in
:mod:`derive.paper.equations`).  Figs. 9 and 10 reproduce the paper's case study and are drawn for the
paper's robot only; on another robot ``python -m derive simulate --plot FILE.png`` draws the
case study mapped into its workspace (:func:`derive.studies.simulate.mapped_case_study`).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np

from .. import runtime
from ..output import MARKER, read_tree, write_tree
from ..paper import equations as paper
from . import manipulability as analysis

FOLDER = "figures"
DPI = 100


def pyplot_agg():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.titlesize": 9, "figure.dpi": DPI})
    return plt


def png_bytes(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    pyplot_agg().close(fig)
    return buf.getvalue()


def fig2(plt, kern, geo) -> bytes:
    d = analysis.fig2_workspace(kern, geo)
    p = d["p"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.4), layout="constrained")
    views = ((0, 2, "side view (x, z)"), (1, 2, "side view (y, z)"), (0, 1, "top view (x, y)"))
    for ax, (i, j, title) in zip(axes, views):
        ax.scatter(p[:, i], p[:, j], s=0.6, c="0.45", linewidths=0, rasterized=True)
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[i] + " (mm)")
        ax.set_ylabel("xyz"[j] + " (mm)")
        ax.set_title(title)
        if j == 2:
            zmin = float(np.min(p[:, 2]))
            ax.axhline(zmin, color="tab:blue", lw=0.8, label=f"true z min = {zmin:.1f}")
            if paper.is_paper_geometry(geo):
                ax.axhline(float(paper.EQ10[4].expr), color="tab:red", lw=0.8, ls="--", label="eq. (10): z min = 382.5")
            ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"Fig. 2: workspace of '{geo.name}' (surface of the r, alpha, beta box), projected")
    return png_bytes(fig)


def fig5(plt, kern, geo) -> bytes:
    d = analysis.fig5_dets(kern, geo)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.6), layout="constrained")
    m = a.pcolormesh(d["x"], d["y"], d["det_TA"].T, shading="auto", cmap="viridis")
    fig.colorbar(m, ax=a, label="det T_A (1/mm^2)")
    a.set_aspect("equal")
    a.set_title(f"det T_A over x, y at z = {d['z']:g} mm (blank: outside)")
    a.set_xlabel("x (mm)")
    a.set_ylabel("y (mm)")
    m = b.pcolormesh(np.degrees(d["alpha"]), np.degrees(d["beta"]), d["det_JA_inv"].T, shading="auto", cmap="viridis")
    fig.colorbar(m, ax=b, label="det J_A^-1 (mm^2)")
    b.set_title(f"det J_A^-1 over alpha, beta at r = {d['r']:g} mm")
    b.set_xlabel("alpha (deg)")
    b.set_ylabel("beta (deg)")
    fig.suptitle("Fig. 5: neither determinant vanishes")
    return png_bytes(fig)


ELLIPSE_SCALE = 100.0  # mm of the drawing per unit of transformation ratio


def fig6(plt, kern, geo) -> bytes:
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2), layout="constrained")
    for ax, plane in zip(axes, analysis.PLANES):
        i, j = analysis.PLANES[plane]
        for e in analysis.fig6_ellipses(kern, geo):
            if e["plane"] != plane:
                continue
            c = e["p"][[i, j]]
            v, f = e["velocity"] * ELLIPSE_SCALE + c, e["force"] * ELLIPSE_SCALE + c
            ax.plot(v[:, 0], v[:, 1], color="tab:blue", lw=1.2)
            ax.plot(f[:, 0], f[:, 1], color="tab:red", lw=1.2, ls="--")
            ax.plot(*c, "k.", ms=4)
            ax.annotate(
                f"p = [{' '.join(f'{x:g}' for x in e['p'])}]",
                c,
                textcoords="offset points",
                xytext=(6, -12),
                fontsize=7,
            )
        ax.plot([], [], color="tab:blue", label="velocity (13)")
        ax.plot([], [], color="tab:red", ls="--", label="force (15)")
        ax.set_aspect("equal")
        ax.set_xlabel(f"{plane[0]} (mm)")
        ax.set_ylabel(f"{plane[1]} (mm)")
        ax.set_title(f"in plane {plane} ({ELLIPSE_SCALE:g} mm per unit ratio)")
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle("Fig. 6: sections of the force and velocity manipulability ellipsoids")
    return png_bytes(fig)


def map_grid(plt, d, rows, title):
    fig, axes = plt.subplots(
        len(rows), len(d["r"]), figsize=(4.0 * len(d["r"]), 3.3 * len(rows)), layout="constrained", squeeze=False
    )
    al, be = np.degrees(d["alpha"]), np.degrees(d["beta"])
    for row, (key, label) in zip(axes, rows):
        values = d[key]
        lo, hi = float(np.min(values)), float(np.max(values))
        for k, ax in enumerate(row):
            m = ax.pcolormesh(al, be, values[k].T, shading="auto", cmap="viridis", vmin=lo, vmax=hi)
            cs = ax.contour(al, be, values[k].T, levels=6, colors="w", linewidths=0.5)
            ax.clabel(cs, fontsize=6, fmt="%.3g")
            ax.set_title(f"{label}, r = {d['r'][k]:g} mm")
            ax.set_xlabel("alpha (deg)")
            ax.set_ylabel("beta (deg)")
        fig.colorbar(m, ax=row, label=label)
    fig.suptitle(title)
    return png_bytes(fig)


def maps(plt, kern, geo) -> dict[str, bytes]:
    d = analysis.maps(kern, geo)
    return {
        "map_manipulability.png": map_grid(
            plt, d, (("inv_cond", "1/cond(J)"), ("w", "Yoshikawa w = |det J|")), "Manipulability over the workspace"
        ),
        "map_ratios.png": map_grid(
            plt,
            d,
            (
                ("nu_vertical", "nu along z"),
                ("phi_vertical", "phi along z"),
                ("nu_radial", "nu along the radial link"),
                ("phi_radial", "phi along the radial link"),
            ),
            "Transformation ratios (16), (17) along the vertical and along the radial link",
        ),
    }


def cldk_poses(geo) -> list:
    """The start poses Figs. 9 and 10 are drawn at: the case study's, on the paper's robot only."""
    from . import simulate

    return [simulate.CASE_P0] if paper.is_paper_geometry(geo) else []


def cldk(kern, geo) -> dict[str, bytes]:
    """Figs. 9 and 10: the paper's CLDK case study with both laws, through the Python kernels.
    Drawn only for the paper's robot: the printed trajectory and start pose belong to it
    (``simulate`` maps them into another workspace)."""
    from . import simulate

    if not paper.is_paper_geometry(geo):
        return {}
    traj = simulate.case_study(simulate.sample_times(simulate.CASE_DT, simulate.CASE_T_END))
    out = {}
    for law in ("inverse", "transpose"):
        run = simulate.simulate(traj, simulate.CASE_P0, simulate.CASE_GAIN, law, "python", None, geo.name, module=kern)
        out[f"cldk_{law}.png"] = png_bytes(simulate.figure(run))
    return out


def render(kern, geo) -> tuple[dict[str, bytes], dict]:
    """Every figure's PNG, and per figure the radii and poses it is drawn at."""
    plt = pyplot_agg()
    files = {
        "fig2_workspace.png": fig2(plt, kern, geo),
        "fig5_determinants.png": fig5(plt, kern, geo),
        "fig6_ellipses.png": fig6(plt, kern, geo),
    }
    files.update(maps(plt, kern, geo))
    files.update(cldk(kern, geo))
    return files, analysis.figure_records(geo, cldk_poses(geo))


def _sha(data) -> str:
    return hashlib.sha256(data if isinstance(data, bytes) else data.encode()).hexdigest()


def drawn_from(geo, module_text: str) -> dict:
    """What the figures depend on: the kernels, the geometry, the modules that compute and draw
    them (this one, the studies' data and the case study, the statuses that mask their data and
    stop the case study, and the paper's slices, poses and exact workspace extent they are placed
    by), and the libraries that compute, draw and encode them."""
    from importlib.metadata import version

    from ..conventions import status
    from ..paper import check as paper_check
    from . import simulate

    package = Path(__file__).resolve().parents[1]
    sources = {
        f"derive/{Path(f).resolve().relative_to(package).as_posix()}": _sha(Path(f).read_bytes())
        for f in (analysis.__file__, simulate.__file__, __file__, status.__file__, paper.__file__, paper_check.__file__)
    }
    return {
        f"python/{geo.name}.py": _sha(module_text),
        "geometry_sha256": geo.sha256,
        # the installed distributions' versions (read without importing matplotlib): matplotlib
        # draws (its layout solved by kiwisolver, its contours traced by contourpy), pillow
        # encodes, numpy and sympy compute
        **{lib: version(lib) for lib in ("contourpy", "kiwisolver", "matplotlib", "numpy", "pillow", "sympy")},
        **sources,
    }


def manifest(geo, module_text: str, files: dict, records: dict) -> str:
    return (
        json.dumps(
            {
                "made_by": MARKER,
                "drawn_from": drawn_from(geo, module_text),
                "files": {k: _sha(v) for k, v in sorted(files.items())},
                "figures": records,
            },
            indent=2,
            sort_keys=True,
        )
        + "\n"
    )


def tree(geo, module_text: str, module=None) -> dict[str, bytes | str]:
    """Every figure and the manifest, drawn from the kernel module's text (not yet on disk);
    ``module``, when given, is that text already imported."""
    import tempfile

    if module is None:
        with tempfile.TemporaryDirectory(prefix="derive-figures-") as tmp:
            path = Path(tmp) / f"{geo.name}.py"
            path.write_text(module_text, encoding="utf-8")
            module = runtime.import_python(path)
    files, records = render(module, geo)
    files["manifest.json"] = manifest(geo, module_text, files, records)
    return files


def up_to_date(out: Path, geo, module_text: str) -> dict[str, bytes] | None:
    """``out/figures``'s files when they are exactly what :func:`tree` would draw from
    ``module_text`` (not :func:`stale`, no other file, and a manifest that is the one drawing
    writes, byte for byte), for ``regenerate`` to carry over; None when they must be drawn."""
    folder = Path(out) / FOLDER
    if stale(out, geo, module_text):
        return None
    files = read_tree(folder)
    pngs = {rel: data for rel, data in files.items() if rel != "manifest.json"}
    records = analysis.figure_records(geo, cldk_poses(geo))
    if files.get("manifest.json") != manifest(geo, module_text, pngs, records).encode("utf-8"):
        return None
    return files


def write(out: Path, geo) -> list[str]:
    """Draw every figure from ``out``'s Python kernels and swap ``out/figures`` in whole."""
    module = Path(out) / "python" / f"{geo.name}.py"
    files = tree(geo, module.read_text(encoding="utf-8"))
    write_tree(files, Path(out) / FOLDER)
    return sorted(files)


def stale(out: Path, geo, module_text: str) -> list[str]:
    """Why ``out/figures`` does not belong to the kernels ``module_text`` (empty when it does)."""
    folder = Path(out) / FOLDER
    try:
        man = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return [f"{folder}/manifest.json missing or unreadable"]
    problems = []
    if man.get("drawn_from") != drawn_from(geo, module_text):
        problems.append("drawn from other kernels, another geometry, other drawing code or other libraries")
    on_disk = {p.name: _sha(p.read_bytes()) for p in folder.iterdir() if p.is_file() and p.name != "manifest.json"}
    if on_disk != man.get("files"):
        problems.append("files differ from the manifest")
    return problems
