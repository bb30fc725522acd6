"""Numerical verification of generated kernels against the symbolic model in high precision.

The reference evaluates the model's own expressions (trig form, before any rewriting, CSE or
printing) with mpmath at 40 significant digits, at the very inputs the kernel received
(already rounded to the kernel's precision).  The error of each output is normwise,

    err = max |kernel - reference| / scale,

and must stay below ``C * u * kappa``: u is the unit roundoff of the precision (2^-53 for
double, 2^-24 for float), kappa is 1 for kernels that evaluate an expression and cond(J^-1)
for those that invert J^-1 (J and the inverse CLDK law), and C = 2^7 bounds the error growth
of a straight-line program of a few hundred operations whose partial sums are of the size of
``scale`` (the classic gamma_n = n u / (1 - n u) bound, with n the depth of the longest
dependency chain, under 60 here, and a factor 2 for the rounding of the input-independent
constants).  ``scale`` is the size of what is summed, not of the result: for e = q_d - q it is
|q|, for v and p_next it includes the terms that form them.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import runtime
from ..autodiff import sx as casadi_sx
from ..backends import casadi as casadi_backend
from ..conventions.status import DEFINED, Status
from ..conventions.tolerances import UNIT_ROUNDOFF
from ..kernels import BY_NAME, Kernel
from ..model import parallel as M
from . import dynamics_reference
from .beside import Beside
from .inputs import kernel_inputs, random_inputs
from .reference import DIGITS, Reference  # noqa: F401  (DIGITS: part of this module's interface)

ERROR_GROWTH = 2.0**7


# --- calling the kernels ----------------------------------------------------------------------


def reference_ik_q(ref: Reference, inputs: dict, cast) -> np.ndarray:
    """q(p) at each point (at p rounded by ``cast``), for q_d = q(p) + offset."""
    n = len(inputs["p"])
    return np.array([[float(c) for c in ref.evaluate("ik_p", {"p": cast(inputs["p"][i])})[0][0]] for i in range(n)])


def point_calls(k: Kernel, inputs: dict, ik_q, cast) -> list[dict]:
    """The arguments of ``k`` at every test point, rounded to the precision by ``cast``."""
    return [
        {key: None if v is None else cast(v) for key, v in kernel_inputs(k, inputs, i, ik_q).items()}
        for i in range(len(ik_q))
    ]


@dataclass
class Expected:
    """What a correct kernel returns for one call: outputs and per-element scales (float64 arrays,
    one per output argument), kappa, the status, and whether the status must match (the point is
    not within rounding distance of a workspace bound)."""

    refs: list
    scales: list
    kappa: float
    status: int
    strict: bool
    decided: bool = True  # the values are decided beyond rounding (tool_ik: the branch, the turns)


PRECISION = {u: p for p, u in UNIT_ROUNDOFF.items()}


def expected(ref: Reference, k: Kernel, args: dict, u: float) -> Expected:
    if BY_NAME[k.name].dynamics:
        refs, scales, kappa = dynamics_reference.expected(dynamics_reference.reference(ref.geo), k.name, args)
        st, strict = dynamics_reference.status(ref.geo, dynamics_reference.state(args), u)
        at = np.cumsum([a.size for a in k.outputs])[:-1]
        return Expected(
            np.split(np.array([float(c) for c in refs]), at),
            np.split(np.array([float(c) for c in scales]), at),
            float(kappa),
            st,
            strict,
        )
    if BY_NAME[k.name].machine:
        o = ref.evaluate_tool(k.name, args, PRECISION[u])
        rv = [np.array([float(c) for c in r], dtype=np.float64) for r in (o.refs or [])]
        sc = [
            np.broadcast_to(np.array([float(s) for s in np.ravel([s_])]), r.shape).astype(np.float64)
            for s_, r in zip(o.scales or [], rv)
        ]
        return Expected(rv, sc, float(o.kappa), o.status, o.strict, o.decided)
    refs, scales, kappa, x = ref.evaluate(k.name, args)
    inside, margin = ref.inside(x)
    rv = [np.array([float(c) for c in r], dtype=np.float64) for r in refs]
    sc = [
        np.broadcast_to(np.array([float(s) for s in np.ravel([s_])]), r.shape).astype(np.float64)
        for s_, r in zip(scales, rv)
    ]
    return Expected(rv, sc, float(kappa), Status.OK if inside else Status.OUTSIDE_WORKSPACE, margin > 1e3 * u)


@dataclass
class KernelResult:
    function: str
    language: str
    precision: str
    points: int
    max_error: float  # in units of the tolerance's u * kappa * scale, i.e. err / (u kappa)
    tolerance: float  # ERROR_GROWTH: the bound on max_error
    status_mismatches: int
    max_relative_error: float = 0.0  # max err itself (normwise, relative to scale)
    undecided: int = 0  # points within rounding of a choice (tool_ik): not judged

    @property
    def passed(self) -> bool:
        return self.max_error <= self.tolerance and self.status_mismatches == 0

    def as_json(self):
        return {
            "function": self.function,
            "language": self.language,
            "precision": self.precision,
            "points": self.points,
            "max_error_ulps": self.max_error,
            "tolerance_ulps": self.tolerance,
            "status_mismatches": self.status_mismatches,
            "max_relative_error": self.max_relative_error,
            "undecided": self.undecided,
            "status": "pass" if self.passed else "fail",
        }


def verify(
    out_dir: Path,
    deriv: M.Derivation,
    kernels: list[Kernel],
    n: int = 1000,
    seed: int = 20261213,
    languages=("c", "python"),
    precisions=("double", "float"),
) -> list[KernelResult]:
    return list(results(out_dir, deriv, kernels, n, seed, languages, precisions))


def results(
    out_dir: Path,
    deriv: M.Derivation,
    kernels: list[Kernel],
    n: int = 1000,
    seed: int = 20261213,
    languages=("c", "python"),
    precisions=("double", "float"),
):
    """Each kernel of ``out_dir`` against the model at ``n`` random points, one
    :class:`KernelResult` per kernel, language and precision, yielded as soon as it is known."""
    geo = deriv.geometry
    kernels = [k for k in kernels if not BY_NAME[k.name].dynamics]  # derive.verification.dynamics
    ref = Reference(deriv.numeric, geo)
    inputs = random_inputs(geo, n, seed)
    # the precisions hold to the reference independently: float's half runs beside double's
    groups = [p for p in ("double", "float") if p in precisions or (p == "double" and set(languages) - {"c"})]
    later = [
        Beside(lambda prec=prec: list(_precision_results(Path(out_dir), geo, ref, kernels, inputs, languages, prec)))
        for prec in groups[1:]
    ]
    if groups:
        yield from _precision_results(Path(out_dir), geo, ref, kernels, inputs, languages, groups[0])
    for job in later:
        yield from job.result()


def _precision_results(out_dir: Path, geo, ref: Reference, kernels: list[Kernel], inputs: dict, languages, prec: str):
    """The results of every runner of precision ``prec``: the reference is evaluated once for them
    all (they call with the same inputs)."""
    cast = np.float32 if prec == "float" else np.float64
    u = UNIT_ROUNDOFF[prec]
    with tempfile.TemporaryDirectory(prefix="derive-verify-") as tmp:
        ik_q = reference_ik_q(ref, inputs, cast)
        memo: dict = {}
        for lang, _, runner in _runners(out_dir, geo, kernels, languages, (prec,), Path(tmp)):
            for k in kernels:
                if lang == "casadi" and k.name not in runner:
                    continue
                calls = point_calls(k, inputs, ik_q, cast)
                if k.name not in memo:
                    memo[k.name] = [expected(ref, k, args, u) for args in calls]
                worst, worst_rel, mismatches, undecided = _errors(k, memo[k.name], _run(lang, runner, k, calls), u)
                yield KernelResult(k.name, lang, prec, len(ik_q), worst, ERROR_GROWTH, mismatches, worst_rel, undecided)


def _runners(out_dir: Path, geo, kernels: list[Kernel], languages, precisions, tmp: Path) -> list:
    """(language, precision, runner) for each backend asked for: the C built in ``tmp`` at each
    precision, the Python module, the saved CasADi functions."""
    name = geo.name
    runners = []
    if "c" in languages:
        for prec in precisions:
            lib = runtime.compile_library(out_dir / "c" / f"{name}.c", prec, tmp)
            runners.append(("c", prec, runtime.CLibrary(lib, name, kernels, prec)))
    if "python" in languages and "double" in precisions:
        runners.append(("python", "double", runtime.load_python(out_dir, name)))
    if "casadi" in languages and "double" in precisions:  # the saved CasADi functions: no status, only some kernels
        runners.append(("casadi", "double", casadi_backend.load_saved(out_dir, name, geo)))
    return runners


def _errors(k: Kernel, wanted: list, got_all: list, u: float) -> tuple[float, float, int, int]:
    """(worst error in units of u kappa, worst scaled error, status mismatches, undecided points) of
    one kernel's results ``got_all`` against what a correct kernel returns (``wanted``, one
    :class:`Expected` per call); a point whose status says its outputs are not written is compared
    for its status only."""
    worst, worst_rel, mismatches, undecided = 0.0, 0.0, 0, 0
    written = DEFINED + k.written_on
    for want, (status, got) in zip(wanted, got_all):
        if got is None:  # CasADi without an optional argument: not exported
            continue
        if status is not None and want.strict and status != want.status:
            mismatches += 1
        if status is not None and status not in written:
            continue
        if not want.decided:
            undecided += 1
            continue
        for g, rv, sc in zip(got, want.refs, want.scales):
            err = np.max(np.abs(g - rv) / sc)
            worst = max(worst, float(err) / (u * want.kappa))
            worst_rel = max(worst_rel, float(err))
    return worst, worst_rel, mismatches, undecided


def _run(lang, runner, k: Kernel, calls):
    if lang == "c":
        return [runner.call(k.name, args) for args in calls]
    if lang == "casadi":
        return [
            (None, None) if any(v is None for v in args.values()) else (None, casadi_sx.call_flat(runner[k.name], args))
            for args in calls
        ]
    # vectorised, one call per pattern of optional arguments left out (None)
    fn = getattr(runner, k.name)
    out = [None] * len(calls)
    groups = {}
    for i, c in enumerate(calls):
        groups.setdefault(tuple(c[a.name] is None for a in k.inputs), []).append(i)
    for absent, idx in groups.items():
        args = [
            None if gone else np.array([calls[i][a.name] for i in idx], dtype=np.float64).reshape((len(idx),) + a.shape)
            for a, gone in zip(k.inputs, absent)
        ]
        res = fn(*args, return_status=True)
        *outs, status = res if isinstance(res, tuple) else (res,)
        for j, i in enumerate(idx):
            out[i] = (int(status[j]), [np.ravel(o[j]) for o in outs])
    return out


def report_line(r) -> str:
    return (
        f"{r.function:22s} {r.language:6s} {r.precision:6s} n={r.points:<6d} "
        f"max err {r.max_error:8.2f} u*kappa (limit {r.tolerance:.0f})"
        f"{'' if r.status_mismatches == 0 else f'  status mismatches {r.status_mismatches}'}"
        f"{'' if not r.undecided else f'  ({r.undecided} within rounding of a choice)'}"
        f"  {'ok' if r.passed else 'FAIL'}"
    )


def main_report(results) -> str:
    return "\n".join(report_line(r) for r in results)
