"""The box paths (derive.envelope.box_proof): inside the workspace box a kernel whose checks of p are proven
makes none of them, outside it takes its full path.  Both paths give the contract's statuses and
outputs: points just inside and just outside every face and corner of the box, NaN and +-inf in
every input, in C (double and float; the full path forced by -DTRICEPT_FULL_CHECKS) and Python;
and the proof refutes a check that fails in the box and covers every p the box test lets in."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from derive import runtime, verification
from derive.conventions.status import Status
from derive.envelope import box_proof
from derive.kernels import Arg, Kernel
from derive.kernels.builder import Builder
from derive.kernels.ir import Cond, symbols_of
from derive.lowering import lower
from tests.conftest import GENERATED, ROOT, SKEWED, TOOL_GEOMETRIES

SENTINEL = 12345.0
BAD = (float("nan"), float("inf"), -float("inf"))
WRITTEN = (Status.OK, Status.OUTSIDE_WORKSPACE)
EPS = {"double": 2.0**-53, "float": 2.0**-24}
# just inside / just outside a face: 1e-4 of the box's extent along that coordinate, far above
# float's rounding of p (6e-8 relative) and of the box test (a few 1e-7), so each point is on its
# side of the face in both precisions
OFFSET = 1e-4


@pytest.fixture(scope="module")
def both_paths(hp1_generated, c_build):
    """The committed generated C in double and float, with its box paths and with -DTRICEPT_FULL_CHECKS."""
    out = {}
    for prec in ("double", "float"):
        for path, defines in (("box", ()), ("full", ("-DTRICEPT_FULL_CHECKS",))):
            lib = runtime.compile_library(
                GENERATED / "c" / "tricept.c", prec, c_build, lib_name=f"libbox_{path}_{prec}.so", defines=defines
            )
            out[prec, path] = runtime.CLibrary(lib, "tricept", hp1_generated.kernels, prec)
    return out


def face_points(geo):
    """(x, inside) just inside and just outside each face of the box, and at two opposite corners."""
    lo = np.array([geo.r_range[0], geo.alpha_range[0], geo.beta_range[0]])
    hi = np.array([geo.r_range[1], geo.alpha_range[1], geo.beta_range[1]])
    mid, step = (lo + hi) / 2, OFFSET * (hi - lo)
    points = []
    for d in range(3):
        for edge, inward in ((lo, 1.0), (hi, -1.0)):
            for inside in (True, False):
                x = mid.copy()
                x[d] = edge[d] + (inward if inside else -inward) * step[d]
                points.append((x, inside))
    for inside in (True, False):
        sign = 1.0 if inside else -1.0
        points.append((lo + sign * step, inside))
        points.append((hi - sign * step, inside))
    return points


def p_kernels(generated):
    return [k for k in generated.kernels if any(a.name == "p" for a in k.inputs)]


def args_at(k, p, inputs, ik_q):
    good = verification.kernel_inputs(k, inputs, 0, ik_q)
    good["p"] = np.array(p, dtype=np.float64)
    return good


def test_the_manifest_and_the_c_name_the_same_box_paths(hp1_generated):
    manifest = json.loads((GENERATED / "manifest.json").read_text())
    boxed = {n for n, row in manifest["paths"].items() if row["path"] == "box"}
    text = (GENERATED / "c" / "tricept.c").read_text()
    in_c = {k.name for k in hp1_generated.kernels if f"return tricept_{k.name}_checked(" in text}
    assert boxed == in_c
    # the fast kernels of the paper's servo loop and its inverse kinematics take the box path
    assert {"ik_p", "jinv", "cldk_step_transpose"} <= boxed
    for name, row in manifest["paths"].items():
        assert row["proof"] in ("proven", "undecided", "refuted", "not applicable"), name
        assert (row["path"] == "box") == (row["proof"] == "proven"), name


@pytest.mark.parametrize("precision", ("double", "float"))
def test_both_paths_agree_just_inside_and_just_outside_the_box(precision, both_paths, hp1, hp1_generated, py_kernels):
    box, full = both_paths[precision, "box"], both_paths[precision, "full"]
    inputs = verification.random_inputs(hp1, 1, seed=5, spill=0.0)
    ik_q = py_kernels.ik_p(inputs["p"])
    eps = EPS[precision]
    for x, inside in face_points(hp1):
        p = py_kernels.p_of_x(x)
        for k in p_kernels(hp1_generated):
            args = args_at(k, p, inputs, ik_q)
            where = f"{k.name} at x = {x.tolist()} ({'inside' if inside else 'outside'}) in {precision}"
            s_box, o_box = box.call(k.name, args)
            s_full, o_full = full.call(k.name, args)
            assert s_box == s_full, where
            assert s_box == (Status.OK if inside else Status.OUTSIDE_WORKSPACE), where
            for a, ob, of in zip(k.outputs, o_box, o_full):
                assert np.all(ob != SENTINEL) and np.all(np.isfinite(ob)), f"{where}: {a.name} not written"
                # the same expressions in the same order: equal but for a compiler contracting a*b + c
                # differently in the two functions, a few roundings of the largest entry
                scale = np.max(np.abs(of))
                assert np.allclose(ob, of, rtol=16 * eps, atol=16 * eps * scale), f"{where}: {a.name}"
            py_status = getattr(py_kernels, k.name)(**_py_args(k, args), return_status=True)[-1]
            assert int(py_status) == s_box, f"{where}: Python's status"


@pytest.mark.parametrize("precision", ("double", "float"))
def test_both_paths_refuse_nan_and_infinities_in_every_input(precision, both_paths, hp1, hp1_generated, py_kernels):
    inputs = verification.random_inputs(hp1, 1, seed=6, spill=0.0)
    ik_q = py_kernels.ik_p(inputs["p"])
    points = face_points(hp1)
    for x, inside in (points[0], points[1]):  # just inside and just outside the r_min face
        p = py_kernels.p_of_x(x)
        for k in p_kernels(hp1_generated):
            good = args_at(k, p, inputs, ik_q)
            for a in k.inputs:
                for j in range(a.size):
                    for bad in BAD:
                        args = {n: np.array(v, dtype=np.float64, copy=True) for n, v in good.items()}
                        flat = args[a.name].reshape(-1)
                        flat[j] = bad
                        args[a.name] = flat.reshape(np.shape(good[a.name]))
                        where = f"{k.name}({a.name}[{j}] = {bad}), p {'inside' if inside else 'outside'}"
                        for path in ("box", "full"):
                            status, outs = both_paths[precision, path].call(k.name, args, sentinel=SENTINEL)
                            assert status == Status.INVALID_INPUT, f"{where}, {path} path in {precision}"
                            assert all(np.all(o == SENTINEL) for o in outs), f"{where}: outputs written"
                        py_status = getattr(py_kernels, k.name)(**_py_args(k, args), return_status=True)[-1]
                        assert int(py_status) == Status.INVALID_INPUT, f"{where}: Python"


def _py_args(k, args):
    out = {}
    for a in k.inputs:
        v = np.asarray(args[a.name], dtype=np.float64)
        out[a.name] = v.reshape(3, 3) if a.shape == (3, 3) else v
    return out


@pytest.mark.parametrize("precision", ("double", "float"))
def test_every_p_the_box_test_lets_in_lies_in_the_proof_domain(precision, both_paths, hp1):
    """Points within a few roundings of every face, kept where the C box test (ik_p's status OK)
    lets them in: their (r, tan alpha, tan beta) lie inside the proof's widened domain."""
    lib = both_paths[precision, "box"]
    rng = np.random.default_rng(3)
    lo = np.array([hp1.r_range[0], hp1.alpha_range[0], hp1.beta_range[0]])
    hi = np.array([hp1.r_range[1], hp1.alpha_range[1], hp1.beta_range[1]])
    dom = box_proof.domain(hp1)
    kept = 0
    for _ in range(400):
        x = rng.uniform(lo, hi)
        d = rng.integers(3)
        x[d] = (lo if rng.random() < 0.5 else hi)[d] * (1 + rng.uniform(-1e-6, 1e-6)) + rng.uniform(-1e-7, 1e-7)
        p = np.array(
            [x[0] * math.sin(x[1]) * math.cos(x[2]), x[0] * math.sin(x[2]), x[0] * math.cos(x[1]) * math.cos(x[2])]
        )
        p = p.astype(np.float32 if precision == "float" else np.float64).astype(np.float64)  # what the kernel reads
        status, _ = lib.call("ik_p", {"p": p})
        if status != Status.OK:
            continue
        kept += 1
        rho = math.hypot(p[0], p[2])
        ruv = np.array([math.sqrt(p @ p), p[0] / p[2], p[1] / rho])
        assert np.all(ruv >= dom[:, 0]) and np.all(ruv <= dom[:, 1]), f"{p} passes the box test outside the domain"
    assert kept > 100  # the sample reaches both sides of the faces


def _kernel_with(hp1_generated, cond_of):
    """ik_p's prelude (the box test) and one more check of p, ``cond_of(p, rho2, r2)``."""
    b = Builder(hp1_generated.derivation)
    ps = symbols_of("p")
    k = Kernel("probe", "a check to prove", "", [Arg("p", ps, "p")])
    b.from_p(k, ps)
    syms = {st.sym.name: st.sym for st in k.body if hasattr(st, "sym")}
    k.require([cond_of(ps, syms["rho2"], syms["r2"])], Status.SINGULAR, "the probe")
    k.output("q", [syms["r"], syms["rho"], ps[0]], "r, rho, x")
    return lower(k)


@pytest.mark.parametrize(
    "cond_of, verdict",
    [
        # r^2 > 1e6 fails for r in [930, 1000]: inside the box
        (lambda p, rho2, r2: Cond(r2, ">", sp.Float(1e6)), "refuted"),
        # x > 0 fails for alpha < 0
        (lambda p, rho2, r2: Cond(p[0], ">"), "refuted"),
        # r^2 > 930^2 (1 - 1e-5) holds on the widened box: r >= 930 (1 - 1e-6)
        (lambda p, rho2, r2: Cond(r2, ">", sp.Float(930.0**2 * (1 - 1e-5))), "proven"),
        # ... and r^2 > 930^2 does not (the box test lets in r a rounding below 930)
        (lambda p, rho2, r2: Cond(r2, ">", sp.Float(930.0**2)), "refuted"),
    ],
)
def test_the_proof_refutes_a_check_that_fails_in_the_box(hp1, hp1_generated, cond_of, verdict):
    result = box_proof.prove(hp1, _kernel_with(hp1_generated, cond_of))
    assert result.verdict == verdict, result.reason


def test_the_proof_is_deterministic(hp1, hp1_generated):
    low = next(lw for lw in hp1_generated.lowered if lw.kernel.name == "ik_p")
    one, two = box_proof.prove(hp1, low), box_proof.prove(hp1, low)
    assert (one.verdict, one.boxes, one.lower_bounds) == (two.verdict, two.boxes, two.lower_bounds)


def _docs_verdicts(geometry: Path) -> dict[str, str]:
    """The docs' row of tools/box_paths.py for this geometry file: kernel -> verdict."""
    from tools.box_paths import BEGIN, END, PAGE, ROOT

    table = PAGE.read_text().split(BEGIN, 1)[1].split(END, 1)[0]
    line = next(ln for ln in table.splitlines() if ln.startswith(f"| `{geometry.relative_to(ROOT)}` |"))
    _, box, other = line.strip("| ").split(" | ")
    out = {n.strip("`"): "proven" for n in box.split(", ") if n != "-"}
    for part in other.split("), ") if other != "-" else []:
        name, rest = part.split(" (", 1)
        out[name.strip("`")] = rest.split(",")[0]
    return out


def _manifest_verdicts(folder: Path) -> dict[str, str]:
    paths = json.loads((folder / "manifest.json").read_text())["paths"]
    return {n: row["proof"] for n, row in paths.items() if row["proof"] != "not applicable"}


def test_the_docs_list_each_geometrys_proof_as_its_manifest_does(skewed_out, tool_built):
    """tools/box_paths.py's table against the manifests of the geometries the suite generates
    anyway (the default, the skewed one and the four tool geometries); the table's other rows
    come from the same proof (python tools/box_paths.py --write)."""
    assert _docs_verdicts(ROOT / "derive" / "geometries" / "tricept_hp1.toml") == _manifest_verdicts(GENERATED)
    assert _docs_verdicts(SKEWED) == _manifest_verdicts(skewed_out)
    for key, path in TOOL_GEOMETRIES.items():
        assert _docs_verdicts(path) == _manifest_verdicts(tool_built[key].folder), key
