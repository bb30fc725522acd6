"""Geometry design by optimisation, the problem (IPOPT solves it in :mod:`.solve`, :mod:`.report`
writes the result): the sides a, b (and optionally the radial range) that make the
structure most isotropic over its workspace, within leg-stroke limits and a minimum force ratio
along the radial link.

Measures (the CasADi counterparts of issue 4's manipulability measures, from the same model):

* the inverse condition number of the Jacobian, 1/kappa = sigma_min / sigma_max of J^-1 (equal
  for J); 1 means isotropic, 0 singular.  J^-1 = dq/dp is dimensionless (mm/mm), so kappa is too;
* the force transformation ratio along the radial link, phi(p, u = p/|p|) = 1/|J^T u| (eq. (17)):
  the force along the link per unit joint force; the paper's design argument is that it is large;
* the leg lengths q (for the stroke limits).

All are taken on a grid of the workspace box: r at ``n_r`` equally spaced values over [r_min,
r_max] (which move with the radial range when it is a variable) times ``n_alpha`` x ``n_beta``
equally spaced angles over the alpha and beta ranges.  With even angle counts the grid avoids
alpha = beta = 0, where for an equilateral design two singular values coincide (the rotational
symmetry about z) and the eigenvalue bounds below would lose their constraint qualification.

The smooth formulation.  With M = J^-T J^-1 (eigenvalues sigma^2), sigma_min^2 / sigma_max^2 >= t
holds exactly when some s > 0 has  s M - t I >= 0  and  I - s M >= 0  (positive semidefinite:
s <= 1 / sigma_max^2 and s sigma_min^2 >= t), and a 3x3 symmetric matrix is positive semidefinite
exactly when all seven of its principal minors are >= 0: smooth polynomial constraints, with one
auxiliary s_k per grid point, whose eigenvalues stay within [0, 1] (well scaled for IPOPT).

* worst-inverse-condition: maximise t subject to the minors at every point (an epigraph of the
  min over the grid); the optimum's worst 1/kappa is sqrt(t);
* mean-inverse-condition: one t_k per point, maximise mean_k sqrt(t_k) = mean 1/kappa.

The decision variables are scaled by the seed (a/a0, b/b0, r/r_max0) and bounded, by default,
to [1/4, 4] times the seed.  The leg-stroke limits q_min <= q_i <= q_max and phi >= phi_min hold at every
grid point; the free radial range keeps at least the seed's length r_max - r_min.  Defaults:
the stroke and phi_min are the seed's own extremes over the grid, so the seed is feasible and
the optimum fits the seed's actuators and is no weaker along the radial link.

Never worse than the seed.  With those defaults the seed lies on the boundary of the feasible
set (its shortest leg and its weakest radial force ratio are the limits), and for some
geometries it is already a local maximum there, a corner where the stroke and force-ratio
constraints meet: e.g. base 800 / platform 250 mm, r in [1100, 1900] mm, alpha, beta in [-45, 45]
deg, where along the stroke limit the worst 1/kappa falls from the seed's 0.08119 (b = 250 mm)
to 0.08058 (b ~ 365 mm) and rises again to a second corner, 0.08076 at b = 430.5 mm.  IPOPT's
default start (initial barrier parameter mu_init = 0.1, large beside the O(1) objective and
thousands of log-barrier terms) first moves deep into the feasible set, away from the seed, and
may then converge to that other, worse KKT point.  So a run is accepted only when its optimum
beats the seed on the objective's own grid by more than IMPROVEMENT_TOL (relative) and is not
worse on the validation grid; when the default start does not, IPOPT is restarted from the seed
with mu_init = RESTART_MU_INIT, which keeps the iterates next to the seed, and the better KKT
point is taken.  If neither beats the seed (the seed is then a local optimum under the
constraints) the command says so, exits 1 and writes nothing.  A seed that violates constraints
the user set (``--stroke``, ``--min-radial-force-ratio``) is not a candidate: the report names
its violations and the optimum is not compared with it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..autodiff import sx as casadi_export
from ..geometry import Geometry

OBJECTIVES = ("worst-inverse-condition", "mean-inverse-condition")
DEFAULT_GRID = (5, 6, 6)  # n_r, n_alpha, n_beta
VALIDATION_GRID = (9, 14, 14)  # a finer grid for the report, also without alpha = beta = 0
SCALE_BOUNDS = (0.25, 4.0)  # default: each design variable within these multiples of the seed
FD_STEP = 1e-6  # central differences in the scaled variables (O(1))
FEASIBILITY_RTOL = 1e-9  # the seed's constraints are checked to this relative tolerance


# --- the workspace grid and the measures ----------------------------------------------------


@dataclass(frozen=True)
class Grid:
    directions: np.ndarray  # (n_dir, 3) unit vectors R(alpha, beta) e_z
    fractions: np.ndarray  # (n_r,) positions in [0, 1] along [r_min, r_max]
    shape: tuple

    @classmethod
    def over(cls, geo: Geometry, shape=DEFAULT_GRID) -> Grid:
        n_r, n_a, n_b = shape
        dirs = [
            (math.sin(al) * math.cos(be), math.sin(be), math.cos(al) * math.cos(be))
            for al in np.linspace(*geo.alpha_range, n_a)
            for be in np.linspace(*geo.beta_range, n_b)
        ]
        return cls(np.array(dirs), np.linspace(0.0, 1.0, n_r), tuple(shape))

    def points(self, r_range) -> np.ndarray:
        """(n_r * n_dir, 3) positions p (mm)."""
        radii = r_range[0] + self.fractions * (r_range[1] - r_range[0])
        return np.concatenate([r * self.directions for r in radii])

    @property
    def size(self) -> int:
        return len(self.fractions) * len(self.directions)


@dataclass
class Design:
    a: float  # base side (mm)
    b: float  # platform side (mm)
    r_range: tuple  # (r_min, r_max) (mm)


@dataclass
class Measures:
    worst_inverse_condition: float
    mean_inverse_condition: float
    min_radial_force_ratio: float
    q_min: float
    q_max: float
    grid: tuple
    points: int


def model_functions(geo: Geometry) -> dict[str, ca.Function]:
    """q, J^-1 and the ratios with the sides a, b as inputs (see derive.casadi_export)."""
    return casadi_export.geometry_functions(geo, "sides", ("ik_p", "jinv", "ratios"))


def measures(fns, design: Design, grid: Grid) -> Measures:
    """The design's measures on a grid, evaluated numerically (SVD for the condition number)."""
    P = grid.points(design.r_range)
    n = len(P)
    qm = np.array(fns["ik_p"].map(n)(P.T, design.a, design.b))
    ji = np.array(fns["jinv"].map(n)(P.T, design.a, design.b)).reshape(3, n, 3).transpose(1, 0, 2)
    _, phi = fns["ratios"].map(n)(P.T, P.T, design.a, design.b)
    sv = np.linalg.svd(ji, compute_uv=False)
    ic = sv[:, -1] / sv[:, 0]
    return Measures(
        float(ic.min()),
        float(ic.mean()),
        float(np.array(phi).min()),
        float(qm.min()),
        float(qm.max()),
        tuple(grid.shape),
        n,
    )


def psd_minors(A) -> list:
    """The seven principal minors of a symmetric 3x3 matrix: all >= 0 iff it is PSD."""
    m2 = lambda i, j: A[i, i] * A[j, j] - A[i, j] ** 2  # noqa: E731
    return [A[0, 0], A[1, 1], A[2, 2], m2(0, 1), m2(0, 2), m2(1, 2), ca.det(A)]


# --- the problem ----------------------------------------------------------------------------


@dataclass
class Settings:
    objective: str = OBJECTIVES[0]
    stroke: tuple | None = None  # (q_min, q_max) mm; None: the seed's extremes on the grid
    min_radial_force_ratio: float | None = None  # None: the seed's minimum on the grid
    free_radial_range: bool = False
    grid: tuple = DEFAULT_GRID
    side_bounds: tuple = SCALE_BOUNDS  # each design variable within these multiples of the seed


class Problem:
    """The NLP in scaled variables w = [a/a0, b/b0, (r_min, r_max)/r_max0, t or t_k, s_k]; the
    objective is scaled by the seed's value, so that it is O(1) against IPOPT's barrier terms."""

    def __init__(self, seed: Geometry, settings: Settings):
        if not seed.equilateral:
            raise ValueError("the seed geometry must be equilateral (base.side and platform.side)")
        if settings.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}")
        self.seed_geo, self.settings = seed, settings
        self.fns = model_functions(seed)
        self.grid = Grid.over(seed, settings.grid)
        self.seed = Design(seed.base_side, seed.platform_side, tuple(seed.r_range))
        self.seed_measures = measures(self.fns, self.seed, self.grid)
        sm = self.seed_measures
        self.stroke = tuple(settings.stroke) if settings.stroke else (sm.q_min, sm.q_max)
        self.phi_min = (
            settings.min_radial_force_ratio
            if settings.min_radial_force_ratio is not None
            else sm.min_radial_force_ratio
        )
        self.scale = np.array(
            [seed.base_side, seed.platform_side] + ([seed.r_range[1]] * 2 if settings.free_radial_range else [])
        )
        self._build()

    # the design variables, unscaled, from the scaled vector (numeric or symbolic)
    def design_of(self, y):
        a, b = y[0] * self.scale[0], y[1] * self.scale[1]
        r = (y[2] * self.scale[2], y[3] * self.scale[3]) if self.settings.free_radial_range else self.seed.r_range
        return a, b, r

    def _build(self):
        n_design = len(self.scale)
        n = self.grid.size
        worst = self.settings.objective == OBJECTIVES[0]
        n_t = 1 if worst else n
        w = ca.SX.sym("w", n_design + n_t + n)
        y, t, s = w[:n_design], w[n_design : n_design + n_t], w[n_design + n_t :]
        a, b, (r_lo, r_hi) = self.design_of(y)
        # one grid point as a function, mapped over the grid
        d, frac, tk, sk = ca.SX.sym("d", 3), ca.SX.sym("frac"), ca.SX.sym("t"), ca.SX.sym("s")
        av, bv, rl, rh = (ca.SX.sym(nm) for nm in ("a", "b", "rl", "rh"))
        p = (rl + frac * (rh - rl)) * d
        q = self.fns["ik_p"](p, av, bv)
        ji = self.fns["jinv"](p, av, bv)
        _, phi = self.fns["ratios"](p, p, av, bv)
        M = ji.T @ ji
        g_point = ca.vertcat(
            q / self.stroke[1],
            phi / self.phi_min,
            *psd_minors(sk * M - tk * ca.SX.eye(3)),
            *psd_minors(ca.SX.eye(3) - sk * M),
        )
        point = ca.Function("point", [d, frac, av, bv, rl, rh, tk, sk], [g_point])
        dirs = np.tile(self.grid.directions.T, (1, len(self.grid.fractions)))
        fracs = np.repeat(self.grid.fractions, len(self.grid.directions))[None, :]
        t_all = ca.repmat(t, 1, n) if worst else t.T
        G = point.map(n)(dirs, fracs, a, b, r_lo, r_hi, t_all, s.T)
        g = [ca.vec(G)]
        per_point = g_point.numel()
        lo_pt = [self.stroke[0] / self.stroke[1]] * 3 + [1.0] + [0.0] * 14
        hi_pt = [1.0] * 3 + [ca.inf] * 15
        lbg, ubg = lo_pt * n, hi_pt * n
        if self.settings.free_radial_range:  # keep at least the seed's radial travel
            span0 = (self.seed.r_range[1] - self.seed.r_range[0]) / self.scale[2]
            g.append(y[3] - y[2])
            lbg.append(span0)
            ubg.append(ca.inf)
        assert per_point == len(lo_pt)
        seed = self.seed_measures
        f = -t[0] / seed.worst_inverse_condition**2 if worst else -ca.sum1(ca.sqrt(t)) / n / seed.mean_inverse_condition
        self.nlp = {"x": w, "f": f, "g": ca.vertcat(*g)}
        self.lbg, self.ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        lo, hi = self.settings.side_bounds
        self.lbx = np.array([lo] * n_design + [0.0] * n_t + [0.0] * n)
        self.ubx = np.array([hi] * n_design + [1.0] * n_t + [ca.inf] * n)
        self.n_design, self.n_t, self.worst = n_design, n_t, worst
        self.fg = ca.Function("fg", [w], [f, self.nlp["g"]])
        self.fg_derivatives = ca.Function("fg_derivatives", [w], [ca.gradient(f, w), ca.jacobian(self.nlp["g"], w)])

    def initial_guess(self) -> np.ndarray:
        """The seed, with s_k just below 1/sigma_max^2 and t just below s_k sigma_min^2: strictly
        inside the eigenvalue constraints."""
        P = self.grid.points(self.seed.r_range)
        n = len(P)
        ji = np.array(self.fns["jinv"].map(n)(P.T, self.seed.a, self.seed.b)).reshape(3, n, 3).transpose(1, 0, 2)
        lam = np.linalg.eigvalsh(np.einsum("kji,kjl->kil", ji, ji))
        s = 1.0 / (1.01 * lam[:, -1])
        ratio = lam[:, 0] * s
        t = np.array([0.99 * ratio.min()]) if self.worst else 0.99 * ratio
        y = self.seed_scaled()
        return np.concatenate([y, t, s])

    def seed_scaled(self) -> np.ndarray:
        y = [1.0, 1.0]
        if self.settings.free_radial_range:
            y += [self.seed.r_range[0] / self.scale[2], self.seed.r_range[1] / self.scale[3]]
        return np.array(y)

    def ipopt(self, extra: dict | None = None):
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-10,
            "ipopt.max_iter": 500,
            "ipopt.bound_relax_factor": 0.0,
            **(extra or {}),
        }
        solver = ca.nlpsol("design", "ipopt", self.nlp, opts)
        t0 = time.perf_counter()
        sol = solver(x0=self.initial_guess(), lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        seconds = time.perf_counter() - t0
        w = np.ravel(np.array(sol["x"]))
        a, b, r = self.design_of(w)
        design = Design(float(a), float(b), (float(r[0]), float(r[1])))
        return {
            "sol": sol,
            "stats": solver.stats(),
            "seconds": seconds,
            "w": w,
            "design": design,
            "measures": measures(self.fns, design, self.grid),
        }

    @property
    def objective_measure(self) -> str:
        return "worst_inverse_condition" if self.worst else "mean_inverse_condition"

    def improvement(self, m: Measures, seed: Measures) -> float:
        key = self.objective_measure
        return (getattr(m, key) - getattr(seed, key)) / getattr(seed, key)

    def seed_violations(self) -> list[str]:
        """The constraints the seed violates on the design grid (none with the default stroke and
        force ratio, which are the seed's own extremes)."""
        sm, (q_lo, q_hi), tol = self.seed_measures, self.stroke, FEASIBILITY_RTOL
        out = []
        if sm.q_min < q_lo * (1 - tol):
            out.append(f"shortest leg {sm.q_min:.6g} mm < stroke minimum {q_lo:.6g} mm")
        if sm.q_max > q_hi * (1 + tol):
            out.append(f"longest leg {sm.q_max:.6g} mm > stroke maximum {q_hi:.6g} mm")
        if sm.min_radial_force_ratio < self.phi_min * (1 - tol):
            out.append(f"radial force ratio {sm.min_radial_force_ratio:.6g} < {self.phi_min:.6g}")
        return out
