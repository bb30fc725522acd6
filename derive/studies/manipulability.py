"""Manipulability and workspace analysis with the generated, vectorised Python kernels.

``sweep`` evaluates a dense grid of the (r, alpha, beta) box and checks the paper's claims of
Section 3 everywhere; the ``fig*`` functions give the data behind the figures (drawn by
:mod:`derive.studies.figures`).  Everything is computed by the generated module (``p_of_x``, ``ta``,
``jinv_analytic``, ``jinv``, ``ik_x``, ``ratios``, ``manipulability``, ``ellipsoids``);
``numpy.linalg.det`` only takes determinants of the matrices the kernels return.
Units: mm, rad (degrees only where a name says deg).

The figures' slices and poses belong to the geometry drawn.  On the paper's robot
(:func:`derive.paper.equations.is_paper_geometry`) they are the paper's: Fig. 5 at z = 1000 mm and
r = 1000 mm, Fig. 6 at p = [0 0 1530] and [0 -930 600] mm, the maps at r = 930, 1230 and
1530 mm.  On any other geometry each is taken at the same place relative to its workspace
(the rule in :mod:`derive.paper.equations`): radii and poses by ``paper.map_radius`` and
``paper.map_pose`` (so the maps are at r_min, the middle and r_max), and Fig. 5's plane
z = 1000 mm affinely from the exact z extent of the paper's box, [232.5, 1530] mm, to the
geometry's.  :func:`figure_records` lists them per figure for ``figures/manifest.json``.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from ..conventions.status import Status
from ..paper import check as paper_check
from ..paper import equations as paper

E_X, E_Y, E_Z = np.eye(3)


def grid_x(geo, r, n_alpha: int, n_beta: int):
    """Poses x = (r, alpha, beta) on an alpha x beta grid (alpha along axis 0) at one or more r."""
    al = np.linspace(*geo.alpha_range, n_alpha)
    be = np.linspace(*geo.beta_range, n_beta)
    R, A, B = np.meshgrid(np.atleast_1d(r), al, be, indexing="ij")
    return np.stack([R, A, B], axis=-1), al, be


def radial(p):
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


# --- the sweep --------------------------------------------------------------------------------


@dataclass
class Extreme:
    """Running minimum and maximum of a field over the grid, with where they occur."""

    name: str
    unit: str
    lo: float = math.inf
    hi: float = -math.inf
    x_lo: tuple = ()
    x_hi: tuple = ()

    def update(self, values, x):
        values = np.asarray(values).ravel()
        xs = x.reshape(-1, 3)
        i, j = int(np.nanargmin(values)), int(np.nanargmax(values))
        if values[i] < self.lo:
            self.lo, self.x_lo = float(values[i]), tuple(map(float, xs[i]))
        if values[j] > self.hi:
            self.hi, self.x_hi = float(values[j]), tuple(map(float, xs[j]))

    def as_json(self):
        return {
            "name": self.name,
            "unit": self.unit,
            "min": self.lo,
            "max": self.hi,
            "min_at": _where(self.x_lo),
            "max_at": _where(self.x_hi),
        }


def _where(x):
    r, al, be = x
    p = [r * math.sin(al) * math.cos(be), r * math.sin(be), r * math.cos(al) * math.cos(be)]
    return {"r": r, "alpha_deg": math.degrees(al), "beta_deg": math.degrees(be), "p": p}


TILT_BINS_DEG = (0, 10, 20, 30, 40, 50, 60, 70, 80)


FIELDS = (
    ("det_TA", "1/mm^2"),
    ("det_JA_inv", "mm^2"),
    ("det_J_inv", "1"),
    ("w", "1"),
    ("inv_cond", "1"),
    ("q1", "mm"),
    ("q2", "mm"),
    ("q3", "mm"),
    ("x", "mm"),
    ("y", "mm"),
    ("z", "mm"),
    ("phi_radial", "1"),
    ("nu_radial", "1"),
    ("phi_vertical", "1"),
    ("nu_vertical", "1"),
    ("force_axis_to_radial_deg", "deg"),
)
STATUS_NAMES = ("OK", "OUTSIDE_WORKSPACE", "SINGULAR", "INVALID_INPUT", "NOT_CONVERGED")


class _Sweep:
    """What the sweep accumulates over the slices of constant r (see :func:`sweep`)."""

    def __init__(self, kern, n_r: int):
        self.kern, self.n_r = kern, n_r
        self.fields = {k: Extreme(k, u) for k, u in FIELDS}
        self.statuses = np.zeros(5, dtype=np.int64)
        self.horizontal_faster = self.horizontal_points = 0
        self.radial_best = 0  # phi along the radial link >= phi along x, y and z
        bins = len(TILT_BINS_DEG)
        self.tilt_sum, self.tilt_min, self.tilt_n = np.zeros(bins), np.full(bins, np.inf), np.zeros(bins)
        self.tilt_at_rmax = None
        self.prev = None  # nu_z, phi_z at the previous r, for the trend in r
        self.trend = {"nu_z_up_as_r_down": 0, "phi_z_down_as_r_down": 0, "pairs": 0}

    def add(self, k: int, x) -> None:
        """The slice k (of r increasing with k) at the spherical coordinates x."""
        kern, fields = self.kern, self.fields
        p, st = kern.p_of_x(x, return_status=True)
        self.statuses += np.bincount(st.ravel(), minlength=5)
        fields["x"].update(p[..., 0], x)
        fields["y"].update(p[..., 1], x)
        fields["z"].update(p[..., 2], x)
        fields["det_TA"].update(np.abs(np.linalg.det(kern.ta(p))), x)
        fields["det_JA_inv"].update(np.abs(np.linalg.det(kern.jinv_analytic(x))), x)
        fields["det_J_inv"].update(np.abs(np.linalg.det(kern.jinv(p))), x)
        w, inv_cond = kern.manipulability(p)
        fields["w"].update(w, x)
        fields["inv_cond"].update(inv_cond, x)
        q = kern.ik_x(x)
        for i in range(3):
            fields[f"q{i + 1}"].update(q[..., i], x)
        ur = radial(p)
        phi_r, nu_z, phi_z = self.add_ratios(p, ur, x)
        _, _, axes = kern.ellipsoids(p)
        strongest = axes[..., :, 2]  # the force ellipsoid's major axis
        angle = np.degrees(np.arccos(np.clip(np.abs(np.sum(strongest * ur, axis=-1)), 0, 1)))
        fields["force_axis_to_radial_deg"].update(angle, x)
        self.add_tilt(k, p, phi_r)
        if self.prev is not None:  # r grows with k: compare this r with the previous, smaller one
            self.trend["nu_z_up_as_r_down"] += int(np.sum(self.prev[0] > nu_z))
            self.trend["phi_z_down_as_r_down"] += int(np.sum(self.prev[1] < phi_z))
            self.trend["pairs"] += nu_z.size
        self.prev = (nu_z, phi_z)

    def add_ratios(self, p, ur, x):
        """The transformation ratios along the radial link and the axes; (phi_r, nu_z, phi_z)."""
        kern = self.kern
        nu_r, phi_r = kern.ratios(p, ur)
        nu_z, phi_z = kern.ratios(p, E_Z)
        nu_x, phi_x = kern.ratios(p, E_X)
        nu_y, phi_y = kern.ratios(p, E_Y)
        for name, v in (("phi_radial", phi_r), ("nu_radial", nu_r), ("phi_vertical", phi_z), ("nu_vertical", nu_z)):
            self.fields[name].update(v, x)
        self.horizontal_faster += int(np.sum((nu_x > nu_z) & (nu_y > nu_z)))
        self.horizontal_points += nu_z.size
        self.radial_best += int(np.sum((phi_r >= phi_x) & (phi_r >= phi_y) & (phi_r >= phi_z)))
        return phi_r, nu_z, phi_z

    def add_tilt(self, k: int, p, phi_r) -> None:
        """phi along the radial link binned by the link's tilt from the vertical."""
        tilt = np.degrees(np.arccos(np.clip(p[..., 2] / np.linalg.norm(p, axis=-1), -1, 1)))
        b = np.clip(np.searchsorted(TILT_BINS_DEG, tilt, side="right") - 1, 0, len(TILT_BINS_DEG) - 1)
        np.add.at(self.tilt_sum, b, phi_r)
        np.add.at(self.tilt_n, b, 1)
        np.minimum.at(self.tilt_min, b, phi_r)
        if k == self.n_r - 1:  # the paper's comparison (rows 1, 2 against 4 to 6) is at the largest r
            s_max, n_max = np.zeros(len(TILT_BINS_DEG)), np.zeros(len(TILT_BINS_DEG))
            np.add.at(s_max, b, phi_r)
            np.add.at(n_max, b, 1)
            self.tilt_at_rmax = [float(a / c) if c else None for a, c in zip(s_max, n_max)]

    def claims(self, kern, geo) -> dict:
        """The paper's claims of Section 3, as the sweep found them."""
        fields, trend = self.fields, self.trend
        return {
            "T_A nonsingular in the workspace": {"holds": fields["det_TA"].lo > 0, "min_abs_det": fields["det_TA"].lo},
            "J_A^-1 nonsingular in the workspace": {
                "holds": fields["det_JA_inv"].lo > 0,
                "min_abs_det": fields["det_JA_inv"].lo,
            },
            "faster horizontally than vertically (nu_x, nu_y > nu_z)": {
                "fraction_of_poses": self.horizontal_faster / self.horizontal_points
            },
            "largest force along the radial link (phi_radial >= phi_x, phi_y, phi_z)": {
                "fraction_of_poses": self.radial_best / self.horizontal_points,
                "max_angle_force_axis_to_radial_deg": fields["force_axis_to_radial_deg"].hi,
            },
            "radial force capability improves as the link turns vertical": {
                "tilt_bins_deg": list(TILT_BINS_DEG),
                "phi_radial_mean": [float(s / c) if c else None for s, c in zip(self.tilt_sum, self.tilt_n)],
                "phi_radial_min": [float(m) if np.isfinite(m) else None for m in self.tilt_min],
                "phi_radial_mean_at_r_max": self.tilt_at_rmax,
                "points": [int(c) for c in self.tilt_n],
            },
            "as z decreases nu_z increases and phi_z decreases (along each radial line, r decreasing)": {
                "fraction_nu_z_increases": trend["nu_z_up_as_r_down"] / trend["pairs"],
                "fraction_phi_z_decreases": trend["phi_z_down_as_r_down"] / trend["pairs"],
                "axis": axis_trend(kern, geo),
            },
        }


def sweep(kern, geo, n_r: int = 61, n_alpha: int = 121, n_beta: int = 121, progress: bool = True) -> dict:
    """The whole workspace box on an n_r x n_alpha x n_beta grid (bounds included)."""
    t0 = time.perf_counter()
    rs = np.linspace(*geo.r_range, n_r)
    acc = _Sweep(kern, n_r)
    for k, r in enumerate(rs):
        x, _, _ = grid_x(geo, r, n_alpha, n_beta)
        acc.add(k, x[0])
        if progress:
            _progress(k + 1, n_r, t0)
    elapsed = time.perf_counter() - t0
    fields = acc.fields
    exact = paper_check.workspace_extent({"r": geo.r_range, "alpha": geo.alpha_range, "beta": geo.beta_range})
    printed = [[float(e.expr) for e in paper.EQ10[2 * i : 2 * i + 2]] for i in range(3)]
    legs = {
        f"q{i + 1}": {
            "min": fields[f"q{i + 1}"].lo,
            "max": fields[f"q{i + 1}"].hi,
            "stroke": fields[f"q{i + 1}"].hi - fields[f"q{i + 1}"].lo,
        }
        for i in range(3)
    }
    return {
        "grid": {
            "r": [*geo.r_range, n_r],
            "alpha_deg": [*geo.alpha_deg, n_alpha],
            "beta_deg": [*geo.beta_deg, n_beta],
            "points": n_r * n_alpha * n_beta,
            "step_r_mm": float(rs[1] - rs[0]),
            "step_alpha_deg": (geo.alpha_deg[1] - geo.alpha_deg[0]) / (n_alpha - 1),
            "step_beta_deg": (geo.beta_deg[1] - geo.beta_deg[0]) / (n_beta - 1),
            "seconds": elapsed,
            "statuses": {s: int(c) for s, c in zip(STATUS_NAMES, acc.statuses)},
        },
        "fields": {k: f.as_json() for k, f in fields.items()},
        "bounds": [
            {
                "axis": ax,
                "printed_eq10": printed[i] if paper.is_paper_geometry(geo) else None,
                "exact": [float(v) for v in exact[i]],
                "grid": [fields[ax].lo, fields[ax].hi],
            }
            for i, ax in enumerate("xyz")
        ],
        "legs": legs,
        "claims": acc.claims(kern, geo),
    }


def axis_trend(kern, geo, n: int = 601) -> dict:
    """nu and phi along the vertical on the workspace's axis, over the r range: the radial line
    through the middle of the alpha and beta ranges (x = y = 0 for the paper's box, where the
    paper compares rows 1 and 3 of Table I)."""
    d = paper.p_of((1.0, sum(geo.alpha_range) / 2, sum(geo.beta_range) / 2))
    p = np.linspace(*geo.r_range, n)[:, None] * d
    z = p[:, 2]
    nu, phi = kern.ratios(p, E_Z)
    return {
        "z_mm": [float(z[0]), float(z[-1])],
        "nu_z": [float(nu[0]), float(nu[-1])],
        "phi_z": [float(phi[0]), float(phi[-1])],
        "nu_z_decreasing_in_z": bool(np.all(np.diff(nu) < 0)),
        "phi_z_increasing_in_z": bool(np.all(np.diff(phi) > 0)),
    }


def _progress(done: int, total: int, t0: float) -> None:
    width = 30
    filled = int(width * done / total)
    sys.stderr.write(
        f"\rsweep [{'#' * filled}{'.' * (width - filled)}] {done}/{total} r-slices {time.perf_counter() - t0:5.1f} s"
    )
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def text(res: dict) -> str:
    g = res["grid"]
    lines = [
        f"Workspace grid: r {g['r'][0]:g}..{g['r'][1]:g} mm x {g['r'][2]}, "
        f"alpha {g['alpha_deg'][0]:g}..{g['alpha_deg'][1]:g} deg x {g['alpha_deg'][2]}, "
        f"beta {g['beta_deg'][0]:g}..{g['beta_deg'][1]:g} deg x {g['beta_deg'][2]} = {g['points']} poses "
        f"(steps {g['step_r_mm']:g} mm, {g['step_alpha_deg']:g} deg, {g['step_beta_deg']:g} deg) "
        f"in {g['seconds']:.1f} s"
    ]
    lines.append("Extremes (|det| of the kernels' matrices; where: r mm, alpha deg, beta deg):")
    for f in res["fields"].values():
        at = lambda w: f"r {w['r']:.0f}, alpha {w['alpha_deg']:+.0f}, beta {w['beta_deg']:+.0f}"  # noqa: E731
        lines.append(
            f"  {f['name']:26s} min {f['min']:11.5g} at ({at(f['min_at'])})   "
            f"max {f['max']:11.5g} at ({at(f['max_at'])}) {f['unit']}"
        )
    lines.append("Cartesian bounds (mm): printed eq. (10) | exact over the box | grid")
    for b in res["bounds"]:
        pr = (
            f"[{b['printed_eq10'][0]:.1f}, {b['printed_eq10'][1]:.1f}]"
            if b["printed_eq10"]
            else "(not the paper's robot)"
        )
        flag = ""
        if b["printed_eq10"] and any(abs(x - y) > 1e-6 for x, y in zip(b["printed_eq10"], b["exact"])):
            flag = "  <- printed bound is wrong"
        lines.append(
            f"  {b['axis']}: {pr:>22s} | [{b['exact'][0]:.1f}, {b['exact'][1]:.1f}] | "
            f"[{b['grid'][0]:.1f}, {b['grid'][1]:.1f}]{flag}"
        )
    lines.append("Leg lengths over the workspace (mm; grid values):")
    for name, leg in res["legs"].items():
        lines.append(f"  {name}: {leg['min']:.1f} .. {leg['max']:.1f}, stroke {leg['stroke']:.1f}")
    lines.append("Claims of Section 3, checked at every grid pose:")
    for claim, v in res["claims"].items():
        lines.append(f"  {claim}:")
        for key, val in v.items():
            lines.append(f"    {key}: {_fmt(val)}")
    return "\n".join(lines)


def _fmt(val):
    if isinstance(val, float):
        return f"{val:.6g}"
    if isinstance(val, list):
        return "[" + ", ".join(_fmt(v) for v in val) + "]"
    if isinstance(val, dict):
        return "{" + ", ".join(f"{k}: {_fmt(v)}" for k, v in val.items()) + "}"
    return str(val)


# --- the data behind the figures ------------------------------------------------------------


def fig2_workspace(kern, geo, n: int = 61) -> dict:
    """Points on the six faces of the (r, alpha, beta) box, in Cartesian coordinates (mm)."""
    t = np.linspace(0.0, 1.0, n)
    lo = np.array([geo.r_range[0], geo.alpha_range[0], geo.beta_range[0]])
    hi = np.array([geo.r_range[1], geo.alpha_range[1], geo.beta_range[1]])
    faces = []
    for fixed in range(3):
        free = [i for i in range(3) if i != fixed]
        U, V = np.meshgrid(t, t, indexing="ij")
        for end in (lo[fixed], hi[fixed]):
            x = np.empty(U.shape + (3,))
            x[..., fixed] = end
            x[..., free[0]] = lo[free[0]] + U * (hi[free[0]] - lo[free[0]])
            x[..., free[1]] = lo[free[1]] + V * (hi[free[1]] - lo[free[1]])
            faces.append(x.reshape(-1, 3))
    x = np.concatenate(faces)
    return {"x": x, "p": kern.p_of_x(x)}


def fig5_slices(geo) -> tuple[float, float]:
    """Fig. 5's plane z (left panel) and radius r (right panel), mm."""
    if paper.is_paper_geometry(geo):
        return paper.FIG5_Z, paper.FIG5_R
    own = [float(v) for v in _extent(geo)[2]]
    theirs = [float(v) for v in paper_check.workspace_extent(paper.EQ10_WORKSPACE)[2]]
    z = own[0] + (paper.FIG5_Z - theirs[0]) / (theirs[1] - theirs[0]) * (own[1] - own[0])
    return z, paper.map_radius(geo, paper.FIG5_R)


def _extent(geo):
    return paper_check.workspace_extent({"r": geo.r_range, "alpha": geo.alpha_range, "beta": geo.beta_range})


def fig5_dets(kern, geo, n: int = 161) -> dict:
    """det T_A over x, y in the plane z (NaN outside the workspace); det J_A^-1 over alpha, beta
    at the radius r (both from :func:`fig5_slices`)."""
    z, r = fig5_slices(geo)
    extent = _extent(geo)
    xs = np.linspace(float(extent[0][0]), float(extent[0][1]), n)
    ys = np.linspace(float(extent[1][0]), float(extent[1][1]), n)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    p = np.stack([X, Y, np.full_like(X, z)], axis=-1)
    ta, st = kern.ta(p, return_status=True)
    det_ta = np.where(st == Status.OK, np.linalg.det(ta), np.nan)
    x, al, be = grid_x(geo, r, n, n)
    det_ja = np.linalg.det(kern.jinv_analytic(x[0]))
    return {"x": xs, "y": ys, "z": z, "det_TA": det_ta, "alpha": al, "beta": be, "r": r, "det_JA_inv": det_ja}


PLANES = {"yz": (1, 2), "xz": (0, 2)}


def ellipse_sections(kern, p, plane: str, n: int = 361) -> dict:
    """The sections of the velocity (13) and force (15) ellipsoids at p by a coordinate plane
    through p: points (n, 2) in the plane's coordinates, relative to p."""
    i, j = PLANES[plane]
    J = kern.jacobian(np.asarray(p, float))
    JJt = J @ J.T
    t = np.linspace(0.0, 2 * np.pi, n)
    dirs = np.stack([np.cos(t), np.sin(t)], axis=-1)
    out = {}
    for name, m in (("velocity", np.linalg.inv(JJt)), ("force", JJt)):
        sub = m[np.ix_([i, j], [i, j])]
        radius = 1.0 / np.sqrt(np.einsum("ni,ij,nj->n", dirs, sub, dirs))
        out[name] = dirs * radius[:, None]
    return out


def fig6_poses(geo) -> list[np.ndarray]:
    """Fig. 6's poses (mm): the printed ones on the paper's robot, else mapped into the box."""
    if paper.is_paper_geometry(geo):
        return [np.array(p) for p in paper.FIG6_POSES]
    return [paper.map_pose(geo, p) for p in paper.FIG6_POSES]


def fig6_ellipses(kern, geo) -> list[dict]:
    return [{"p": p, "plane": plane, **ellipse_sections(kern, p, plane)} for p in fig6_poses(geo) for plane in PLANES]


MAP_RADII = (930.0, 1230.0, 1530.0)  # the paper's r_min, middle and r_max


def map_radii(geo) -> tuple[float, ...]:
    """The maps' radii: MAP_RADII on the paper's robot, else r_min, the middle and r_max."""
    if paper.is_paper_geometry(geo):
        return MAP_RADII
    return tuple(paper.map_radius(geo, r) for r in MAP_RADII)


def maps(kern, geo, n: int = 121) -> dict:
    """inv_cond, w and the ratios along the vertical and the radial link over (alpha, beta)
    at the radii :func:`map_radii` (axis 0: r, 1: alpha, 2: beta)."""
    radii = np.array(map_radii(geo))
    x, al, be = grid_x(geo, radii, n, n)
    p = kern.p_of_x(x)
    w, inv_cond = kern.manipulability(p)
    nu_z, phi_z = kern.ratios(p, E_Z)
    nu_r, phi_r = kern.ratios(p, radial(p))
    return {
        "r": radii,
        "alpha": al,
        "beta": be,
        "w": w,
        "inv_cond": inv_cond,
        "nu_vertical": nu_z,
        "phi_vertical": phi_z,
        "nu_radial": nu_r,
        "phi_radial": phi_r,
    }


def _record(r=(), p=(), z=()) -> dict:
    return {"r_mm": [float(v) for v in r], "p_mm": [[float(c) for c in v] for v in p], "z_mm": [float(v) for v in z]}


def figure_records(geo, cldk_poses=()) -> dict:
    """Per figure file, the radii (r_mm), fixed poses (p_mm) and planes z (z_mm) it is drawn at;
    Fig. 2 draws the box's surface, recorded by the radii of its two spherical faces; ``cldk_poses``
    are the start poses of Figs. 9 and 10 (drawn for the paper's robot only)."""
    z, r = fig5_slices(geo)
    out = {
        "fig2_workspace.png": _record(r=geo.r_range),
        "fig5_determinants.png": _record(r=[r], z=[z]),
        "fig6_ellipses.png": _record(p=fig6_poses(geo)),
    }
    for name in ("map_manipulability.png", "map_ratios.png"):
        out[name] = _record(r=map_radii(geo))
    for name in ("cldk_inverse.png", "cldk_transpose.png"):
        if cldk_poses:
            out[name] = _record(p=cldk_poses)
    return out
