"""Solving the design problem (:mod:`.problem`) with IPOPT, from the seed and once more next to it
when that does not beat a feasible seed, and checking what IPOPT returned: the derivatives against
differences, the first-order optimality conditions recomputed, the active set."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import casadi as ca
import numpy as np

from ..geometry import Geometry
from .problem import FD_STEP, VALIDATION_GRID, Design, Grid, Measures, Problem, Settings, measures

IMPROVEMENT_TOL = 1e-8  # relative: an optimum must beat the seed by more than this (IPOPT tol 1e-10)
RESTART_MU_INIT = 1e-6  # IPOPT's initial barrier parameter for the restart next to the seed


@dataclass
class Checks:
    gradient_max_rel_error: float  # AD gradient of f and Jacobian of g against differences
    stationarity: float  # |grad f + J_g^T lam_g + lam_x|_inf, scaled by |grad f|_inf
    primal_infeasibility: float  # largest bound violation of g and x
    complementarity: float  # largest |lam| * distance to its bound
    epigraph_gap: float  # objective from t against the measure computed by SVD

    @property
    def passed(self) -> bool:
        return (
            self.gradient_max_rel_error <= 1e-5
            and self.stationarity <= 1e-6
            and self.primal_infeasibility <= 1e-6
            and self.complementarity <= 1e-6
            and self.epigraph_gap <= 1e-6
        )


@dataclass
class Result:
    settings: dict
    seed: Design
    optimum: Design
    seed_measures: Measures
    optimum_measures: Measures
    seed_validation: Measures
    optimum_validation: Measures
    solver_status: str
    success: bool
    iterations: int
    seconds: float
    objective_value: float
    checks: Checks
    constraints: dict = field(default_factory=dict)
    active: list = field(default_factory=list)  # bounds and constraint families that hold with equality
    objective_measure: str = ""  # the Measures field the objective maximises
    improvement: float = 0.0  # (optimum - seed) / seed of it, on the design grid
    validation_improvement: float = 0.0  # the same on the validation grid
    seed_violations: list = field(default_factory=list)  # the constraints the seed violates (none by default)
    attempts: list = field(default_factory=list)  # each IPOPT run: start, status, iterations, design, measure

    def as_json(self) -> dict:
        out = asdict(self)
        out["checks"]["passed"] = self.checks.passed
        out["passed"] = self.passed
        out["verdict"] = self.verdict
        return out

    @property
    def seed_feasible(self) -> bool:
        return not self.seed_violations

    @property
    def verdict(self) -> str:
        """Why the optimum is not accepted ("" when it is)."""
        if not self.success:
            return f"IPOPT did not succeed ({self.solver_status})"
        if not self.checks.passed:
            return "an optimality check failed"
        name = self.objective_measure.replace("_", " ").replace("inverse condition", "1/kappa")
        seed, opt = (
            getattr(self.seed_measures, self.objective_measure),
            getattr(self.optimum_measures, self.objective_measure),
        )
        if self.seed_feasible and self.improvement <= IMPROVEMENT_TOL:
            restarted = len(self.attempts) > 1
            return (
                f"no design better than the seed found: {name} {opt:.6g} against the seed's {seed:.6g} on the "
                f"{'x'.join(map(str, self.settings['grid']))} grid ({self.improvement:+.2e} relative)"
                + (
                    f", also after a restart from the seed with mu_init = {RESTART_MU_INIT:g}: the seed is a local "
                    "optimum under these constraints"
                    if restarted
                    else ""
                )
            )
        if self.seed_feasible and self.validation_improvement < -IMPROVEMENT_TOL:
            vs = getattr(self.seed_validation, self.objective_measure)
            vo = getattr(self.optimum_validation, self.objective_measure)
            return (
                f"better than the seed on the design grid but worse on the validation grid "
                f"{'x'.join(map(str, VALIDATION_GRID))} ({name} {vo:.6g} against {vs:.6g}): use a finer --grid"
            )
        return ""

    @property
    def passed(self) -> bool:
        return not self.verdict


def solve(problem: Problem) -> Result:
    """IPOPT from the seed; if that does not beat a feasible seed, once more from the seed with
    a small initial barrier parameter (see the module's docstring), keeping the better."""
    violations = problem.seed_violations()
    runs = [dict(problem.ipopt(), start="the seed (IPOPT's default mu_init = 0.1)")]
    if not violations and problem.improvement(runs[0]["measures"], problem.seed_measures) <= IMPROVEMENT_TOL:
        runs.append(
            dict(
                problem.ipopt({"ipopt.mu_init": RESTART_MU_INIT}),
                start=f"the seed, restarted with mu_init = {RESTART_MU_INIT:g}",
            )
        )
    ok = [r for r in runs if r["stats"]["success"]] or runs
    best = max(ok, key=lambda r: getattr(r["measures"], problem.objective_measure))
    sol, stats, w, optimum, opt_measures = best["sol"], best["stats"], best["w"], best["design"], best["measures"]
    value = -float(sol["f"]) * (
        problem.seed_measures.worst_inverse_condition**2
        if problem.worst
        else problem.seed_measures.mean_inverse_condition
    )
    measured = getattr(opt_measures, problem.objective_measure)
    reported = math.sqrt(value) if problem.worst else value
    checks = Checks(
        gradient_max_rel_error=derivative_check(problem, w),
        **kkt_residuals(
            problem,
            w,
            np.ravel(np.array(sol["g"])),
            np.ravel(np.array(sol["lam_g"])),
            np.ravel(np.array(sol["lam_x"])),
        ),
        epigraph_gap=abs(reported - measured) / measured,
    )
    validation = Grid.over(problem.seed_geo, VALIDATION_GRID)
    seed_validation = measures(problem.fns, problem.seed, validation)
    optimum_validation = measures(problem.fns, optimum, validation)
    attempts = [
        {
            "start": r["start"],
            "solver_status": r["stats"]["return_status"],
            "success": bool(r["stats"]["success"]),
            "iterations": int(r["stats"]["iter_count"]),
            "seconds": r["seconds"],
            "design": asdict(r["design"]),
            problem.objective_measure: getattr(r["measures"], problem.objective_measure),
            "chosen": r is best,
        }
        for r in runs
    ]
    return Result(
        settings={
            **asdict(problem.settings),
            "stroke": list(problem.stroke),
            "min_radial_force_ratio": problem.phi_min,
        },
        seed=problem.seed,
        optimum=optimum,
        seed_measures=problem.seed_measures,
        optimum_measures=opt_measures,
        seed_validation=seed_validation,
        optimum_validation=optimum_validation,
        solver_status=stats["return_status"],
        success=bool(stats["success"]),
        iterations=int(stats["iter_count"]),
        seconds=sum(r["seconds"] for r in runs),
        objective_value=reported,
        checks=checks,
        constraints={"variables": int(w.size), "constraints": int(problem.lbg.size), "grid_points": problem.grid.size},
        active=active_set(problem, w, np.ravel(np.array(sol["g"]))),
        objective_measure=problem.objective_measure,
        improvement=problem.improvement(opt_measures, problem.seed_measures),
        validation_improvement=problem.improvement(optimum_validation, seed_validation),
        seed_violations=violations,
        attempts=attempts,
    )


def active_set(problem: Problem, w, g, tol: float = 1e-7) -> list[str]:
    """Which design bounds and which constraint families are active at w (within tol)."""
    out = []
    names = ["a", "b"] + (["r_min", "r_max"] if problem.settings.free_radial_range else [])
    lo, hi = problem.settings.side_bounds
    for name, y in zip(names, w[: problem.n_design]):
        for side, bound in (("lower", lo), ("upper", hi)):
            if abs(y - bound) <= tol:
                out.append(f"{name} at its {side} bound ({bound:g} x seed)")
    per_point = g[: 18 * problem.grid.size].reshape(problem.grid.size, 18)
    q_lo = problem.stroke[0] / problem.stroke[1]
    if np.any(np.abs(per_point[:, :3] - q_lo) <= tol):
        out.append(f"shortest leg at the stroke's minimum {problem.stroke[0]:.6g} mm")
    if np.any(np.abs(per_point[:, :3] - 1.0) <= tol):
        out.append(f"longest leg at the stroke's maximum {problem.stroke[1]:.6g} mm")
    if np.any(np.abs(per_point[:, 3] - 1.0) <= tol):
        out.append(f"radial force ratio at its minimum {problem.phi_min:.6g}")
    if problem.settings.free_radial_range and abs(g[-1] - problem.lbg[-1]) <= tol:
        out.append("radial range at its minimum length")
    return out


def derivative_check(problem: Problem, w) -> float:
    """Largest difference between the AD derivatives of f and g (what IPOPT used) and central
    differences, relative to the largest entry of each row.  With a step of 1e-6 in O(1)
    variables, truncation (~1e-12) and rounding (~1e-10) errors are far below the 1e-5 pass
    mark; a wrong derivative is off by O(1)."""
    grad, jac = (np.array(ca.densify(v)) for v in problem.fg_derivatives(w))
    fd_grad, fd_jac = np.zeros_like(grad.ravel()), np.zeros_like(jac)
    for j in range(w.size):
        step = np.zeros(w.size)
        step[j] = FD_STEP
        fp, gp = problem.fg(w + step)
        fm, gm = problem.fg(w - step)
        fd_grad[j] = (float(fp) - float(fm)) / (2 * FD_STEP)
        fd_jac[:, j] = np.ravel(np.array(gp) - np.array(gm)) / (2 * FD_STEP)
    rows = np.vstack([grad.ravel()[None, :], jac])
    fd_rows = np.vstack([fd_grad[None, :], fd_jac])
    scale = np.maximum(np.max(np.abs(rows), axis=1, keepdims=True), 1e-12)
    return float(np.max(np.abs(rows - fd_rows) / scale))


def kkt_residuals(problem: Problem, w, g, lam_g, lam_x) -> dict:
    """The first-order optimality conditions at IPOPT's solution, recomputed here.

    CasADi's Lagrangian is f + lam_g^T g + lam_x^T w, with lam > 0 at an active upper bound
    and lam < 0 at an active lower bound."""
    grad, jac = (np.array(ca.densify(v)) for v in problem.fg_derivatives(w))
    grad = grad.ravel()
    stat = grad + jac.T @ lam_g + lam_x
    viol_g = np.maximum(np.maximum(problem.lbg - g, g - problem.ubg), 0.0)
    viol_x = np.maximum(np.maximum(problem.lbx - w, w - problem.ubx), 0.0)

    def comp(lam, v, lo, hi):
        """|lam| times the distance to the nearer finite bound (0 when the bound is active)."""
        dist = np.minimum(np.where(np.isfinite(lo), v - lo, np.inf), np.where(np.isfinite(hi), hi - v, np.inf))
        return float(np.max(np.abs(lam) * np.minimum(np.abs(dist), 1e300), initial=0.0))

    return {
        "stationarity": float(np.max(np.abs(stat)) / max(np.max(np.abs(grad)), 1e-12)),
        "primal_infeasibility": float(max(viol_g.max(initial=0.0), viol_x.max(initial=0.0))),
        "complementarity": max(comp(lam_g, g, problem.lbg, problem.ubg), comp(lam_x, w, problem.lbx, problem.ubx)),
    }


def optimise(seed: Geometry, settings: Settings) -> Result:
    return solve(Problem(seed, settings))
