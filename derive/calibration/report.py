"""What `calibrate` writes: the calibrated geometry (TOML), the report (Markdown), the JSON, and
the text it prints.  Each file starts with a line by which a later run recognises it as its own
(derive.output writes only new files or files of this command)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from .. import output
from ..geometry import Geometry, from_dict
from . import digits
from . import measurement as ms

TOML_HEADER = "# Calibrated by `python -m derive calibrate`"
TRUTH_HEADER = "# Synthetic truth of `python -m derive calibrate --simulate`"
REPORT_HEADER = "<!-- Written by `python -m derive calibrate`: the calibration report -->"
JSON_COMMAND = "calibrate"


def ours_toml(data: bytes) -> bool:
    return data.startswith(TOML_HEADER.encode())


def ours_report(data: bytes) -> bool:
    return data.startswith(REPORT_HEADER.encode())


def ours_json(data: bytes) -> bool:
    try:
        obj = json.loads(data)
    except ValueError:
        return False
    return isinstance(obj, dict) and obj.get("made_by") == output.MARKER and obj.get("command") == JSON_COMMAND


def geometry_toml(geo: Geometry, theta, header: list[str]) -> str:
    """A geometry file with explicit points and [legs] offset, every length to the digits of
    derive.calibration.digits (the same file on every machine); validated by derive.geometry."""
    base, plat, off = ms.split(theta)

    def pts(rows):
        return "[" + ", ".join("[" + ", ".join(repr(digits.length(c)) for c in row) + "]" for row in rows) + "]"

    text = "\n".join(
        [
            *header,
            "# Lengths in mm, angles in degrees (keys ending in _deg).",
            f'name = "{geo.name}"',
            "",
            "[base]          # fixed-base leg joints (Cardan), frame 0",
            f"points = {pts(base)}",
            "",
            "[platform]      # mobile-base leg joints (spherical), frame 3",
            f"points = {pts(plat)}",
            "",
            "[legs]          # encoder zero offsets: the joint value is the reading q_i = |d_i| - o_i",
            f"offset = [{', '.join(repr(digits.length(o)) for o in off)}]",
            "",
            "[workspace]",
            f"r = [{geo.r_range[0]!r}, {geo.r_range[1]!r}]",
            f"alpha_deg = [{geo.alpha_deg[0]!r}, {geo.alpha_deg[1]!r}]",
            f"beta_deg = [{geo.beta_deg[0]!r}, {geo.beta_deg[1]!r}]",
            "",
        ]
    )
    from_dict(tomllib.loads(text), "calibrated geometry")  # raises GeometryError naming the key
    return text


def calibrated_toml(geo: Geometry, res: dict, geometry_file, data_file) -> str:
    r = res["residuals"]
    idn = res["identifiability"]
    header = [
        f"{TOML_HEADER} from {Path(str(geometry_file)).name} and {Path(str(data_file)).name}:",
        f"# {res['poses_used']} of {res['poses']} poses, target {res['target']} mm in frame 3; "
        f"{idn['identified']} of {idn['parameters']} parameter combinations identified "
        f"(threshold {idn['threshold']:g}, condition number {idn['condition_number_identified']:.4g});",
        *(
            [
                f"# PARTIAL (--allow-partial): {idn['identified']} of the {idn['identifiable']} combinations this "
                f"target can identify; {len(idn['unidentified'])} kept at their nominal values (listed in the report)."
            ]
            if idn["partial"]
            else []
        ),
        f"# residual RMS {r['before']['rms']:.4g} mm before, {r['after']['rms']:.4g} mm after "
        f"(max {r['before']['max']:.4g} -> {r['after']['max']:.4g} mm); "
        f"{res['cross_validation']['folds']}-fold prediction RMS {res['cross_validation']['rms']:.4g} mm.",
        "# Regenerate with: make regenerate GEOMETRY=<this file>",
    ]
    return geometry_toml(geo, res["theta"], header)


def truth_toml(geo: Geometry, theta, perturb: float, seed) -> str:
    return geometry_toml(
        geo,
        theta,
        [
            f"{TRUTH_HEADER}: the nominal {geo.name}",
            f"# with N(0, {perturb:g}^2) mm added to every base and platform coordinate and encoder offset "
            f"(seed {seed}).",
        ],
    )


def as_json(res: dict, inputs: dict, files: dict) -> str:
    out = {"made_by": output.MARKER, "command": JSON_COMMAND, "inputs": inputs, **res, "files": files}
    return json.dumps(out, indent=2) + "\n"


def _f(v, digits=4):
    return "-" if v is None else f"{v:.{digits}g}"


def markdown(res: dict, inputs: dict) -> str:
    """The report as Markdown, section by section."""
    lines = _md_residuals(res, inputs) + _md_outliers(res) + _md_identifiability(res["identifiability"])
    lines += _md_parameters(res)
    if "truth" in res:
        lines += _md_truth(res["truth"])
    lines += _md_solver(res)
    return "\n".join(lines) + "\n"


def _md_residuals(res: dict, inputs: dict) -> list:
    """The header, what was calibrated on what, and the residuals before, after and predicted."""
    r, cv = res["residuals"], res["cross_validation"]
    return [
        REPORT_HEADER,
        "# Calibration report",
        "",
        f"Nominal geometry `{inputs['geometry']}`, data `{inputs['data']}` ({res['poses']} poses, "
        f"{res['poses_used']} used), target {res['target']} mm in frame 3.",
        "",
        "## Residuals",
        "",
        "|e_k| = |m_k - m(p(q_k))|: the measured target position against the one the readings give through the",
        "direct kinematics (mm); RMS = sqrt(mean |e_k|^2), per coordinate divide by sqrt(3).",
        "",
        "| | RMS (mm) | max (mm) |",
        "| --- | ---: | ---: |",
        f"| nominal geometry | {_f(r['before']['rms'])} | {_f(r['before']['max'])} |",
        f"| calibrated, poses used | {_f(r['after']['rms'])} | {_f(r['after']['max'])} |",
        f"| calibrated, all poses | {_f(r['after_all_poses']['rms'])} | {_f(r['after_all_poses']['max'])} |",
        f"| {cv['folds']}-fold prediction (calibrated on the other folds) | {_f(cv['rms'])} | {_f(cv['max'])} |",
        "",
        f"Noise estimate sigma = {_f(r['sigma'])} mm per coordinate (RSS / (3n - k)); robust "
        f"{_f(r['sigma_robust'])} mm.",
        "",
    ]


def _md_outliers(res: dict) -> list:
    """The rule poses were dropped by, and the poses it dropped."""
    lines = [
        "## Outliers",
        "",
        f"Rule: {res['outlier_rule']}.",
        "",
    ]
    if res["outliers"]:
        lines += ["| pose | line | residual (mm) | sigmas |", "| ---: | ---: | ---: | ---: |"]
        lines += [
            f"| {o['pose']} | {o['line']} | {_f(o['residual'])} | {_f(o['sigmas'], 3)} |" for o in res["outliers"]
        ]
    else:
        lines.append("None.")
    return lines


def _md_identifiability(idn: dict) -> list:
    """What the data identify, what they leave at nominal values and why, the weakest direction."""
    lines = [
        "",
        "## Identifiability",
        "",
        f"Columns: {idn['column_scaling']}.  Threshold: singular values below {idn['threshold']:g} times the largest.",
        f"{idn['identified']} of {idn['parameters']} combinations identified; condition number "
        f"{_f(idn['condition_number'])} over all 21, {_f(idn['condition_number_identified'])} over the identified.",
        "",
        "Relative singular values: " + ", ".join(f"{s:.3g}" for s in idn["singular_values_relative"]) + ".",
        "",
    ]
    if idn["partial"]:
        lines += [
            f"**Partial calibration** (--allow-partial): the data identify {idn['identified']} of the "
            f"{idn['identifiable']} combinations this target can identify on this geometry; every combination "
            "below stayed at its nominal value.",
            "",
        ]
    if idn["unidentified"]:
        lines += ["Kept at their nominal values (changes of the parameters, in mm, that the data do not see):", ""]
        lines += [f"* {u['relative_singular_value']:.3g}: {u['text']}" for u in idn["unidentified"]]
        lines.append("")
    if idn["unidentified"]:
        lines += [
            "Share of each named combination that lies in the unidentified subspace (scaled coordinates): "
            + "; ".join(f"{k} {v:.3f}" for k, v in idn["unidentified_share_of"].items())
            + ".",
            "",
        ]
    if idn["weakest_identified"]:
        w = idn["weakest_identified"]
        lines += [f"Weakest identified: {w['relative_singular_value']:.3g}: {w['text']}.", ""]
    leg_angles = "; ".join(
        f"leg {i + 1} {lo:.2f} to {hi:.2f}" for i, (lo, hi) in enumerate(idn["leg_angle_to_radial_link_deg"])
    )
    lines += ["Angle between each leg and the radial link over the poses (deg): " + leg_angles + ".", ""]
    return lines


def _md_parameters(res: dict) -> list:
    """The parameter table: nominal, estimate, change, std, and the error against the truth when known."""
    lines = [
        "## Parameters",
        "",
        "Standard deviations from sigma^2 (J^T J)^-1 in the identified subspace, with the unidentified combinations",
        "held at their nominal values; a parameter marked * takes part in one of them "
        "(its std does not cover that part).",
        "",
        "| parameter | nominal (mm) | estimate (mm) | change (mm) | std (mm) |"
        + (" error vs truth (mm) |" if "truth" in res else ""),
        "| --- | ---: | ---: | ---: | ---: |" + (" ---: |" if "truth" in res else ""),
    ]
    for p in res["parameters"]:
        mark = "*" if p["in_unidentified"] else ""
        row = f"| {p['name']}{mark} | {p['nominal']:.4f} | {p['estimate']:.4f} | {p['change']:+.4f} | {p['std']:.4f} |"
        if "truth" in res:
            row += f" {res['truth']['parameter_error'][p['name']]:+.4f} |"
        lines.append(row)
    return lines


def _md_truth(t: dict) -> list:
    """Against the truth (synthetic data): the parameter error and the target's error over a grid."""
    return [
        "",
        "## Against the truth",
        "",
        f"Parameter error: max {t['max_parameter_error']:.4g} mm, RMS {t['rms_parameter_error']:.4g} mm "
        f"(nominal: max {t['max_nominal_parameter_error']:.4g} mm); of the error, the part in the identified "
        f"subspace is at most {t['max_parameter_error_identified_part']:.4g} mm, the part along the unidentified "
        f"combinations at most {t['max_parameter_error_unidentified_part']:.4g} mm.",
        f"Target position predicted from the true readings on a {'x'.join(map(str, t['grid']))} workspace grid: "
        f"RMS {t['calibrated_grid_rms']:.4g} mm, max {t['calibrated_grid_max']:.4g} mm "
        f"(nominal: RMS {t['nominal_grid_rms']:.4g} mm, max {t['nominal_grid_max']:.4g} mm).",
    ]


def _md_solver(res: dict) -> list:
    """How the least squares ended, and the warnings of the run."""
    s = res["solver"]
    lines = [
        "",
        "## Solver",
        "",
        f"{s['method']}: {s['iterations']} iterations, {'converged' if s['converged'] else 'NOT converged'}; "
        f"cost {s['cost_before']:.4g} -> {s['cost_after']:.4g} mm^2.",
    ]
    if res["warnings"]:
        lines += ["", "## Warnings", ""] + [f"* {w}" for w in res["warnings"]]
    return lines


def text(res: dict) -> str:
    r, idn, cv = res["residuals"], res["identifiability"], res["cross_validation"]
    out = [
        f"calibrate: {res['poses_used']} of {res['poses']} poses used; {idn['identified']} of {idn['parameters']} "
        f"parameter combinations identified (threshold {idn['threshold']:g}, condition number "
        f"{idn['condition_number_identified']:.4g})",
        f"  residual RMS {r['before']['rms']:.4g} -> {r['after']['rms']:.4g} mm, max {r['before']['max']:.4g} -> "
        f"{r['after']['max']:.4g} mm; sigma {r['sigma']:.3g} mm",
        f"  {cv['folds']}-fold prediction RMS {cv['rms']:.4g} mm, max {cv['max']:.4g} mm "
        f"(nominal {cv['nominal_rms']:.4g} mm)",
    ]
    if idn["partial"]:
        out.append(
            f"  PARTIAL (--allow-partial): {idn['identified']} of the {idn['identifiable']} combinations this "
            f"target can identify; {len(idn['unidentified'])} kept at their nominal values:"
        )
    for u in idn["unidentified"]:
        out.append(f"  kept at nominal ({u['relative_singular_value']:.2g}): {u['text']}")
    for o in res["outliers"]:
        out.append(
            f"  outlier: pose {o['pose']} (line {o['line']}), |e| = {_f(o['residual'])} mm = {_f(o['sigmas'], 3)} sigma"
        )
    for w in res["warnings"]:
        out.append(f"  warning: {w}")
    if "truth" in res:
        t = res["truth"]
        out.append(
            f"  against the truth: parameter error max {t['max_parameter_error']:.4g} mm; grid prediction RMS "
            f"{t['calibrated_grid_rms']:.4g} mm (nominal {t['nominal_grid_rms']:.4g} mm)"
        )
    return "\n".join(out)
