"""The test points of the verification: random poses over the workspace box and the arguments
of every kernel there, drawn per argument name (so a new kernel needs nothing here unless it has
an argument of a new kind)."""

from __future__ import annotations

import numpy as np

from ..geometry import p_of_x
from ..kernels import Kernel
from ..machine import NumpyMachine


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
    p = p_of_x(x)
    A = rng.normal(size=(n, 3, 3)) * 0.2
    K = 500.0 * (np.eye(3) + A @ np.swapaxes(A, 1, 2))  # symmetric positive definite, 1/s
    machine = machine_inputs(geo, p, seed, spill) if geo.has_machine else {}
    if geo.dynamics is not None:
        machine |= dynamics_inputs(geo, p, machine.get("theta"), seed)
    return machine | {
        "x": x,
        "p": p,
        "tau": rng.uniform(-1000.0, 1000.0, (n, 3)),  # N
        "qd_offset": rng.uniform(-20.0, 20.0, (n, 3)),  # mm, added to q(p)
        "qd_dot": rng.uniform(-200.0, 200.0, (n, 3)),  # mm/s
        "K": K,
        "dt": np.full(n, 1e-3),
        # directions of random length 1e-3 .. 1e3 (the ratios normalise u themselves)
        "u": rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3, 3, (n, 1)),
    }


REF_KINDS = ("none", "near", "other branch", "anywhere")


def machine_inputs(geo, p, seed: int, spill: float) -> dict:
    """The whole machine's arguments at the poses p (drawn from a generator of their own, so the
    parallel kernels' points stay as they were): wrist angles within their limits widened by
    ``spill``, the target T = tool_pose(p, theta), and a ref of one of four kinds in turn: none
    (NULL), near the generating angles (give or take a turn), near the other branch, anywhere
    within the limits widened by 1 rad (the legs' entries are finite numbers tool_ik ignores)."""
    nm = NumpyMachine(geo)
    n = len(p)
    rng = np.random.default_rng(seed + 12)
    out = {}
    if nm.n:
        lo, hi = nm.limits[:, 0], nm.limits[:, 1]
        w = (hi - lo) * spill
        theta = rng.uniform(lo - w, hi + w, (n, nm.n))
        out["theta"] = theta
        out["T"] = nm.tool_pose(p, theta)
        branches = nm.tool_ik_branches(out["T"])["theta"]  # (n, 2, nw) principal
        gen = np.argmin(
            np.sum(
                np.abs(np.cos(branches) - np.cos(theta)[:, None]) + np.abs(np.sin(branches) - np.sin(theta)[:, None]),
                -1,
            ),
            -1,
        )
        other = branches[np.arange(n), 1 - gen]
        kind = np.arange(n) % len(REF_KINDS)
        near = theta + rng.normal(0.0, 0.05, theta.shape) + 2 * np.pi * rng.integers(-1, 2, theta.shape)
        angles = np.where(
            (kind == 1)[:, None],
            near,
            np.where(
                (kind == 2)[:, None],
                other + rng.normal(0.0, 0.05, theta.shape),
                rng.uniform(lo - 1.0, hi + 1.0, theta.shape),
            ),
        )
        out["ref"] = np.concatenate([rng.uniform(500.0, 2000.0, (n, 3)), angles], -1)
        out["ref_none"] = kind == 0
        out |= world_inputs(nm.n, n, seed)
    else:
        out["T"] = nm.tool_pose(p)
    return out


def _rotation_deg(angles) -> np.ndarray:
    """Rz(C) Ry(B) Rx(A) of angles (..., 3) in degrees (test data for world_angles)."""
    a, b, c = (np.radians(angles[..., i]) for i in range(3))
    sa, ca, sb, cb, sc, cc = np.sin(a), np.cos(a), np.sin(b), np.cos(b), np.sin(c), np.cos(c)
    rows = [
        [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
        [-sb, cb * sa, cb * ca],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def world_inputs(axes: int, n: int, seed: int) -> dict:
    """The world-angle kernels' arguments (their own generator): ``angles`` over several turns;
    ``R`` the rotation of random angles, one in eight at the degenerate pose (a wrist's B = -+90,
    a head's A = -+90); ``prev`` of one of four kinds in turn: none (NULL), near the generating
    angles give or take turns, near the other solution, anywhere."""
    rng = np.random.default_rng(seed + 13)
    angles = rng.uniform(-400.0, 400.0, (n, axes))
    gen = np.column_stack([rng.uniform(-180.0, 180.0, n), rng.uniform(-90.0, 90.0, n), rng.uniform(-180.0, 180.0, n)])
    if axes == 2:
        gen[:, [0, 1]] = gen[:, [1, 0]] * [1.0, 2.0]  # a head: A within -+90, B within -+180
        gen[:, 2] = 0.0
    degenerate = np.arange(n) % 8 == 3
    gen[degenerate, 1 if axes == 3 else 0] = rng.choice([-90.0, 90.0], int(degenerate.sum()))
    R = _rotation_deg(gen).reshape(n, 9)
    other = (
        np.column_stack([gen[:, 0] + 180.0, 180.0 - gen[:, 1], gen[:, 2] + 180.0])
        if axes == 3
        else np.column_stack([180.0 - gen[:, 0], gen[:, 1] + 180.0])
    )
    kind = np.arange(n) % len(REF_KINDS)
    turns = 360.0 * rng.integers(-2, 3, (n, axes))
    near = gen[:, :axes] + rng.normal(0.0, 3.0, (n, axes)) + turns
    prev = np.where(
        (kind == 1)[:, None],
        near,
        np.where(
            (kind == 2)[:, None], other + rng.normal(0.0, 3.0, (n, axes)) + turns, rng.uniform(-720.0, 720.0, (n, axes))
        ),
    )
    return {"angles": angles, "R": R, "prev": prev, "prev_none": kind == 0}


def dynamics_inputs(geo, p, theta, seed: int) -> dict:
    """The dynamics kernels' arguments at the poses p and wrist angles theta (from a generator of
    their own): rates up to 500 mm/s and 2 rad/s, accelerations up to 5 m/s^2 and 20 rad/s^2, efforts
    up to 3 kN and 30 N m; the legs' rates up to 500 mm/s and accelerations up to 5 m/s^2 (p_motion)."""
    rng = np.random.default_rng(seed + 20)
    n, nw = len(p), len(geo.wrist or ())
    s = np.concatenate([p, theta if nw else np.zeros((n, 0))], -1)

    def draw(legs, wrist):
        return np.concatenate([rng.uniform(-legs, legs, (n, 3)), rng.uniform(-wrist, wrist, (n, nw))], -1)

    return {
        "s": s,
        "s_dot": draw(500.0, 2.0),
        "s_ddot": draw(5000.0, 20.0),
        "tau_dynamics": draw(3000.0, 30.0),
        "q_dot": rng.uniform(-500.0, 500.0, (n, 3)),
        "q_ddot": rng.uniform(-5000.0, 5000.0, (n, 3)),
    }


# arguments drawn relative to the pose's leg lengths rather than on their own
DERIVED = {
    "qd": lambda inputs, i, ik_q: ik_q[i] + inputs["qd_offset"][i],
    "ref": lambda inputs, i, ik_q: None if inputs["ref_none"][i] else inputs["ref"][i],
    "prev": lambda inputs, i, ik_q: None if inputs["prev_none"][i] else inputs["prev"][i],
}
# an argument whose name means another thing in one kernel: (kernel, argument) -> input
RENAMED = {("forward_dynamics", "tau"): "tau_dynamics"}


def kernel_inputs(k: Kernel, inputs: dict, i: int, ik_q) -> dict:
    """The arguments of kernel ``k`` at test point ``i``, flat as the C API takes them (None for an
    optional argument left out: NULL)."""
    out = {}
    for a in k.inputs:
        key = RENAMED.get((k.name, a.name), a.name)
        v = DERIVED[key](inputs, i, ik_q) if key in DERIVED else inputs[key][i]
        out[a.name] = None if v is None else np.reshape(v, a.size) if a.shape else v
    return out
