"""The paper's printed equations, transcribed once, exactly as they stand in the source text.

Source: B. Siciliano, "The Tricept robot: inverse kinematics, manipulability analysis and
closed-loop direct kinematics algorithm" (text in shared/seeds/000_cfe15a0378357ae8.txt).

Nothing here is corrected: a typesetting error is transcribed as printed, so that the check
can find it.  An entry whose text cannot be read as a formula is marked unreadable, with the
text as it stands.  Each entry keeps the LaTeX of the source beside its SymPy reading.
The symbols are the model's: x, y, z of the paper are p_x, p_y, p_z; q_i are leg lengths.

The paper's machine, and where its poses land in another workspace.  Everything the paper
prints beyond the equations (Table I, the poses and slices of Figs. 5 and 6, the case study of
Section 4) belongs to one robot, the Comau Tricept HP1: equilateral, a = 600 mm, b = 173 mm,
workspace (1) r in [930, 1530] mm, alpha and beta in [-60, 60] deg.  :func:`is_paper_geometry`
is the one test of "this is the paper's robot"; on it every analysis uses the printed poses and
slices as they stand.  On any other geometry they are taken at the same place relative to that
geometry's workspace box (:func:`map_x`): in spherical coordinates, each of r, alpha and beta
is mapped affinely from the paper's range to the geometry's,

    r'     = r_min + (r - 930) / (1530 - 930) * (r_max - r_min)
    alpha' = alpha_mid + alpha / 60 deg * alpha_half       (alpha_mid, alpha_half: middle and
    beta'  = beta_mid  + beta  / 60 deg * beta_half         half-width of the geometry's range)

so the paper's axis alpha = beta = 0 goes to the middle of the box, its corners to the box's
corners, and on the paper's own box the map is the identity.  A mapped pose is then clamped
into the box, INSET of each range inside its bounds, so that rounding in p -> x cannot put it
outside (the kernels' status is OK).  Slices (radii) are mapped the same way without the inset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..model.parallel import a, alpha, b, beta, px, py, pz, r

q1, q2, q3 = sp.symbols("q_1 q_2 q_3", positive=True)
LEG_SYMBOLS = (q1, q2, q3)

s3 = sp.sqrt(3)
sa, ca, sb, cb = sp.sin(alpha), sp.cos(alpha), sp.sin(beta), sp.cos(beta)
x, y, z = px, py, pz
R1 = sp.sqrt(x**2 + y**2 + z**2)  # sqrt(x^2 + y^2 + z^2)
R2 = sp.sqrt(x**2 + z**2)  # sqrt(x^2 + z^2)
half = sp.Rational(1, 2)
third = sp.Rational(1, 3)


@dataclass(frozen=True)
class Printed:
    """One printed entry. ``expr`` is None when the source text is unreadable."""

    equation: str  # the paper's equation number
    entry: tuple | None  # 1-based (row,) or (row, col); None for a scalar
    latex: str  # as it stands in the source text
    expr: sp.Expr | None
    note: str = ""
    reading: sp.Expr | None = None  # for an unreadable entry: the most plausible reading


def _reading(entries, entry, expr):
    """Attach a plausible reading to an unreadable entry (it is checked, but stays unreadable)."""
    return [Printed(p.equation, p.entry, p.latex, p.expr, p.note, expr) if p.entry == entry else p for p in entries]


def _v(equation, items, note_of=None):
    note_of = note_of or {}
    return [Printed(equation, (i + 1,), tex, e, note_of.get(i + 1, "")) for i, (tex, e) in enumerate(items)]


def _m(equation, rows, note_of=None):
    note_of = note_of or {}
    out = []
    for i, row in enumerate(rows):
        for j, (tex, e) in enumerate(row):
            out.append(Printed(equation, (i + 1, j + 1), tex, e, note_of.get((i + 1, j + 1), "")))
    return out


# (2): O_0O_3 = [x y z]^T = [r s_a c_b, r s_b, r c_a c_b]^T
EQ2 = _v(
    "2",
    [
        (r"rs_{\alpha} c_{\beta}", r * sa * cb),
        (r"rs_{\beta}", r * sb),
        (r"rc_{\alpha} c_{\beta}", r * ca * cb),
    ],
)

# (3): R_3^0
EQ3 = _m(
    "3",
    [
        [(r"c_{\alpha}", ca), (r"-s_{\alpha}s_{\beta}", -sa * sb), (r"s_{\alpha}", sa)],
        [(r"0", sp.Integer(0)), (r"c_{\beta}", cb), (r"s_{\beta}", sb)],
        [(r"-s_{\alpha}", -sa), (r"-c_{\alpha}s_{\beta}", -ca * sb), (r"c_{\alpha}c_{\beta}", ca * cb)],
    ],
)

# (4): q_i^2, compared with the derived squared leg lengths
EQ4 = _v(
    "4",
    [
        (
            r"q_{1}^{2} = \frac{1}{3}a^{2} + \frac{1}{3}b^{2} + r^{2} - \frac{2}{3}abc_{\alpha}"
            r" - \frac{2}{\sqrt{3}}ars_{\alpha}c_{\beta}",
            third * a**2 + third * b**2 + r**2 - sp.Rational(2, 3) * a * b * ca - 2 / s3 * a * r * sa * cb,
        ),
        (
            r"q_{2}^{2} = \frac{1}{3}a^{2} + \frac{1}{3}b^{2} + r^{2}"
            r" - \frac{1}{2}ab\left(\frac{1}{3}c_{\alpha} + \frac{1}{\sqrt{3}}s_{\alpha}s_{\beta} + c_{\beta}\right)"
            r" +ar\left(\frac{1}{\sqrt{3}}s_{\alpha}c_{\beta} - s_{\beta}\right)",
            third * a**2
            + third * b**2
            + r**2
            - half * a * b * (third * ca + sa * sb / s3 + cb)
            + a * r * (sa * cb / s3 - sb),
        ),
        (
            r"q_{3}^{2} = \frac{1}{3}a^{2} + \frac{1}{3}b^{2} + r^{2}"
            r" - \frac{1}{2}ab\left(\frac{1}{3}c_{\alpha} - \frac{1}{\sqrt{3}}s_{\alpha}s_{\beta} + c_{\beta}\right)"
            r" +ar\left(\frac{1}{\sqrt{3}}s_{\alpha}c_{\beta} + s_{\beta}\right)",
            third * a**2
            + third * b**2
            + r**2
            - half * a * b * (third * ca - sa * sb / s3 + cb)
            + a * r * (sa * cb / s3 + sb),
        ),
    ],
)

_SA_NOTE = "printed s_a / c_a read as s_alpha / c_alpha (the subscript alpha set as a)"

# (6): J_A^{-1}
EQ6 = _m(
    "6",
    [
        [
            (r"\frac{r - \frac{a}{\sqrt{3}} s_{a}c_{\beta}}{q_{1}}", (r - a / s3 * sa * cb) / q1),
            (
                r"\frac{\frac{ab}{3}s_{\alpha} - \frac{ar}{\sqrt{3}} c_{a}c_{\beta}}{q_{1}}",
                (a * b / 3 * sa - a * r / s3 * ca * cb) / q1,
            ),
            (r"\frac{\frac{ar}{\sqrt{3}} s_{\alpha}s_{\beta}}{q_{1}}", (a * r / s3 * sa * sb) / q1),
        ],
        [
            (
                r"\frac{2r + \frac{a}{\sqrt{3}} s_{a}c_{\beta} - as_{\beta}}{2q_{2}}",
                (2 * r + a / s3 * sa * cb - a * sb) / (2 * q2),
            ),
            (
                r"\frac{\frac{ab}{6} s_{\alpha} - \frac{ab}{2\sqrt{3}} c_{\alpha}s_{\beta}"
                r" + \frac{ar}{\sqrt{3}} c_{\alpha}c_{\beta}}{2q_{2}}",
                (a * b / 6 * sa - a * b / (2 * s3) * ca * sb + a * r / s3 * ca * cb) / (2 * q2),
            ),
            (
                r"\frac{2p_{\beta}}{2} - \frac{ab}{2\sqrt{3}} s_{\alpha}c_{\beta} - arc_{\beta}"
                r" - \frac{ar}{\sqrt{3}} s_{\alpha}s_{\beta}}{2q_{2}}",
                None,
            ),
        ],
        [
            (
                r"\frac{2r + \frac{a}{\sqrt{3}} s_{\alpha}c_{\beta} + as_{\beta}}{2q_{3}}",
                (2 * r + a / s3 * sa * cb + a * sb) / (2 * q3),
            ),
            (
                r"\frac{\frac{ab}{6} s_{\alpha} + \frac{ab}{2\sqrt{3}} c_{\alpha}s_{\beta}"
                r" + \frac{ar}{\sqrt{3}} c_{\alpha}c_{\beta}}{2q_{3}}",
                (a * b / 6 * sa + a * b / (2 * s3) * ca * sb + a * r / s3 * ca * cb) / (2 * q3),
            ),
            (
                r"\frac{\frac{ab}{2} s_{\beta} + \frac{ab}{2\sqrt{3}} s_{\alpha}c_{\beta} + arc_{\beta}"
                r" - \frac{ar}{\sqrt{3}} s_{\alpha}s_{\beta}}{2q_{3}}",
                (a * b / 2 * sb + a * b / (2 * s3) * sa * cb + a * r * cb - a * r / s3 * sa * sb) / (2 * q3),
            ),
        ],
    ],
    note_of={
        (1, 1): _SA_NOTE,
        (1, 2): _SA_NOTE,
        (2, 1): _SA_NOTE,
        (2, 3): "the numerator opens with a garbled '\\frac{2p_{\\beta}}{2}' and an unbalanced brace; "
        "the first term cannot be read",
    },
)

# (2,3) as entry (3,3) suggests it was meant: first term (ab/2) s_beta
EQ6 = _reading(
    EQ6, (2, 3), (a * b / 2 * sb - a * b / (2 * s3) * sa * cb - a * r * cb - a * r / s3 * sa * sb) / (2 * q2)
)

# (9): T_A
EQ9 = _m(
    "9",
    [
        [
            (r"\frac{x}{\sqrt{x^{2} + y^{2} + z^{2}}}", x / R1),
            (r"\frac{y}{\sqrt{x^{2} + y^{2} + z^{2}}}", y / R1),
            (r"\frac{z}{\sqrt{x^{2} + y^{2} + z^{2}}}", z / R1),
        ],
        [
            (r"\frac{z}{x^{2} + z^{2}}", z / (x**2 + z**2)),
            (r"0", sp.Integer(0)),
            (r"-\frac{x}{x^{2} + z^{2}}", -x / (x**2 + z**2)),
        ],
        [
            (r"-\frac{xy}{(x^{2} + y^{2} + z^{2})\sqrt{x^{2} + z^{2}}}", -x * y / (R1**2 * R2)),
            (r"\frac{x^{2} + z^{2}}{(x^{2} + y^{2} + z^{2})\sqrt{x^{2} + z^{2}}}", (x**2 + z**2) / (R1**2 * R2)),
            (r"\frac{yz}{-(x^{2} + y^{2} + z^{2})\sqrt{x^{2} + z^{2}}}", y * z / (-(R1**2) * R2)),
        ],
    ],
)

# (10): the workspace limits (1) in Cartesian coordinates, for r in [930, 1530] and
# alpha, beta in [-pi/3, pi/3].  Entries: (coordinate, bound) as (1, 1) = x_min ... (3, 2) = z_max.
EQ10 = _m(
    "10",
    [
        [(r"-765\sqrt{3}", -765 * s3), (r"765\sqrt{3}", 765 * s3)],
        [(r"-765\sqrt{3}", -765 * s3), (r"765\sqrt{3}", 765 * s3)],
        [(r"382.5", sp.Rational(765, 2)), (r"1530", sp.Integer(1530))],
    ],
)
EQ10_WORKSPACE = {"r": (930, 1530), "alpha": (-sp.pi / 3, sp.pi / 3), "beta": (-sp.pi / 3, sp.pi / 3)}

EQUATIONS = {"2": EQ2, "3": EQ3, "4": EQ4, "6": EQ6, "9": EQ9, "10": EQ10}
TITLES = {
    "2": "Position of O_3 in frame 0",
    "3": "Rotation matrix R_3^0",
    "4": "Inverse kinematics (squared leg lengths)",
    "6": "Analytic inverse Jacobian J_A^{-1}",
    "9": "Transformation T_A = dx/dp",
    "10": "Cartesian extent of the workspace (1)",
}

# Table I: transformation ratios (16), (17) at certain configurations along given directions,
# as printed (p in mm; u as printed, which for the last row is p/|p| rounded to three digits).
TABLE1 = (
    {"p": (0.0, 0.0, 1530.0), "u": (0.0, 0.0, 1.0), "nu": "0.584", "phi": "1.710"},
    {"p": (0.0, 0.0, 1530.0), "u": (0.0, -1.0, 0.0), "nu": "3.653", "phi": "0.274"},
    {"p": (0.0, 0.0, 1050.0), "u": (0.0, 0.0, 1.0), "nu": "0.593", "phi": "1.686"},
    {"p": (662.5, 1325.0, 382.5), "u": (0.0, 0.0, 1.0), "nu": "2.389", "phi": "0.064"},
    {"p": (662.5, 1325.0, 382.5), "u": (0.0, -1.0, 0.0), "nu": "0.669", "phi": "0.294"},
    {"p": (662.5, 1325.0, 382.5), "u": (0.433, 0.866, 0.25), "nu": "0.583", "phi": "1.633"},
)

# Section 3's statements about the figures and the table, checked over the whole workspace.
FIG6_POSES = ((0.0, 0.0, 1530.0), (0.0, -930.0, 600.0))
FIG5_Z = 1000.0  # det T_A over x, y at z = 1000 mm
FIG5_R = 1000.0  # det J_A^-1 over alpha, beta at r = 1000 mm


# --- the paper's machine, and its poses mapped into another workspace (see the docstring) ----
PAPER_SIDES = (600.0, 173.0)  # base side a, platform side b (mm): the Comau Tricept HP1
PAPER_R = (930.0, 1530.0)  # workspace (1): r (mm)
PAPER_ANGLES_DEG = (-60.0, 60.0)  # workspace (1): alpha and beta (deg)
INSET = 1e-9  # a mapped pose stays this fraction of each range inside


def is_paper_geometry(geo) -> bool:
    """The paper's robot: equilateral with a = 600 mm and b = 173 mm, and the workspace box (1)."""
    return (
        geo.equilateral
        and (geo.base_side, geo.platform_side) == PAPER_SIDES
        and tuple(geo.r_range) == PAPER_R
        and tuple(geo.alpha_deg) == PAPER_ANGLES_DEG
        and tuple(geo.beta_deg) == PAPER_ANGLES_DEG
    )


def _affine(value: float, source: tuple, target: tuple, inset: float) -> float:
    lo, hi = target
    mapped = lo + (value - source[0]) / (source[1] - source[0]) * (hi - lo)
    margin = inset * (hi - lo)
    return min(max(mapped, lo + margin), hi - margin)


def map_radius(geo, r: float) -> float:
    """A radius (a slice) of the paper's workspace at the same place in the geometry's r range."""
    return _affine(float(r), PAPER_R, tuple(geo.r_range), 0.0)


def map_x(geo, x) -> np.ndarray:
    """A pose x = (r, alpha, beta) (mm, rad) of the paper's workspace at the same place in the
    geometry's box, INSET inside it."""
    paper_angles = tuple(math.radians(v) for v in PAPER_ANGLES_DEG)
    return np.array(
        [
            _affine(float(x[0]), PAPER_R, tuple(geo.r_range), INSET),
            _affine(float(x[1]), paper_angles, tuple(geo.alpha_range), INSET),
            _affine(float(x[2]), paper_angles, tuple(geo.beta_range), INSET),
        ]
    )


def x_of(p) -> np.ndarray:
    """x = (r, alpha, beta) of p = r (s_alpha c_beta, s_beta, c_alpha c_beta) (eq. (2))."""
    px_, py_, pz_ = (float(v) for v in p)
    r_ = math.sqrt(px_ * px_ + py_ * py_ + pz_ * pz_)
    return np.array([r_, math.atan2(px_, pz_), math.asin(py_ / r_)])


def p_of(x) -> np.ndarray:
    r_, al, be = (float(v) for v in x)
    return np.array([r_ * math.sin(al) * math.cos(be), r_ * math.sin(be), r_ * math.cos(al) * math.cos(be)])


def map_pose(geo, p) -> np.ndarray:
    """A printed pose p (mm) of the paper's robot at the same place in the geometry's box."""
    return p_of(map_x(geo, x_of(p)))
