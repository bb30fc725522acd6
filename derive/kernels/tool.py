"""The whole machine's kernels, for a geometry with a ``[wrist]`` (or a ``[tool]`` rigidly on the
platform): ``tool_pose``, ``tool_ik`` and ``tool_jacobian``, built as straight-line programs from
the expressions of :mod:`derive.machine`.

* tool_pose: P = p + R (c + Q (t0 - c)), R_tool = R Q R0 (the product of exponentials of a
  spherical wrist, :class:`derive.machine.model.Machine`), R trig-free in p, Q from sin and cos of
  each wrist angle.
* tool_ik: the closed form of :mod:`derive.machine.ik` (its steps become ``Let``, its checks
  ``Require`` after the last step each reads, its singularity test a ``Flag``), both regular
  branches and the singular one computed, the answer chosen by selects with the rules of
  :class:`derive.machine.numpy_reference.NumpyMachine`: each angle represented relative to ref
  modulo 2 pi and shifted into its limits, the branches that fit preferred, then the one nearest
  ref (without ref: the larger theta_2).  ``ref`` is an optional input: NULL (C) or None (Python)
  reads as zeros with ``has_ref`` = 0, which the selects test.  Reducing modulo 2 pi needs a
  floor; it is :data:`NEAREST` plus a select, which the C prints without libm.
* tool_jacobian: G J for the legs (J = (J^-1)^-1 by the parallel kernels' machinery, with their
  singularity test) and [omega_j x (P - W); omega_j] for the wrist.
"""

from __future__ import annotations

import math
from typing import Any

import sympy as sp

from ..conventions.status import Status
from ..geometry import Geometry
from ..machine import common as MC
from ..machine.ik import box_conditions
from ..machine.mirror import mirrored
from ..machine.model import Machine
from ..model import parallel as M
from .builder import Builder
from .ir import (
    NEAREST,
    ORTHONORMAL_TOL,
    P_DOC,
    REACH_TOL,
    SINGULAR_TOL2,
    Arg,
    Cond,
    Kernel,
    Workspace,
    finite,
    present,
    select,
    symbols_of,
)

TWO_PI = sp.Float(2.0 * math.pi, 17)
INV_TWO_PI = sp.Float(1.0 / (2.0 * math.pi), 17)
PI = sp.Float(math.pi, 17)

T_DOC = "tool pose: tool point {x, y, z} (mm, frame 0), then the tool's rotation matrix row-major"
THETA_DOC = "wrist angles {theta_1 .. theta_n} (rad)"
JOINTS_DOC = "joints {q1, q2, q3, theta_1 .. theta_n} (mm, rad)"
REF_DOC = "joints to stay near (mm, rad), or NULL; the legs' entries are not used but must be finite"
J_DOC = (
    "6 x N, row-major: rows v (mm/s) then omega (rad/s) of the tool frame in frame 0, columns "
    "per unit joint rate (legs mm/s, wrist rad/s)"
)


def applies(geo: Geometry) -> bool:
    """tool_pose and tool_ik exist for a [wrist] and for a rigid [tool]."""
    return geo.has_machine


def has_wrist(geo: Any) -> bool:
    return geo.wrist is not None


# --- the forward map -------------------------------------------------------------------------


def _theta_arg(m: Machine) -> Arg:
    return Arg("theta", symbols_of("theta", m.n), THETA_DOC, (m.n,), size_text="{NAME}_WRIST_AXES")


def wrist_angle_lets(k: Kernel, m: Machine, th: Any) -> list[Any]:
    """Validate the wrist angles, flag those outside their limits; (cos, sin) of each."""
    k.require(finite(*th), Status.INVALID_INPUT, "theta must be finite")
    conds = []
    for a, t in zip(m.geo.wrist or (), th):
        lo, hi = a.limits
        conds += [Cond(t, ">=", _f(lo)), Cond(t, "<=", _f(hi))]
    k.body.append(Workspace(tuple(conds)))
    return [(k.let(f"c{j}", sp.cos(t)), k.let(f"s{j}", sp.sin(t))) for j, t in enumerate(th)]


def matrix_lets(k: Kernel, name: str, mat: sp.Matrix) -> sp.Matrix:
    """Lets of a matrix's entries; a number or a bare symbol stays as it is (a copy under a new
    name would hide from CSE the products that read it)."""
    return sp.Matrix(
        mat.rows,
        mat.cols,
        [
            k.let(f"{name}{i}{j}", mat[i, j]) if not (mat[i, j].is_number or mat[i, j].is_Symbol) else mat[i, j]
            for i in range(mat.rows)
            for j in range(mat.cols)
        ],
    )


def wrist_frames(k: Kernel, b: Builder, m: Machine, sph: Any, cs: Any) -> Any:
    """R (platform), the partial wrist rotations Rot_1 ... Rot_j (j = 0 .. n; the last is Q), and
    P - W, P - p (frame 0), R_tool and the last axis in frame 0 (``None`` unless the tool point is
    on it), for a spherical wrist: P = p + R (c + Q (t0 - c)).  With the tool point on the last axis
    (:attr:`Machine.lever_on_last_axis`) P - W = L R Rot_1 .. Rot_{n-1} w_n, the last axis scaled."""
    R = matrix_lets(k, "R", sp.Matrix(3, 3, [sph(e) for e in b.model.R]))
    partial = [sp.eye(3)]
    for j, (c, s) in enumerate(cs):
        partial.append(matrix_lets(k, f"Rw{j + 1}_", partial[-1] * MC.rodrigues(m.w[j], c, s)))
    Q = partial[-1]
    centre = m.c if m.n else sp.zeros(3, 1)
    L, last = m.lever_on_last_axis, None
    if L is not None:
        last = sp.Matrix([k.let(f"om{m.n - 1}_{i}", e) for i, e in enumerate(R * partial[m.n - 1] * m.w[-1])])
        pw = L * last
    else:
        pw = R * (Q * (m.t0 - centre))
    Pw = sp.Matrix([k.let(f"Pw{i}", e) for i, e in enumerate(pw)])
    Pd = sp.Matrix([k.let(f"Pd{i}", e) for i, e in enumerate(R * centre + Pw)])
    return R, partial, Pw, Pd, R * Q * m.R0, last


def tool_pose(b: Builder) -> Kernel:
    m = b.machine
    ps = symbols_of("p")
    ins = [Arg("p", ps, P_DOC)] + ([_theta_arg(m)] if m.n else [])
    form = "T_3(p) E_1 .. E_n T_tool0" if m.n else "T_3(p) T_tool0 (a tool rigidly on the platform)"
    k = Kernel(
        "tool_pose",
        f"Tool pose T = {form}",
        "",
        ins,
        notes=(
            "T[12]: the tool point (mm, frame 0), then R_tool row-major.",
            "OUTSIDE_WORKSPACE: p outside the box"
            + (" or a wrist angle outside its limits (as given)." if m.n else "."),
            "INVALID_INPUT: NaN/inf, or p on the y axis.",
        ),
    )
    sph = b.from_p(k, ps)
    cs = wrist_angle_lets(k, m, ins[1].symbols) if m.n else []
    _, _, _, Pd, Rt, _ = wrist_frames(k, b, m, sph, cs)
    k.output("T", [ps[i] + Pd[i] for i in range(3)] + list(Rt), T_DOC, (12,))
    return k


def tool_jacobian(b: Builder) -> Kernel:
    m = b.machine
    ps = symbols_of("p")
    th = _theta_arg(m)
    k = Kernel(
        "tool_jacobian",
        "Tool Jacobian: the tool's twist per unit joint rate",
        "",
        [Arg("p", ps, P_DOC), th],
        notes=(
            "J[6 * N]: row i, column j at J[i * N + j]; rows v_x, v_y, v_z (of the tool point, mm/s),",
            "omega_x, omega_y, omega_z (rad/s), both in frame 0; columns q1, q2, q3 (per mm/s), then",
            "theta_1 .. theta_n (per rad/s).  Legs: G J with G = [I - [P - p]x Omega; Omega], J = dp/dq;",
            "wrist: [omega_j x (P - W); omega_j].  A wrist singularity leaves J defined (rank 5).",
            "SINGULAR (untouched): J^-1 singular, as for jacobian.  OUTSIDE_WORKSPACE: p outside the box",
            "or an angle outside its limits.  INVALID_INPUT: NaN/inf, p on the y axis.",
        ),
    )
    sph = b.from_p(k, ps)
    cs = wrist_angle_lets(k, m, th.symbols)
    mm, _, dinv = b.jinv_factors(k, sph, ps, b.legs(k, sph)[1])
    inv = b.inverse(k, mm)
    J = sp.Matrix(3, 3, [k.let(f"Jp{i}{j}", inv[i][j] * dinv[j]) for i in range(3) for j in range(3)])
    # omega_3 = alpha_dot e_y + beta_dot (-c_alpha, 0, s_alpha), alpha_dot and beta_dot the rows of T_A
    ta = [[sph(b.model.ta[i, j]) for j in range(3)] for i in range(3)]
    sa, ca = sph(sp.sin(M.alpha)), sph(sp.cos(M.alpha))
    Om = sp.Matrix([0, 1, 0]) * sp.Matrix([ta[1]]) + sp.Matrix([-ca, 0, sa]) * sp.Matrix([ta[2]])
    OmJ = matrix_lets(k, "OmJ", Om * J)
    R, partial, Pw, Pd, _, last = wrist_frames(k, b, m, sph, cs)
    legs = sp.Matrix.vstack(J - MC.skew(Pd) * OmJ, OmJ)
    # with the tool point on the last axis, P - W = L w_n (frame 0): the last column's velocity
    # w_n x (P - W) vanishes, and the others read w_n
    lever = Pw if last is None else m.lever_on_last_axis * last
    cols = []
    for j in range(m.n):
        if last is not None and j == m.n - 1:
            om = last
        else:
            om = sp.Matrix([k.let(f"om{j}_{i}", e) for i, e in enumerate(R * partial[j] * m.w[j])])
        cols.append(sp.Matrix.vstack(om.cross(lever), om))
    full = sp.Matrix.hstack(legs, *cols)
    k.output(
        "J",
        [full[i, j] for i in range(6) for j in range(m.joints)],
        J_DOC,
        (6, m.joints),
        size_text="6 * {NAME}_JOINTS",
    )
    return k


# --- the inverse kinematics ------------------------------------------------------------------


def _renamed(ik: Any) -> Any:
    """The machine's step symbols prefixed with ik_ (they would clash with the builder's own)."""
    names = {}
    for st in (
        list(ik.steps)
        + [st for br in ik.branches for st in br.steps]
        + (list(ik.singular.steps) if ik.singular else [])
    ):
        names[st.sym] = sp.Symbol(f"ik_{st.sym.name}", real=True)
    return names


def _checks(k: Kernel, steps: Any, checks: Any, names: Any) -> Any:
    """Lets of ``steps``, each check (but the finiteness of T, tested first, and the singularity,
    a Flag) as a Require right after the last step it reads."""
    pending = [c for c in checks if c.name not in ("finite", "singular")]
    defined: set[Any] = set()
    placed: set[Any] = set()

    def place() -> Any:
        for c in pending:
            expr = sp.sympify(c.expr).xreplace(names)
            if c.name not in placed and expr.free_symbols & set(names.values()) <= defined:
                k.require(_conds(c, expr), c.status, c.why)
                placed.add(c.name)

    place()
    for st in steps:
        sym = names[st.sym]
        k.let(sym.name, st.expr.xreplace(names))
        defined.add(sym)
        place()
    missing = [c.name for c in pending if c.name not in placed]
    if missing:
        raise ValueError(f"tool_ik: checks {missing} read symbols no step defines")


def _conds(c: Any, expr: Any) -> Any:
    """A machine check as conditions, its tolerances as the per-precision macros."""
    if c.op == "abs<=":
        tol = ORTHONORMAL_TOL if c.name.startswith("orthonormal") else sp.sympify(c.bound)
        return [Cond(expr, "<=", tol), Cond(expr, ">=", -tol)]
    return [Cond(expr, c.op, -REACH_TOL if c.name == "reach" else sp.sympify(c.bound))]


def _floor(k: Kernel, name: str, x: Any) -> Any:
    """floor(x) = n - (n > x), n the nearest integer (the C computes it without libm)."""
    y = k.let(f"{name}_y", x)
    n = k.let(f"{name}_n", NEAREST(y))
    return k.let(f"{name}_f", n - select(n > y, 1, 0))


def _represent(k: Kernel, tag: str, th: Any, ref: Any, has_ref: Any, limits: Any) -> Any:
    """(reported angle, fits its limits as 1/0, wrap(theta - ref)) of one principal angle ``th``:
    ref + wrap(th - ref) with a ref (wrap into [-pi, pi)), else th; then shifted by the smallest
    multiple of 2 pi that brings it into the limits, when one does (NumpyMachine's represent)."""
    x = k.let(f"{tag}_x", th - ref)
    d = k.let(f"{tag}_d", x - TWO_PI * _floor(k, f"{tag}_w", (x + PI) * INV_TWO_PI))
    rep = k.let(f"{tag}_r", select(has_ref > 0, ref + d, th))
    lo, hi = (_f(v) for v in limits)
    below = k.let(f"{tag}_lo", select(rep < lo, 1, 0))
    # below: k = ceil((lo - rep) / 2 pi) = -floor((rep - lo) / 2 pi); above: k = floor((hi - rep) / 2 pi)
    # = -ceil((rep - hi) / 2 pi); one floor of z serves both
    z = k.let(f"{tag}_z", select(below > 0, rep - lo, rep - hi) * INV_TWO_PI)
    fz = _floor(k, f"{tag}_k", z)
    up = k.let(f"{tag}_up", -fz)
    down = k.let(f"{tag}_dn", -(fz + select(fz < z, 1, 0)))
    turns = k.let(f"{tag}_t", select(below > 0, up, select(rep > hi, down, 0)))
    shifted = k.let(f"{tag}_s", rep + TWO_PI * turns)
    fit = k.let(f"{tag}_fit", select(sp.And(shifted >= lo, shifted <= hi), 1, 0))
    return k.let(f"{tag}_out", select(fit > 0, shifted, rep)), fit, d


def _candidate(
    k: Kernel, tag: str, principal: Any, refs: Any, has_ref: Any, limits: Any, keep_first: Any = False
) -> Any:
    """The reported angles of one branch (``principal``: symbols of its principal angles), whether
    all fit their limits (1/0) and its squared distance from ref modulo 2 pi."""
    outs, fits, dist = [], [], 0
    for j, th in enumerate(principal):
        if keep_first and j == 0:  # the singular branch's theta_1 is ref's, never shifted
            lo, hi = (_f(v) for v in limits[0])
            outs.append(th)
            fits.append(k.let(f"{tag}0_fit", select(sp.And(th >= lo, th <= hi), 1, 0)))
            continue
        out, fit, d = _represent(k, f"{tag}{j}", th, refs[j], has_ref, limits[j])
        outs.append(out)
        fits.append(fit)
        dist = dist + d**2
    return outs, k.let(f"{tag}_fits", sp.Mul(*fits)), dist


def mirror(theta: Any, mr: Any) -> Any:
    """The minus branch's principal angle from the plus branch's (derive.machine.mirror)."""
    return mirrored(theta, mr, select, PI)


def tool_ik(b: Builder) -> Kernel:
    m = b.machine
    return _wrist_ik(b, m) if m.n else _rigid_ik(b, m)


def _wrist_ik(b: Builder, m: Machine) -> Kernel:
    ik = m.inverse_kinematics
    n, N = m.n, m.joints
    refs = symbols_of("ref", N)
    has_ref = present("ref")
    k = Kernel(
        "tool_ik",
        "Inverse kinematics of the whole machine: joints from the tool pose",
        "",
        [
            Arg("T", ik.inputs, T_DOC, (12,)),
            Arg("ref", refs, REF_DOC, (N,), optional=True, size_text="{NAME}_JOINTS"),
        ],
        notes=_ik_notes(m),
    )
    names = _renamed(ik)
    k.require(finite(*ik.inputs), Status.INVALID_INPUT, "T must be finite")
    k.require(finite(*refs), Status.INVALID_INPUT, "ref must be finite (NULL reads as zeros)")
    _checks(k, ik.steps, ik.checks, names)
    limits = [a.limits for a in m.geo.wrist or ()]
    wref = refs[3:]
    cands: list[Any] = []
    # the minus branch's angles that mirror the plus branch's (derive.machine.mirror): from those,
    # without the minus branch's own steps where every angle does
    mirrors = {mr.joint: mr for mr in m.mirrors}
    for br, tag in zip(ik.branches, ("bp", "bm")):
        own = [j for j in range(n) if not (cands and j in mirrors)]
        if own:
            for st in br.steps:
                k.let(names[st.sym].name, st.expr.xreplace(names))
        principal = [
            k.let(f"{tag}{j}_p", sp.sympify(e).xreplace(names) if j in own else mirror(cands[0][0][j], mirrors[j]))
            for j, e in enumerate(br.joints[3:])
        ]
        cands.append((principal, *_candidate(k, tag, principal, wref, has_ref, limits)))
    (pp, outp, fitp, distp), (pm, outm, fitm, distm) = cands
    # without ref the key is -theta_2 (the larger principal theta_2 wins)
    keyp = k.let("keyp", select(has_ref > 0, distp, -pp[1]))
    keym = k.let("keym", select(has_ref > 0, distm, -pm[1]))
    # the branch that fits its limits first; then the smaller key; ties: the larger theta_2
    tie = k.let("tie", select(pm[1] > pp[1], 1, 0))
    by_key = k.let("bykey", select(keym < keyp, 1, k.let("bykey2", select(keyp < keym, 0, tie))))
    minus = k.let("minus", select(fitm > fitp, 1, k.let("minus2", select(fitp > fitm, 0, by_key))))
    # the singular branch: theta_1 kept from ref (0 without ref: NULL reads as 0)
    free = {MC.THETA_FREE: wref[0]}
    assert ik.singular is not None  # a wrist's closed form always has its singular branch
    for st in ik.singular.steps:
        k.let(names[st.sym].name, st.expr.xreplace(names).xreplace(free))
    sing = [sp.sympify(e).xreplace(names).xreplace(free) for e in ik.singular.joints[3:]]
    sing = [sing[0]] + [k.let(f"bs{j}_p", e) for j, e in enumerate(sing) if j > 0]
    outs, fits, _ = _candidate(k, "bs", sing, wref, has_ref, limits, keep_first=True)
    s2 = names[next(c for c in ik.checks if c.name == "singular").expr]
    singular = k.let("singular", select(s2 > SINGULAR_TOL2, 0, 1))
    theta = []
    for j in range(n):
        regular = k.let(f"th{j}_reg", select(minus > 0, outm[j], outp[j]))
        theta.append(k.let(f"th{j}", select(singular > 0, outs[j], regular)))
    fit_reg = k.let("fit_reg", select(minus > 0, fitm, fitp))
    fit = k.let("fit", select(singular > 0, fits, fit_reg))

    def sym(name: str) -> Any:
        return names[sp.Symbol(name, real=True)]

    box = box_conditions(m.geo, [sym(f"W{i}") for i in range(3)], sym("Wrho"), sym("r"))
    k.body.append(Workspace(tuple(Cond(c.lhs, c.rel_op, c.rhs) for c in box) + (Cond(fit, ">", 0),)))
    k.flag(
        [Cond(s2, ">", SINGULAR_TOL2)],
        Status.SINGULAR,
        "wrist singular: the first and last (tool) axes aligned; theta_1 kept from ref, outputs written",
    )
    qs = [names[q] for q in ik.branches[0].joints[:3]]
    k.output("joints", b.readings(qs) + theta, _joints_doc(b), (N,), size_text="{NAME}_JOINTS")
    return k


def _joints_doc(b: Builder) -> str:
    if any(b.geo.leg_offsets):
        return "joints {q1, q2, q3, theta_1 .. theta_n} (mm, rad): q_i the encoder readings |d_i| - o_i"
    return JOINTS_DOC


def _ik_notes(m: Machine) -> tuple[Any, ...]:
    n = m.n
    matched = (
        "the tool point and the tool's z axis only (the turn about the tool axis is free and ignored)"
        if n == 2
        else "the whole pose"
    )
    undetermined = (
        "the tool axis along the first axis (theta_1 undetermined)"
        if n == 2
        else "the first and last axes aligned (only theta_1 + theta_3 is determined)"
    )
    return (
        f"Matches {matched}.",
        "Of the two branches the one whose angles fit their limits, then the one nearest ref (angles",
        "compared modulo 2 pi: sum of wrap(theta_j - ref_j)^2), or with ref NULL the one with the larger",
        "theta_2 (theta_2 >= 0 for an orthogonal wrist).  Each angle is reported as ref + wrap(theta - ref)",
        "(wrap into [-pi, pi); without ref the principal value), shifted by the smallest multiple of",
        "2 pi that brings it into its limits when one does.",
        f"SINGULAR, outputs WRITTEN: {undetermined};",
        "|w_1 x v| / |v| <= {NAME}_SINGULAR_TOL, v the last (tool) axis T asks for.  theta_1 is ref's",
        "(0 with ref NULL) and the other angles complete the pose.",
        "OUTSIDE_WORKSPACE, outputs written: p outside the box, or no branch fits the wrist limits.",
        "INVALID_INPUT, untouched: NaN/inf in T or ref; the rotation not orthonormal (max |R^T R - I|",
        "> {NAME}_ORTHONORMAL_TOL) or det <= 0; the wrist centre W with |W| <= max(h, 0) or on the",
        "y axis; the orientation out of the wrist's reach.",
    )


def _rigid_ik(b: Builder, m: Machine) -> Kernel:
    ik = m.inverse_kinematics
    k = Kernel(
        "tool_ik",
        "Inverse kinematics of a rigid tool: leg lengths from the tool point",
        "",
        [Arg("T", ik.inputs, T_DOC, (12,))],
        notes=(
            "Matches the tool point only (the orientation is the platform's, T's rotation is ignored but",
            "must be finite).  Of the physical branches (r > 0, |alpha|, |beta| < 90 deg) the first inside",
            "the workspace box, else the first, in the order (r + t_z > 0, the continuation of the",
            "tool-less solution) first.  OUTSIDE_WORKSPACE: the pose returned is outside the box.",
            "INVALID_INPUT: NaN/inf, the point out of reach or on the y axis, or no physical branch.",
        ),
    )
    names = _renamed(ik)
    k.require(finite(*ik.inputs), Status.INVALID_INPUT, "T must be finite")
    _checks(k, ik.steps, ik.checks, names)
    picks: list[tuple[Any, Any, list[Any]]] = []  # (physical, inside the box, joints) per branch
    for i, br in enumerate(ik.branches):
        for st in br.steps:
            k.let(names[st.sym].name, st.expr.xreplace(names))
        r, sa, ca, sb, cb = (names[s] for s in br.spherical)
        phys = k.let(f"phys{i}", select(sp.And(*[sp.sympify(c.expr).xreplace(names) > 0 for c in br.admissible]), 1, 0))
        p = [k.let(f"p{i}_{j}", sp.sympify(e).xreplace(names)) for j, e in enumerate(br.p)]
        rho = k.let(f"rho{i}", r * cb)
        box = box_conditions(m.geo, p, rho, r)
        inside = k.let(f"box{i}", select(sp.And(phys > 0, *box), 1, 0))
        picks.append((phys, inside, [names[q] for q in br.joints]))
    # the first physical branch inside the box, else the first physical one (later selects win)
    q: list[Any] = list(picks[-1][2])
    for key in (0, 1):
        for i in reversed(range(len(picks))):
            flag: Any = picks[i][key]
            legs = picks[i][2]
            q = [k.let(f"q{j}_{key}{i}", select(flag > 0, legs[j], q[j])) for j in range(3)]
    physical = k.let("physical", sum(pk[0] for pk in picks))
    inside = k.let("inside", sum(pk[1] for pk in picks))
    k.require([Cond(physical, ">")], Status.INVALID_INPUT, "no physical branch reaches the tool point")
    k.body.append(Workspace((Cond(inside, ">"),)))
    k.output("joints", b.readings(q), b.q_doc)
    return k


def _f(value: float) -> Any:
    return sp.Float(value, 17)


# --- the platform of a tool pose ---------------------------------------------------------------


def p_of_pose(b: Builder) -> Kernel:
    """p from a tool pose T of a spherical wrist: the wrist centre W = P - R_tool d (d = R0^T (t0 -
    c), the tool point seen from the centre in the tool frame) lies on the radial link's axis, h
    beyond O_3, so p = W (|W| - h) / |W|."""
    m = b.machine
    ts = symbols_of("T", 12)
    k = Kernel(
        "p_of_pose",
        "Platform position of a tool pose: p = W (|W| - h) / |W|, W = P - R_tool d",
        "",
        [Arg("T", ts, T_DOC, (12,))],
        notes=(
            "The wrist centre W = P - R_tool d, d the tool point seen from the centre in the tool",
            "frame; W lies on the radial link's axis, h beyond O_3.  Any pose of the wrist's reach",
            "has one p, which need not be in the workspace box (tool_pose's status tells).",
            "INVALID_INPUT: NaN/inf, or |W| <= max(h, 0) (no platform position along W).",
        ),
    )
    k.require(finite(*ts), Status.INVALID_INPUT, "T must be finite")
    d = list(m.R0.T * (m.t0 - m.c))
    W = [k.let(f"W{i}", ts[i] - sum(ts[3 + 3 * i + j] * d[j] for j in range(3))) for i in range(3)]
    w = k.let("w", sp.sqrt(sum(e**2 for e in W)))
    k.require([Cond(w, ">", sp.Max(m.h, 0))], Status.INVALID_INPUT, "|W| <= max(h, 0): no platform position")
    s = k.let("s", (w - m.h) / w)
    k.output("p", [e * s for e in W], P_DOC)
    return k
