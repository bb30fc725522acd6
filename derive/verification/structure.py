"""The identities the geometry's structure gives the kernels, each a symbolic zero test for
``make check``, stated for the geometry at hand (a test that fails where an identity is used on a
geometry where it does not hold).

* The leg lengths: p = r R e_z, so p . R b_i = r b_iz, and
  |d_i|^2 = r^2 + |a_i|^2 + |b_i|^2 + 2 r b_iz - 2 a_i . (p + R b_i); for platform points in the
  plane z = 0 of frame 3 (every ``side`` geometry) the term in r b_iz drops out and Q_i needs no
  rotation entry beyond a_i . R b_i.  The derivation's Q_i (reduced with sin^2 + cos^2 = 1) is
  set against that form.
* J^-1 = diag(1/q) M with M = (1/2) dQ/dp kept factored by the same p . R b_i = r b_iz: with
  g_i = a_i . R b_i, grad alpha = R e_x / rho and grad beta = R e_y / r,
  M_i = p + b_iz R e_z - a_i - (dg_i/dalpha) R e_x / rho - (dg_i/dbeta) R e_y / r, set against the
  derivation's (1/2) dQ/dx T_A (jinv, jacobian, statics, both CLDK steps, ratios, manipulability,
  the dynamics and tool_jacobian take it).
* The equilateral layout's mirror: where legs i and j are mirror images in y,
  Q_j(p_x, p_y, p_z) = Q_i(p_x, -p_y, p_z), and the kernels take Q_i, Q_j = E +- O, O the terms
  odd in p_y.
* The tool point on the last wrist axis (t0 - c = L w_n): Rot_n fixes it, so tool_pose and
  tool_jacobian take P - W as L times the last axis in frame 0.
* tool_ik's two regular branches: the minus branch's wrist angles that the kernel takes from the
  plus branch's (:mod:`derive.machine.mirror`), each pair of atan2 arguments against the plus
  branch's times the signs used.
"""

from __future__ import annotations

from typing import Any

import sympy as sp

from ..machine.common import rodrigues
from ..machine.mirror import Mirror, mirror_differences
from ..model import parallel as M
from ..model.algebra import is_zero
from ..paper.check import Identity

METHOD = "symbolic zero test"


def leg_length_identity(model: M.Model, planar: bool | None = None) -> Identity:
    """Q_i = r^2 + |a_i|^2 + |b_i|^2 + 2 r b_iz - 2 a_i . (p + R b_i); ``planar``: the form without
    the term in b_iz (by default where every b_iz = 0, the test that chooses it)."""
    if planar is None:
        planar = all(sp.sympify(b[2]) == 0 for b in model.platform)
    diffs = []
    for Q, a, b in zip(model.Q, model.base, model.platform):
        offset = 0 if planar else 2 * M.r * b[2]
        form = M.r**2 + a.dot(a) + b.dot(b) + offset - 2 * a.dot(model.p + model.R * b)
        diffs.append(Q - form)
    ok = all(is_zero(e) for e in diffs)
    if planar:
        name = "Q_i = r^2 + |a_i|^2 + |b_i|^2 - 2 a_i . (p + R b_i) (p . R b_i = 0: every b_i in z = 0 of frame 3)"
    else:
        name = "Q_i = r^2 + |a_i|^2 + |b_i|^2 + 2 r b_iz - 2 a_i . (p + R b_i) (p . R b_i = r b_iz; some b_iz != 0)"
    return Identity(name, ok, METHOD)


def mirror_layout_identity(model: M.Model, pair: tuple[int, int]) -> Identity:
    """Q_j(r, alpha, beta) = Q_i(r, alpha, -beta) for the legs (i, j) the kernels take as mirror
    images (:attr:`derive.model.parallel.Model.mirrored_legs`)."""
    i, j = pair
    return Identity(
        f"legs {i + 1} and {j + 1} mirrored in y: Q_{j + 1}(p_x, p_y, p_z) = Q_{i + 1}(p_x, -p_y, p_z), "
        f"so Q_{i + 1}, Q_{j + 1} = E +- O with O odd in p_y",
        is_zero(model.Q[j] - model.Q[i].subs(M.beta, -M.beta)),
        METHOD,
    )


def gradient_identity(model: M.Model) -> Identity:
    """(1/2) dQ/dp in the factored form of :attr:`derive.model.parallel.Model.leg_turns` against
    the derivation's (1/2) dQ/dx T_A, entry by entry."""
    diffs = model.half_dq_dp_turns() - model.Q.jacobian(M.X) * model.ta / 2
    return Identity(
        "M = (1/2) dQ/dp: row i = p + b_iz R e_z - a_i - (dg_i/dalpha) R e_x / rho - (dg_i/dbeta) R e_y / r, "
        "g_i = a_i . R b_i (p . R b_i = r b_iz)",
        all(is_zero(e) for e in diffs),
        METHOD,
    )


def mirror_identity(ik: Any, mirrors: list[Mirror]) -> Identity:
    """The minus branch's atan2 arguments against the plus branch's, for the angles mirrored."""
    pairs = mirror_differences(ik, mirrors)
    failed = [what for what, e in pairs if not is_zero(e)]
    used = ", ".join(what for what, _ in pairs)
    return Identity(
        "tool_ik: the minus branch's wrist angles from the plus branch's (atan2 arguments with fixed signs)",
        not failed,
        METHOD,
        ("used: " + used) + (f"; FAILS: {', '.join(failed)}" if failed else ""),
    )


def lever_identity(m: Any, lever: Any = None) -> Identity:
    """Rot_n(theta) (t0 - c) = t0 - c: the tool point on the last wrist axis (``lever``: the
    vector to test, by default t0 - c)."""
    lever = m.t0 - m.c if lever is None else lever
    # theta as alpha: the zero test rationalises the sine and cosine of alpha and beta
    turned = rodrigues(m.w[-1], sp.cos(M.alpha), sp.sin(M.alpha)) * lever
    return Identity(
        "tool_pose, tool_jacobian: the tool point on the last wrist axis, Rot_n(theta_n) (t0 - c) = t0 - c, "
        "so P - W = L R Rot_1 .. Rot_n-1 w_n",
        all(is_zero(e) for e in turned - lever),
        METHOD,
        f"L = {m.lever_on_last_axis} mm",
    )


def structure_identities(deriv: M.Derivation) -> list[Identity]:
    """Every identity of the module docstring that this geometry's kernels use."""
    out = [leg_length_identity(deriv.numeric), gradient_identity(deriv.numeric)]
    if deriv.numeric.mirrored_legs is not None:
        out.append(mirror_layout_identity(deriv.numeric, deriv.numeric.mirrored_legs))
    geo = deriv.geometry
    if geo.has_machine and geo.wrist is not None:
        from ..machine.model import Machine

        m = Machine(geo)
        if m.mirrors:
            out.append(mirror_identity(m.inverse_kinematics, m.mirrors))
        if m.lever_on_last_axis is not None:
            out.append(lever_identity(m))
    return out
