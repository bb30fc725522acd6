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

import ctypes
import importlib.util
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mpmath
import numpy as np
import sympy as sp

from . import model as M
from .kernels import STATUSES, Kernel

ERROR_GROWTH = 2.0**7
UNIT_ROUNDOFF = {"double": 2.0**-53, "float": 2.0**-24}
STRICT_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion",
                "-Wshadow", "-Werror"]
DIGITS = 40


# --- inputs ---------------------------------------------------------------------------------

def random_inputs(geo, n: int, seed: int = 20261213, spill: float = 0.05) -> dict:
    """Random poses over the workspace box widened by ``spill`` on each side (so that
    OUTSIDE_WORKSPACE is exercised), with matching CLDK and statics inputs."""
    rng = np.random.default_rng(seed)

    def span(lo, hi):
        w = (hi - lo) * spill
        return rng.uniform(lo - w, hi + w, n)

    r = span(*geo.r_range)
    al = np.clip(span(*geo.alpha_range), -1.5, 1.5)
    be = np.clip(span(*geo.beta_range), -1.5, 1.5)
    x = np.stack([r, al, be], axis=-1)
    p = np.stack([r * np.sin(al) * np.cos(be), r * np.sin(be), r * np.cos(al) * np.cos(be)], axis=-1)
    A = rng.normal(size=(n, 3, 3)) * 0.2
    K = 500.0 * (np.eye(3) + A @ np.swapaxes(A, 1, 2))      # symmetric positive definite, 1/s
    return {
        "x": x, "p": p,
        "tau": rng.uniform(-1000.0, 1000.0, (n, 3)),          # N
        "qd_offset": rng.uniform(-20.0, 20.0, (n, 3)),        # mm, added to q(p)
        "qd_dot": rng.uniform(-200.0, 200.0, (n, 3)),         # mm/s
        "K": K, "dt": np.full(n, 1e-3),
        # directions of random length 1e-3 .. 1e3 (the ratios normalise u themselves)
        "u": rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3, 3, (n, 1)),
    }


# --- the reference --------------------------------------------------------------------------

class Reference:
    """The model evaluated with mpmath."""

    def __init__(self, model: M.Model, geo):
        self.geo = geo
        lam = lambda m: sp.lambdify(M.X, m, modules="mpmath", cse=True)  # noqa: E731
        self._cache = {}
        self._p, self._R, self._q = lam(model.p), lam(model.R), lam(model.q)
        self._JA, self._TA, self._Ji = lam(model.jinv_analytic), lam(model.ta), lam(model.jinv)

    def x_of_p(self, p):
        X, Y, Z = (mpmath.mpf(float(c)) for c in p)
        return [mpmath.sqrt(X * X + Y * Y + Z * Z), mpmath.atan2(X, Z), mpmath.atan2(Y, mpmath.sqrt(X * X + Z * Z))]

    def inside(self, x) -> tuple[bool, float]:
        """In the workspace box, and the relative margin to the nearest bound."""
        g = self.geo
        margins = []
        for v, (lo, hi), s in ((x[0], g.r_range, g.r_range[1]), (x[1], g.alpha_range, 1.0), (x[2], g.beta_range, 1.0)):
            margins.append(min(float(v - lo), float(hi - v)) / s)
        return min(margins) >= 0, min(abs(m) for m in margins)

    def base(self, key):
        """p, R, q, J_A^-1, T_A, J^-1 and x at one input, cached: ('x' | 'p', floats)."""
        if key not in self._cache:
            with mpmath.workdps(DIGITS):
                kind, vals = key
                x = [mpmath.mpf(v) for v in vals] if kind == "x" else self.x_of_p(vals)
                Ji = self._Ji(*x)
                self._cache[key] = {
                    "x": x, "p": list(self._p(*x)), "R": _flat(self._R(*x)), "q": _flat(self._q(*x)),
                    "JA": _flat(self._JA(*x)), "TA": _flat(self._TA(*x)), "Ji": Ji, "J": Ji ** -1,
                }
        return self._cache[key]

    def evaluate(self, fn: str, inp: dict):
        """Reference outputs (flat lists), their scales, kappa and x for one call."""
        with mpmath.workdps(DIGITS):
            return self._evaluate(fn, inp)

    def _evaluate(self, fn, inp):
        key = ("x", tuple(float(v) for v in inp["x"])) if "x" in inp else ("p", tuple(float(v) for v in inp["p"]))
        B = self.base(key)
        x, q, Ji, J = B["x"], B["q"], B["Ji"], B["J"]
        simple = {"p_of_x": "p", "rotation": "R", "ik_x": "q", "ik_p": "q", "jinv_analytic": "JA", "ta": "TA"}
        if fn in simple:
            out = B[simple[fn]]
            return [out], [_norm(out)], 1.0, x
        if fn == "x_of_p":
            return [x], [[x[0], 1, 1]], 1.0, x
        kappa = float(mpmath.mnorm(Ji, "inf") * mpmath.mnorm(J, "inf"))
        if fn == "jinv":
            return [_flat(Ji)], [_norm(_flat(Ji))], 1.0, x
        if fn == "jacobian":
            return [_flat(J)], [_norm(_flat(J))], kappa, x
        mp = lambda name: mpmath.matrix([mpmath.mpf(float(c)) for c in np.ravel(inp[name])])  # noqa: E731
        if fn == "ratios":
            # nu = |u| / |J^-1 u|: the product's rounding, relative to |J^-1| |u|, gives
            # |d nu| <= u nu^2 |J^-1|; phi = |u| / |J^T u| likewise with |J|, and J carries kappa.
            u = mp("u")
            nu = mpmath.norm(u) / mpmath.norm(Ji * u)
            phi = mpmath.norm(u) / mpmath.norm(J.T * u)
            return ([[nu], [phi]], [nu**2 * mpmath.mnorm(Ji, "inf"), phi**2 * mpmath.mnorm(J, "inf")], kappa, x)
        if fn == "manipulability":
            # w = 1/|det J^-1|: det's rounding is relative to the product of the row norms (Hadamard);
            # inv_cond in (0, 1] absolutely: Jacobi's eigenvalues of the Gram matrix are accurate to
            # u lmax, so 1/cond = sqrt(lmin/lmax) to u cond / 2 (cond = kappa within a factor 3).
            det = mpmath.det(Ji)
            w = 1 / abs(det)
            rows = mpmath.mpf(1)
            for i in range(3):
                rows *= sum(abs(Ji[i, j]) for j in range(3))
            if "inv_cond" not in B:
                B["inv_cond"] = inverse_condition(Ji)
            inv_cond = B["inv_cond"]
            return [[w], [inv_cond]], [w**2 * rows, 1], kappa, x
        if fn == "statics":
            tau = mp("tau")
            return [list(Ji.T * tau)], [mpmath.mnorm(Ji, "inf") * _norm(list(tau))], 1.0, x
        qd, qdd, p = mp("qd"), mp("qd_dot"), mp("p")
        Kf = mp("K")
        K = mpmath.matrix([[Kf[3 * i + j] for j in range(3)] for i in range(3)])
        dt = mpmath.mpf(float(inp["dt"]))
        e = qd - mpmath.matrix(q)
        sK = mpmath.mnorm(K, "inf")
        if fn == "cldk_step_inverse":
            v = J * (qdd + K * e)
            sv = mpmath.mnorm(J, "inf") * (_norm(list(qdd)) + sK * _norm(q))
            kap = kappa
        else:
            v = Ji.T * (K * e)
            sv = mpmath.mnorm(Ji, "inf") * sK * _norm(q)
            kap = 1.0
        pn = p + dt * v
        return [list(pn), list(v), list(e)], [_norm(list(p)) + dt * sv, sv, _norm(q)], kap, x


def inverse_condition(m) -> mpmath.mpf:
    """sigma_min / sigma_max of a real 3x3 in mpmath, from the eigenvalues of its Gram matrix in
    closed form (trigonometric solution of the characteristic cubic).  At the working 40 digits the
    only loss is at a repeated eigenvalue, where acos near +-1 costs half the digits: still 1e-20,
    far below the double rounding the kernels are held to.  Four times faster than mpmath.svd_r,
    against which tests/test_manipulability.py checks it."""
    g = m * m.T
    mean = (g[0, 0] + g[1, 1] + g[2, 2]) / 3
    b = g - mean * mpmath.eye(3)
    p = mpmath.sqrt(sum(b[i, j] ** 2 for i in range(3) for j in range(3)) / 6)
    if p == 0:
        return mpmath.mpf(1)
    c = max(-1, min(1, mpmath.det(b) / (2 * p**3)))
    angle = mpmath.acos(c) / 3
    lmax = mean + 2 * p * mpmath.cos(angle)
    lmin = mean + 2 * p * mpmath.cos(angle + 2 * mpmath.pi / 3)
    return mpmath.sqrt(lmin / lmax)


def _flat(m):
    return [m[i, j] for i in range(m.rows) for j in range(m.cols)]


def _norm(v):
    return max(abs(c) for c in v)


# --- calling the kernels ----------------------------------------------------------------------

def kernel_inputs(k: Kernel, inputs: dict, i: int, ik_q) -> dict:
    """The arguments of kernel ``k`` for test point ``i``."""
    out = {}
    for a in k.inputs:
        if a.name == "qd":
            out["qd"] = ik_q[i] + inputs["qd_offset"][i]
        elif a.name == "K":
            out["K"] = inputs["K"][i].reshape(9)
        elif a.name == "dt":
            out["dt"] = inputs["dt"][i]
        else:
            out[a.name] = inputs[a.name][i]
    return out


def build_c(c_file: Path, precision: str, out_dir: Path, extra_sources=(), lib_name: str | None = None) -> Path:
    """Compile the generated C into a shared library, with the strict warning set.

    ``extra_sources`` (e.g. a driver loop) are compiled into the same library, with the
    generated folder on the include path."""
    name = c_file.stem
    lib = out_dir / (lib_name or f"lib{name}_{precision}.so")
    flags = STRICT_FLAGS + ["-O2", "-fPIC", "-shared", f"-I{c_file.parent}"]
    if precision == "float":
        flags.append(f"-D{name.upper()}_USE_FLOAT")
    cmd = ["gcc", *flags, "-o", str(lib), str(c_file), *map(str, extra_sources), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"gcc failed on {c_file}:\n{res.stderr}")
    return lib


class CKernels:
    """ctypes calls into a compiled kernel library."""

    def __init__(self, lib_path: Path, name: str, kernels: list[Kernel], precision: str):
        self.lib = ctypes.CDLL(str(lib_path))
        self.real = ctypes.c_float if precision == "float" else ctypes.c_double
        self.np_real = np.float32 if precision == "float" else np.float64
        self.name = name
        self.kernels = {k.name: k for k in kernels}
        for k in kernels:
            f = getattr(self.lib, f"{name}_{k.name}")
            f.restype = ctypes.c_int
            f.argtypes = [self.real if not a.shape else ctypes.POINTER(self.real) for a in k.inputs] + \
                         [ctypes.POINTER(self.real)] * len(k.outputs)

    def call(self, fn: str, args: dict, sentinel: float = 12345.0):
        """Returns (status, outputs as float64 arrays); outputs start filled with ``sentinel``."""
        k = self.kernels[fn]
        cargs = []
        for a in k.inputs:
            if a.shape:
                arr = (self.real * a.size)(*[self.real(v) for v in np.ravel(args[a.name]).astype(self.np_real)])
                cargs.append(arr)
            else:
                cargs.append(self.real(float(self.np_real(args[a.name]))))
        outs = [(self.real * a.size)(*([sentinel] * a.size)) for a in k.outputs]
        status = getattr(self.lib, f"{self.name}_{fn}")(*cargs, *outs)
        return status, [np.array(o[:], dtype=np.float64) for o in outs]


def import_python(py_file: Path):
    spec = importlib.util.spec_from_file_location(f"_generated_{py_file.stem}", py_file)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def reference_ik_q(ref: Reference, inputs: dict, cast) -> np.ndarray:
    """q(p) at each point (at p rounded by ``cast``), for q_d = q(p) + offset."""
    n = len(inputs["p"])
    return np.array([[float(c) for c in ref.evaluate("ik_p", {"p": cast(inputs["p"][i])})[0][0]] for i in range(n)])


def point_calls(k: Kernel, inputs: dict, ik_q, cast) -> list[dict]:
    """The arguments of ``k`` at every test point, rounded to the precision by ``cast``."""
    return [{key: cast(v) for key, v in kernel_inputs(k, inputs, i, ik_q).items()} for i in range(len(ik_q))]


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


def expected(ref: Reference, k: Kernel, args: dict, u: float) -> Expected:
    refs, scales, kappa, x = ref.evaluate(k.name, args)
    inside, margin = ref.inside(x)
    rv = [np.array([float(c) for c in r], dtype=np.float64) for r in refs]
    sc = [np.broadcast_to(np.array([float(s) for s in np.ravel([s_])]), r.shape).astype(np.float64)
          for s_, r in zip(scales, rv)]
    return Expected(rv, sc, float(kappa), STATUSES.index("OK" if inside else "OUTSIDE_WORKSPACE"), margin > 1e3 * u)


@dataclass
class KernelResult:
    function: str
    language: str
    precision: str
    points: int
    max_error: float          # in units of the tolerance's u * kappa * scale, i.e. err / (u kappa)
    tolerance: float          # ERROR_GROWTH: the bound on max_error
    status_mismatches: int
    max_relative_error: float = 0.0   # max err itself (normwise, relative to scale)

    @property
    def passed(self) -> bool:
        return self.max_error <= self.tolerance and self.status_mismatches == 0

    def as_json(self):
        return {"function": self.function, "language": self.language, "precision": self.precision,
                "points": self.points, "max_error_ulps": self.max_error, "tolerance_ulps": self.tolerance,
                "status_mismatches": self.status_mismatches, "max_relative_error": self.max_relative_error,
                "status": "pass" if self.passed else "fail"}


def verify(out_dir: Path, deriv: M.Derivation, kernels: list[Kernel], n: int = 1000, seed: int = 20261213,
           languages=("c", "python"), precisions=("double", "float")) -> list[KernelResult]:
    geo = deriv.geometry
    ref = Reference(deriv.numeric, geo)
    inputs = random_inputs(geo, n, seed)
    name = geo.name
    results = []
    runners = []
    with tempfile.TemporaryDirectory(prefix="derive-verify-") as tmp:
        if "c" in languages:
            for prec in precisions:
                lib = build_c(Path(out_dir) / "c" / f"{name}.c", prec, Path(tmp))
                runners.append(("c", prec, CKernels(lib, name, kernels, prec)))
        if "python" in languages:
            runners.append(("python", "double", import_python(Path(out_dir) / "python" / f"{name}.py")))
        if "casadi" in languages:     # the saved CasADi functions: no status, only some kernels
            from .casadi_export import load_saved
            runners.append(("casadi", "double", load_saved(out_dir, name)))
        for lang, prec, runner in runners:
            u = UNIT_ROUNDOFF[prec]
            cast = np.float32 if prec == "float" else np.float64
            ik_q = reference_ik_q(ref, inputs, cast)
            for k in kernels:
                if lang == "casadi" and k.name not in runner:
                    continue
                worst, worst_rel, mismatches = 0.0, 0.0, 0
                calls = point_calls(k, inputs, ik_q, cast)
                got_all = _run(lang, runner, k, calls)
                for i, args in enumerate(calls):
                    status, got = got_all[i]
                    want = expected(ref, k, args, u)
                    if status is not None and want.strict and status != want.status:
                        mismatches += 1
                    if status is not None and status not in (0, 1):
                        continue
                    for g, rv, sc in zip(got, want.refs, want.scales):
                        err = np.max(np.abs(g - rv) / sc)
                        worst = max(worst, float(err) / (u * want.kappa))
                        worst_rel = max(worst_rel, float(err))
                results.append(KernelResult(k.name, lang, prec, n, worst, ERROR_GROWTH, mismatches, worst_rel))
    return results


def _run(lang, runner, k: Kernel, calls):
    if lang == "c":
        return [runner.call(k.name, args) for args in calls]
    if lang == "casadi":
        from .casadi_export import call_flat
        return [(None, call_flat(runner[k.name], args)) for args in calls]
    fn = getattr(runner, k.name)
    stacked = {}
    for a in k.inputs:
        vals = np.array([c[a.name] for c in calls], dtype=np.float64)
        stacked[a.name] = vals.reshape(len(calls), 3, 3) if a.name == "K" else vals
    res = fn(*[stacked[a.name] for a in k.inputs], return_status=True)
    *outs, status = res if isinstance(res, tuple) else (res,)
    return [(int(status[i]), [np.ravel(o[i]) for o in outs]) for i in range(len(calls))]


def main_report(results) -> str:  # pragma: no cover - used by the CLI
    lines = []
    for r in results:
        lines.append(f"{r.function:22s} {r.language:6s} {r.precision:6s} n={r.points:<6d} "
                     f"max err {r.max_error:8.2f} u*kappa (limit {r.tolerance:.0f})"
                     f"{'' if r.status_mismatches == 0 else f'  status mismatches {r.status_mismatches}'}"
                     f"  {'ok' if r.passed else 'FAIL'}")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use: python -m derive check")
