"""What optimize writes: the optimum as a geometry file that keeps every section of its seed it does
not change, and the report of the solve and its checks."""

from __future__ import annotations

from pathlib import Path

from ..geometry import Geometry
from .problem import VALIDATION_GRID
from .solve import Result

TOML_HEADER = "# Optimised by `python -m derive optimize`"  # the first line of every geometry it writes


# --- output -----------------------------------------------------------------------------------


def geometry_toml(result: Result, seed: Geometry, name: str) -> str:
    """The optimum as a geometry file that `make regenerate GEOMETRY=...` accepts."""
    o, m = result.optimum, result.optimum_measures
    s = result.settings
    return "\n".join(
        [
            f"{TOML_HEADER} from {seed.name} ({Path(seed.source).name if seed.source else 'inline'}):",
            f"# objective {s['objective']}, leg stroke [{s['stroke'][0]:.6g}, {s['stroke'][1]:.6g}] mm,",
            f"# radial force ratio >= {s['min_radial_force_ratio']:.6g}, grid {tuple(s['grid'])};",
            f"# worst 1/kappa {m.worst_inverse_condition:.4f}, mean {m.mean_inverse_condition:.4f} "
            f"(seed {result.seed_measures.worst_inverse_condition:.4f}, "
            f"{result.seed_measures.mean_inverse_condition:.4f}).",
            "# Lengths in mm, angles in degrees (keys ending in _deg).",
            f'name = "{name}"',
            "",
            "[base]",
            f"side = {o.a!r}",
            "",
            "[platform]",
            f"side = {o.b!r}",
            "",
            "[workspace]",
            f"r = [{float(o.r_range[0])!r}, {float(o.r_range[1])!r}]",
            f"alpha_deg = [{seed.alpha_deg[0]!r}, {seed.alpha_deg[1]!r}]",
            f"beta_deg = [{seed.beta_deg[0]!r}, {seed.beta_deg[1]!r}]",
            "",
            *kept_sections(seed),
        ]
    )


def _list(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def kept_sections(seed: Geometry) -> list[str]:
    """The seed's sections that the optimisation does not change, as TOML lines: [legs] offset
    (when one is nonzero), [wrist] and [tool]."""
    lines = []
    if any(seed.leg_offsets):
        lines += ["[legs]", f"offset = {_list(seed.leg_offsets)}", ""]
    if seed.wrist is not None:
        lines += ["[wrist]", "axes = ["]
        lines += [
            f"  {{ point = {_list(a.point)}, direction = {_list(a.direction)}, limits_deg = {_list(a.limits_deg)} }},"
            for a in seed.wrist
        ]
        lines += ["]", ""]
    if seed.tool is not None:
        lines += [
            "[tool]",
            f"position = {_list(seed.tool.position)}",
            f"rotation = [{', '.join(_list(row) for row in seed.tool.rotation)}]",
            "",
        ]
    return lines


def report(result: Result) -> str:
    """The optimum beside the seed, the solver's outcome and the optimality checks, as text."""
    s, c = result.settings, result.checks
    rows = [
        ("base side a (mm)", result.seed.a, result.optimum.a),
        ("platform side b (mm)", result.seed.b, result.optimum.b),
        ("r_min (mm)", result.seed.r_range[0], result.optimum.r_range[0]),
        ("r_max (mm)", result.seed.r_range[1], result.optimum.r_range[1]),
    ]
    for label, key in (
        ("worst 1/kappa", "worst_inverse_condition"),
        ("mean 1/kappa", "mean_inverse_condition"),
        ("min radial force ratio phi", "min_radial_force_ratio"),
        ("shortest leg q_min (mm)", "q_min"),
        ("longest leg q_max (mm)", "q_max"),
    ):
        rows.append(
            (
                f"{label}, grid {'x'.join(map(str, s['grid']))}",
                getattr(result.seed_measures, key),
                getattr(result.optimum_measures, key),
            )
        )
        rows.append(
            (
                f"{label}, grid {'x'.join(map(str, VALIDATION_GRID))}",
                getattr(result.seed_validation, key),
                getattr(result.optimum_validation, key),
            )
        )
    width = max(len(r[0]) for r in rows)
    lines = [
        f"Design optimisation: {s['objective']}",
        f"  constraints: leg stroke {s['stroke'][0]:.6g} <= q <= {s['stroke'][1]:.6g} mm, "
        f"radial force ratio phi >= {s['min_radial_force_ratio']:.6g}, "
        f"radial range {'free (length >= seed)' if s['free_radial_range'] else 'fixed'}",
        f"  {'':{width}s}  {'seed':>12s}  {'optimum' if result.passed else 'result':>12s}",
    ]
    lines += [f"  {label:{width}s}  {a:12.6g}  {b:12.6g}" for label, a, b in rows]
    lines.append(f"  active at the optimum: {'; '.join(result.active) if result.active else 'none'}")
    lines += [
        f"Solver: IPOPT {result.solver_status}, {result.iterations} iterations, {result.seconds:.2f} s in IPOPT "
        f"({result.constraints['variables']} variables, {result.constraints['constraints']} constraints)",
    ]
    key = result.objective_measure
    label = key.replace("_", " ").replace("inverse condition", "1/kappa")
    for run in result.attempts:
        d = run["design"]
        lines.append(
            f"  from {run['start']}: {run['solver_status']}, {run['iterations']} iterations, {label} "
            f"{run[key]:.6g} (a = {d['a']:.6g}, b = {d['b']:.6g}, r = {d['r_range'][0]:.6g} .. "
            f"{d['r_range'][1]:.6g} mm){' <- taken' if run['chosen'] and len(result.attempts) > 1 else ''}"
        )
    if result.seed_feasible:
        lines.append(
            f"Against the seed: {label} {100 * result.improvement:+.4g} % on the "
            f"{'x'.join(map(str, s['grid']))} grid, {100 * result.validation_improvement:+.4g} % on "
            f"{'x'.join(map(str, VALIDATION_GRID))}"
        )
    else:
        lines.append(
            f"Against the seed: not compared, the seed violates the constraints ({'; '.join(result.seed_violations)})"
        )
    lines += [
        "Optimality checks:",
        f"  AD gradient and constraint Jacobian vs central differences: max rel. error {c.gradient_max_rel_error:.2e}",
        f"  KKT: stationarity {c.stationarity:.2e}, primal infeasibility {c.primal_infeasibility:.2e}, "
        f"complementarity {c.complementarity:.2e}",
        f"  objective from the epigraph vs the measure by SVD: rel. gap {c.epigraph_gap:.2e}",
        f"  {'passed' if c.passed else 'FAILED'}",
        f"Outcome: {'accepted' if result.passed else 'not accepted: ' + result.verdict}",
    ]
    return "\n".join(lines)
