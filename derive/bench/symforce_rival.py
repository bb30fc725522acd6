"""SymForce's C++ code generation of the trig-free model, run in a process of its own.

    python -m derive.bench.symforce_rival SPEC.json OUT_DIR

SymForce is imported only here, in a child process of the benchmark (or of the tests), so that it
never shares an interpreter with the generation of the project's own files.  SPEC.json names the
geometry and, for each function, its inputs and outputs (name, size, shape) as our kernels have
them.  For each function and variant this writes SymForce's header (``sym::<Name><Scalar>``,
header-only, templated on the scalar) and one C++ unit, ``symforce_kernels.cc``, of ``extern "C"``
wrappers with our argument order (``int symforce_<variant>_<function>(const double p[3], ...,
double out[...])``): the wrappers copy the arrays into the ``Eigen::Matrix`` arguments SymForce's
functions take and the results back, which is part of the cost of the call, as CasADi's calling
convention is part of its.  It prints a JSON summary (variants, generation seconds) on stdout.

What a SymForce user writes: p, q_d, qd_dot as ``sf.V3``, K as ``sf.Matrix33``, dt as a scalar;
rho = sqrt(x^2 + z^2), r = ``p.norm()``; R(p) (from the derivation, see
:mod:`derive.bench.formulations`); q_i = ``(p + R b_i - a_i).norm()``; J^-1 = ``q.jacobian(p)``;
J by ``Jinv.inv()`` (variant ``symforce[_sc]_inv``) or by the explicit adjugate times one
reciprocal of the determinant (``symforce[_sc]_adj``); ``_sc``: R from the sine and cosine values
(see :mod:`derive.bench.formulations`); ``_pl`` (where every platform point has z = 0): q by the plane
identity, sqrt(r^2 + |b_i|^2 + |a_i|^2 - 2 a_i . (p + R b_i)), with r^2 the value r is the root of;
outputs as ``sf.V3`` / ``sf.Matrix33``.  Code generation:
``codegen.CppConfig()`` defaults (SymForce's CSE, clang-format, Eigen types), with the default
epsilon 0 allowed (the outputs must equal ours, so no epsilon is added to the norms).

The whole machine (a geometry with a [wrist]): tool_pose as [R(p) p; 0 1] E_1 .. E_n [R0 t0; 0 1]
composed as (rotation, translation) pairs of ``sf.Matrix33``/``sf.V3``, Rot_j by Rodrigues from
``sf.cos``/``sf.sin`` (``symforce_poe[_sc]``) or ``sf.Rot3.from_angle_axis`` (``symforce_rot3``);
tool_jacobian as the rows ``P.jacobian`` and omega_k = vee(``R_tool.diff(x_k)`` R_tool^T) times
blockdiag(J, I), J by ``inv()`` or the adjugate (``symforce_poe[_sc]_inv|_adj``).  tool_ik
(``symforce_ir``): the closed form as our kernel states it, each assignment translated, its
selections written as SymForce writes them (``symforce.logic``'s 0/1 conditions and blends, see
:func:`_to_sf`), atan2 by ``sf.atan2``, the nearest integer by ``sf.floor``.
"""

from __future__ import annotations

import json
import operator
import sys
import time
from functools import reduce
from pathlib import Path

import jinja2

# the dynamics by Lagrange's equations (:func:`dynamics_outputs`): variant -> R(p)'s form
DYNAMICS_VARIANTS = {"symforce_lag": "expanded", "symforce_lag_sc": "sincos"}


def _to_sf(expr, env, sf, selects: bool = False):
    """A SymPy expression as a SymForce (SymEngine) expression.  With ``selects``, also the IR's
    selections as SymForce writes them (``symforce.logic``: a condition is a 0/1 scalar from
    ``sf.sign``/``sf.Max``, ``select(c, a, b)`` the blend c a + (1 - c) b, exact for 0/1 and finite a, b:
    every branch of our kernels is finite by construction), sin, cos, atan2, and the nearest integer
    as ``sf.floor(x + 1/2)``."""
    return _SF(env, sf, selects).walk(expr)


_SELECTION_KINDS = ("And", "Piecewise", "sin", "cos", "atan2", "nearest")


class _SF:
    """One translation into SymForce: each SymPy node kind by its own method, every subexpression
    once (the shape of :class:`derive.autodiff.sx._SX`, the translation into CasADi)."""

    def __init__(self, env: dict, sf, selects: bool):
        from symforce import logic

        self.env, self.sf, self.selects, self.logic, self.memo = env, sf, selects, logic, {}
        self.relations = {">": logic.greater, ">=": logic.greater_equal, "<": logic.less, "<=": logic.less_equal}

    def walk(self, e):
        if e not in self.memo:
            self.memo[e] = self.node(e)
        return self.memo[e]

    def args(self, e) -> list:
        return [self.walk(a) for a in e.args]

    def node(self, e):
        if self.selects and (e is sp_true() or e.is_Relational or type(e).__name__ in _SELECTION_KINDS):
            return self.selection(e)
        if e.is_Symbol:
            return self.env[e]
        if e.is_Number:
            return self.sf.S(float(e)) if not e.is_Integer else self.sf.S(int(e))
        if e.is_Add:
            return reduce(operator.add, self.args(e))
        if e.is_Mul:
            return reduce(operator.mul, self.args(e))
        if e.is_Pow:
            return self.power(e)
        raise ValueError(f"no SymForce translation for {e.func}")

    def power(self, e):
        """Square roots and their reciprocals as ``sf.sqrt``, integer powers as powers; nothing else
        occurs in our kernels, so anything else is refused rather than guessed."""
        base = self.walk(e.base)
        if e.exp == 0.5 or (e.exp.is_Rational and e.exp.p == 1 and e.exp.q == 2):
            return self.sf.sqrt(base)
        if e.exp.is_Rational and e.exp.p == -1 and e.exp.q == 2:
            return 1 / self.sf.sqrt(base)
        if e.exp.is_Integer:
            return base ** int(e.exp)
        raise ValueError(f"no SymForce translation for {e}")

    def selection(self, e):
        """True, comparisons, conjunctions and selections as ``symforce.logic``'s 0/1 scalars and
        blends; sin, cos, atan2 and the nearest integer by SymForce's functions."""
        kind = type(e).__name__
        if e is sp_true():
            return self.sf.S(1)
        if e.is_Relational:
            return self.relations[e.rel_op](self.walk(e.lhs), self.walk(e.rhs))
        if kind == "And":
            return self.logic.logical_and(*self.args(e), unsafe=True)
        if kind == "Piecewise":
            (a, cond), (b, _) = e.args
            c = self.walk(cond)
            return c * self.walk(a) + (1 - c) * self.walk(b)
        return self.function(kind, self.args(e))

    def function(self, kind: str, args: list):
        sf = self.sf
        return {
            "sin": sf.sin,
            "cos": sf.cos,
            "atan2": sf.atan2,
            "nearest": lambda x: sf.floor(x + sf.S(1) / 2),
        }[kind](*args)


def sp_true():
    import sympy

    return sympy.true


def ir_outputs(kernel, ins: dict, sf) -> dict:
    """{output name: sf.Matrix} of our kernel's assignments translated one by one (each read where it
    is used, SymForce's CSE on top), the selections as ``symforce.logic`` blends; the constants it
    reads (tolerances, has_ref = 1: the rivals are always given ref) as numbers."""
    from . import pipeline_access as pa

    env = {s: sf.S(float(v)) for s, v in pa.constants(kernel).items()}
    for a in kernel.inputs:
        for j, s in enumerate(a.symbols):
            env[s] = ins[a.name][j]
    for st in kernel.body:
        if isinstance(st, pa.Let):
            env[st.sym] = _to_sf(st.expr, env, sf, selects=True)
    return {a.name: sf.Matrix([_to_sf(e, env, sf, selects=True) for e in a.symbols]) for a in kernel.outputs}


def adjugate(m, sf):
    """The adjugate of a 3x3 sf.Matrix (the transposed cofactors)."""
    from . import formulations

    return sf.Matrix33(formulations.adjugate3(m))


def outputs(tf, fn: str, ins: dict, form: str, inverse: str, sf, plane: bool = False):
    """{output name: sf.Matrix} of function ``fn`` in the trig-free formulation, R in ``form``, q(p)
    with ``plane`` by the plane identity."""
    p = ins["p"]
    q = _legs(tf, p, form, sf, plane)
    if fn == "ik_p":
        return {"q": q}
    Ji = q.jacobian(p)

    def solve(rhs):
        if inverse == "inv":
            return Ji.inv() * rhs
        return adjugate(Ji, sf) * rhs * (1 / Ji.det())

    if fn == "jinv":
        return {"Jinv": Ji}
    if fn == "jacobian":
        return {"J": solve(sf.Matrix33.eye())}
    e = ins["qd"] - q
    K = ins["K"]
    if fn == "cldk_step_inverse":
        v = solve(ins["qd_dot"] + K * e)
    elif fn == "cldk_step_transpose":
        v = Ji.T * (K * e)
    else:
        raise ValueError(f"the trig-free formulation has no {fn}")
    return {"p_next": p + ins["dt"] * v, "v": v, "e": e}


def _rodrigues(w, c, s, sf):
    K = sf.Matrix33([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    return sf.Matrix33.eye() + s * K + (1 - c) * (K * K)


def machine_pose(tf, wr, p, theta, form: str, rotations: str, sf):
    """(P, R_tool) of [R(p) p; 0 1] E_1 .. E_n [R0 t0; 0 1] composed as (rotation, translation)
    pairs; Rot_j from sf.cos/sf.sin of theta_j (``rotations`` "matrix") or
    ``sf.Rot3.from_angle_axis(theta_j, w_j)`` ("rot3", SymForce's own rotation type)."""
    from . import formulations

    env = {s: p[i] for i, s in enumerate(tf.p)}
    R = sf.Matrix33(formulations.rotation(tf, form, env, lambda e, en: _to_sf(e, en, sf)))
    t = p
    for j, (w, c) in enumerate(zip(wr.axes, wr.points)):
        if rotations == "rot3":
            rot = sf.Rot3.from_angle_axis(theta[j], sf.V3(w)).to_rotation_matrix()
        else:
            rot = _rodrigues(w, sf.cos(theta[j]), sf.sin(theta[j]), sf)
        t = t + R * ((sf.Matrix33.eye() - rot) * sf.V3(c))
        R = R * rot
    return t + R * sf.V3(wr.t0), R * sf.Matrix33(wr.R0)


def machine_outputs(tf, wr, fn: str, ins: dict, form: str, inverse: str, sf, plane: bool = False):
    """tool_pose: T = (P, R_tool row-major); tool_jacobian: [P.jacobian(x); omega_k = vee(dR_tool/dx_k
    R_tool^T)] blockdiag(J, I), x = (p, theta), J of the legs by ``inv()`` or the adjugate."""
    p, theta = ins["p"], ins["theta"]
    n = len(wr.axes)
    P, Rt = machine_pose(tf, wr, p, theta, form, "rot3" if inverse == "rot3" else "matrix", sf)
    if fn == "tool_pose":
        return {"T": sf.Matrix([P[i] for i in range(3)] + [Rt[i, j] for i in range(3) for j in range(3)])}
    xs = [p[i] for i in range(3)] + [theta[j] for j in range(n)]
    rows = [[P[i].diff(x) for x in xs] for i in range(3)]
    om = []
    for x in xs:
        S = Rt.diff(x) * Rt.T
        om.append((S[2, 1], S[0, 2], S[1, 0]))
    rows += [[om[c][i] for c in range(len(xs))] for i in range(3)]
    D = sf.Matrix(rows)
    q = _legs(tf, p, form, sf, plane)
    Ji = q.jacobian(p)
    J = Ji.inv() if inverse == "inv" else adjugate(Ji, sf) * (1 / Ji.det())
    legs = D[:, 0:3] * J
    return {"J": sf.Matrix([[legs[i, j] for j in range(3)] + [D[i, 3 + j] for j in range(n)] for i in range(6)])}


def dynamics_outputs(geo, tf, wr, fn: str, ins: dict, form: str, sf) -> dict:
    """inverse_dynamics or forward_dynamics by Lagrange's equations, as :mod:`derive.bench.lagrange`
    writes them in CasADi, in SymForce: the bodies' positions from the geometry and its [dynamics]
    data in SI symbols x = (p in m, theta), velocities ``pos.jacobian(x) * x_dot``, T and V,
    Q = d/dt dT/dx_dot - dT/dx + dV/dx by ``jacobian``/``diff``, f = ``Jinv.T.solve(Q_p)``, friction with
    ``sf.sign``; forward: M = ``dT/dx_dot.jacobian(x_dot)``, x_ddot = ``M.solve(Q(tau) - h)``; then x =
    (s's p / 1000, theta) substituted (our kernels' units outside)."""
    dyn = geo.dynamics
    n = len(geo.wrist or ())
    N = 3 + n
    x = sf.Matrix(N, 1).symbolic("x")
    xd = sf.Matrix(N, 1).symbolic("xd")
    p = sf.V3([x[i] for i in range(3)])
    mm = 1e-3
    env = {s: p[i] for i, s in enumerate(tf.p)}
    R = sf.Matrix33(formulations_rotation(tf, form, env, sf))
    g = sf.V3(list(dyn.gravity))
    vec = lambda v: sf.V3([float(c) * mm for c in v])  # noqa: E731
    mat = lambda rows: sf.Matrix33([[float(c) for c in r] for r in rows])  # noqa: E731

    def rate(e):
        return e.jacobian(x) * xd

    T, V = sf.S(0), sf.S(0)

    def rigid(pos, Q, body):
        v = rate(pos)
        Qd = sf.Matrix33([[sum(Q[i, j].diff(x[k]) * xd[k] for k in range(N)) for j in range(3)] for i in range(3)])
        S = Q.T * Qd
        w = sf.V3([S[2, 1], S[0, 2], S[1, 0]])
        return (0.5 * float(body.mass) * v.dot(v) + 0.5 * w.dot(mat(body.inertia) * w), -float(body.mass) * g.dot(pos))

    parts = [rigid(p + R * vec(dyn.moving.com), R, dyn.moving), rigid(R * vec(dyn.tube.com), R, dyn.tube)]
    legs = []
    cy, ps = dyn.cylinder, dyn.piston
    for a, b in zip(tf.base, tf.platform):
        a = vec(a)
        d = p + R * vec(b) - a
        L = d.norm()
        legs.append(L)
        u = d / L
        ud = rate(u)
        w = u.cross(ud)
        for pos, body in ((a + float(cy.com) * mm * u, cy), (a + d - float(ps.com) * mm * u, ps)):
            v = rate(pos)
            parts.append(
                (
                    0.5 * float(body.mass) * v.dot(v) + 0.5 * float(body.inertia) * w.dot(w),
                    -float(body.mass) * g.dot(pos),
                )
            )
    if n:
        Q, t = R, p
        for j, (w, c, body) in enumerate(zip(wr.axes, wr.points, dyn.wrist)):
            rot = _rodrigues(w, sf.cos(x[3 + j]), sf.sin(x[3 + j]), sf)
            t = t + Q * ((sf.Matrix33.eye() - rot) * sf.V3(c) * mm)
            Q = Q * rot
            parts.append(rigid(t + Q * vec(body.com), Q, body))
    for dT, dV in parts:
        T, V = T + dT, V + dV
    Tm = sf.Matrix([[T]])
    dT = Tm.jacobian(xd).T
    dTdx, dVdx = Tm.jacobian(x).T, sf.Matrix([[V]]).jacobian(x).T
    h = dT.jacobian(x) * xd - dTdx + dVdx
    q = sf.V3(legs)
    Jinv = q.jacobian(p)
    qdot = sf.Matrix([*(Jinv * sf.V3([xd[i] for i in range(3)])), *[xd[3 + j] for j in range(n)]])
    fric = sf.Matrix([float(dyn.viscous[i]) * qdot[i] + float(dyn.coulomb[i]) * sf.sign(qdot[i]) for i in range(N)])
    scale = [mm] * 3 + [1.0] * n
    subs = {x[i]: scale[i] * ins["s"][i] for i in range(N)}
    subs.update({xd[i]: scale[i] * ins["s_dot"][i] for i in range(N)})
    if fn == "inverse_dynamics":
        Qg = dT.jacobian(xd) * sf.Matrix([scale[i] * ins["s_ddot"][i] for i in range(N)]) + h
        f = _solve(Jinv.T, sf.V3([Qg[i] for i in range(3)]), sf)
        tau = sf.Matrix([*f, *[Qg[3 + j] for j in range(n)]]) + fric
        return {"tau": tau.subs(subs)}
    eff = sf.Matrix([ins["tau"][i] for i in range(N)]) - fric
    rhs = sf.Matrix([*(Jinv.T * sf.V3([eff[i] for i in range(3)])), *[eff[3 + j] for j in range(n)]]) - h
    xdd = _solve(dT.jacobian(xd), rhs, sf)
    return {"s_ddot": sf.Matrix([xdd[i] / scale[i] for i in range(N)]).subs(subs)}


def _solve(A, b, sf):
    """A^-1 b by ``Matrix.solve`` (SymEngine's LU) of SymForce's matrices."""
    return sf.Matrix(A.mat.solve(b.mat))


def formulations_rotation(tf, form, env, sf):
    from . import formulations

    return formulations.rotation(tf, form, env, lambda e, en: _to_sf(e, en, sf))


def _legs(tf, p, form, sf, plane: bool = False):
    """q(p): ``(p + R b_i - a_i).norm()``, or with ``plane`` the plane identity
    (:func:`formulations.plane_leg_lengths`, r^2 the value R's r is the root of)."""
    from . import formulations

    env = {s: p[i] for i, s in enumerate(tf.p)}
    rows = formulations.rotation(tf, form, env, lambda e, en: _to_sf(e, en, sf))
    if plane:
        return sf.V3(
            formulations.plane_leg_lengths(tf, [p[i] for i in range(3)], rows, formulations.r2_of(tf, env), sf.sqrt)
        )
    R = sf.Matrix33(rows)
    return sf.V3([(p + R * sf.V3(b) - sf.V3(a)).norm() for a, b in zip(tf.base, tf.platform)])


def generate(spec: dict, out_dir: Path) -> dict:
    import symforce

    symforce.set_log_level("error")
    import symforce.symbolic as sf
    from symforce import codegen, python_util
    from symforce.codegen.codegen_config import ZeroEpsilonBehavior
    from symforce.values import Values

    from . import formulations
    from . import pipeline_access as pa

    geo = pa.geometry.load(spec["geometry"])
    deriv = pa.model.derive(geo)
    tf = formulations.trig_free(deriv)
    wr = formulations.wrist(geo) if geo.wrist is not None else None
    kernels = {k.name: k for k in pa.build_kernels(deriv)} if "tool_ik" in spec["functions"] else {}
    out_dir.mkdir(parents=True, exist_ok=True)
    made, wrappers = {}, []
    for fn, f in spec["functions"].items():
        ways = formulations.variants(fn, "symforce", tf.in_plane)
        if fn in formulations.DYNAMICS_FUNCTIONS:
            ways = [formulations.Formulation(key, form, "lagrange") for key, form in DYNAMICS_VARIANTS.items()]
        for variant, form, inverse, plane in ways:
            t0 = time.perf_counter()
            ins = Values()
            for a in f["inputs"]:
                shape = a["shape"]
                if not shape:
                    ins[a["name"]] = sf.Symbol(a["name"])
                elif len(shape) == 1:
                    ins[a["name"]] = sf.Matrix(shape[0], 1).symbolic(a["name"])
                else:
                    ins[a["name"]] = sf.Matrix33.symbolic(a["name"])
            given = {a["name"]: ins[a["name"]] for a in f["inputs"]}
            if inverse == "lagrange":
                outs = dynamics_outputs(geo, tf, wr, fn, given, form, sf)
            elif inverse == "ir":
                outs = ir_outputs(kernels[fn], given, sf)
            elif fn in formulations.MACHINE_FUNCTIONS:
                outs = machine_outputs(tf, wr, fn, given, form, inverse, sf, plane)
            else:
                outs = outputs(tf, fn, given, form, inverse, sf, plane)
            name = f"{variant}_{fn}"
            config = codegen.CppConfig(zero_epsilon_behavior=ZeroEpsilonBehavior.ALLOW)
            cg = codegen.Codegen(
                inputs=ins,
                outputs=Values(**{o["name"]: outs[o["name"]] for o in f["outputs"]}),
                config=config,
                name=name,
            )
            cg.generate_function(output_dir=out_dir, skip_directory_nesting=True)
            made.setdefault(fn, []).append({"variant": variant, "seconds": time.perf_counter() - t0})
            wrappers.append(
                {
                    "function": fn,
                    "variant": variant,
                    "header": f"{name}.h",
                    "cpp_name": python_util.snakecase_to_camelcase(name),
                    "inputs": f["inputs"],
                    "outputs": f["outputs"],
                }
            )
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(pa.TEMPLATES)),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    (out_dir / "symforce_kernels.cc").write_text(env.get_template("symforce_wrappers.cc.j2").render(wrappers=wrappers))
    return {"version": symforce.__version__, "functions": made, "unit": str(out_dir / "symforce_kernels.cc")}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__.splitlines()[2].strip(), file=sys.stderr)
        return 2
    spec = json.loads(Path(argv[0]).read_text())
    print(json.dumps(generate(spec, Path(argv[1]))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
