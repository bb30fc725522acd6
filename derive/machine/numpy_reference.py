"""The numpy reference implementation of tool_pose, tool_ik, tool_jacobian and tool_fk:
vectorised, with the statuses and branch rules of the C API (the package docstring's
conventions); the executable specification the generated kernels are tested against."""

from __future__ import annotations

import numpy as np

from ..geometry import Geometry, Tool, rotation_of_p, wrap, wrist_centre
from .common import (
    INVALID_INPUT,
    JINV_SINGULAR_TOL,
    OK,
    ORTHONORMAL_TOL,
    OUTSIDE_WORKSPACE,
    REACH_TOL,
    SINGULAR,
    SINGULAR_TOL,
    TWO_PI,
)


def represent(theta, ref, limits):
    """The reported value of each angle (see the module's conventions) and whether it fits its
    limits.  theta: principal values (..., n); ref: (..., n) or None; limits: (n, 2) rad."""
    rep = np.array(theta, dtype=float) if ref is None else ref + wrap(theta - ref)
    lo, hi = limits[:, 0], limits[:, 1]
    # the smallest |k| with lo <= rep + 2 pi k <= hi, when there is one
    up = np.ceil((lo - rep) / TWO_PI)  # > 0 where rep < lo
    down = np.floor((hi - rep) / TWO_PI)  # < 0 where rep > hi
    k = np.where(rep < lo, up, np.where(rep > hi, down, 0.0))
    shifted = rep + TWO_PI * k
    fits = (shifted >= lo) & (shifted <= hi)
    return np.where(fits, shifted, rep), np.all(fits, axis=-1)


def _vec(value, size, name):
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got {arr.shape}")
    return arr


def _skew(w):
    w = np.asarray(w, dtype=float)
    z = np.zeros(w.shape[:-1])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], -1),
            np.stack([w[..., 2], z, -w[..., 0]], -1),
            np.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def _rodrigues(w, c, s):
    """Rot(w, theta) for a constant unit w (3,) and arrays c, s (...)."""
    K = _skew(w)
    return np.eye(3) + s[..., None, None] * K + (1.0 - c)[..., None, None] * (K @ K)


def _sp1(w, a, b):
    """(Y, X): atan2(Y, X) turns a into b about w (arrays (..., 3), w constant), from the
    projections orthogonal to w (see subproblem1)."""
    ap = a - (a @ w)[..., None] * w
    bp = b - (b @ w)[..., None] * w
    return np.cross(ap, bp) @ w, np.sum(ap * bp, -1)


def _unit_cs(Y, X):
    n = np.hypot(X, Y)
    with np.errstate(all="ignore"):
        return np.where(n > 0, X / n, 1.0), np.where(n > 0, Y / n, 0.0)


def _mv(A, v):
    return np.einsum("...ij,...j->...i", A, v)


class NumpyMachine:
    """tool_pose, tool_ik, tool_jacobian, tool_fk in numpy, vectorised over leading dimensions,
    with the statuses and branch rules of the module's conventions.  ``parallel`` is the
    generated Python module of the parallel structure (for tool_fk's dk_newton); by default the
    committed generated module when it was made for this geometry's parallel part, else one
    rendered in memory."""

    def __init__(self, geo: Geometry, parallel=None):
        if not geo.has_machine:
            raise ValueError(f"{geo.name}: the geometry has neither [wrist] nor [tool]")
        self.geo = geo
        axes = geo.wrist or ()
        self.n = len(axes)
        self.N = 3 + self.n
        self.w = np.array([a.unit for a in axes], dtype=float).reshape(-1, 3)
        self.points = np.array([a.point for a in axes], dtype=float).reshape(-1, 3)
        self.limits = np.array([a.limits for a in axes], dtype=float).reshape(-1, 2)
        self.h = wrist_centre(axes)[0] if axes else None
        tool = geo.tool or Tool((0.0, 0.0, 0.0))
        self.t0 = np.array(tool.position, dtype=float)
        self.R0 = np.array(tool.rotation, dtype=float)
        self.a = np.array(geo.base_points, dtype=float)
        self.b = np.array(geo.platform_points, dtype=float)
        self.offsets = np.array(geo.leg_offsets, dtype=float)
        self._parallel = parallel
        if self.n:
            c = np.array([0.0, 0.0, self.h])
            self.c = c
            if self.n == 3:
                self.d = self.R0.T @ (self.t0 - c)
                self.u = self.w[2]
                e = self.w[1] - (self.w[1] @ self.w[2]) * self.w[2]
                self.e = e / np.linalg.norm(e)
                self.f = np.cross(self.w[2], self.e)
            else:
                self.u = self.R0[:, 2]
                self.ell = (self.t0 - c) @ self.u / (self.u @ self.u)

    # -- the parallel structure, independently of the generated code --------------------------

    def in_box(self, p):
        g = self.geo
        r = np.linalg.norm(p, axis=-1)
        al = np.arctan2(p[..., 0], p[..., 2])
        be = np.arctan2(p[..., 1], np.hypot(p[..., 0], p[..., 2]))
        return (
            (r >= g.r_range[0])
            & (r <= g.r_range[1])
            & (al >= g.alpha_range[0])
            & (al <= g.alpha_range[1])
            & (be >= g.beta_range[0])
            & (be <= g.beta_range[1])
        )

    def legs(self, p):
        """The legs' joint values at p as every kernel gives them: the encoder readings
        |d_i| - o_i (mm), the leg lengths when the [legs] offsets o_i are zero."""
        R = rotation_of_p(p)
        d = p[..., None, :] + np.einsum("...ij,kj->...ki", R, self.b) - self.a
        return np.linalg.norm(d, axis=-1) - self.offsets

    def omega(self, p):
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        rho2 = x * x + z * z
        rho, r2 = np.sqrt(rho2), rho2 + y * y
        zero = np.zeros_like(x)
        da = np.stack([z / rho2, zero, -x / rho2], -1)
        db = np.stack([-x * y / (r2 * rho), rho2 / (r2 * rho), -y * z / (r2 * rho)], -1)
        ey = np.array([0.0, 1.0, 0.0])
        col = np.stack([-z / rho, zero, x / rho], -1)
        return ey[:, None] * da[..., None, :] + col[..., :, None] * db[..., None, :]

    def jinv(self, p):
        """J^-1 = dq/dp: row i is d_i^T (I - [R b_i]x Omega) / q_i."""
        R = rotation_of_p(p)
        Om = self.omega(p)
        Rb = np.einsum("...ij,kj->...ki", R, self.b)
        d = p[..., None, :] + Rb - self.a
        q = np.linalg.norm(d, axis=-1)
        dRb = -_skew(Rb) @ Om[..., None, :, :]  # d(R b_i)/dp, (..., 3, 3, 3)
        return np.einsum("...ki,...kij->...kj", d, np.eye(3) + dRb) / q[..., None]

    def jacobian_parallel(self, p):
        """(J = dp/dq, singular mask) with the kernels' scale-free test on J^-1."""
        Ji = self.jinv(p)
        det = np.linalg.det(Ji)
        rows = np.prod(np.linalg.norm(Ji, axis=-1), axis=-1)
        singular = ~(np.abs(det) > JINV_SINGULAR_TOL * rows)
        with np.errstate(all="ignore"):
            J = np.linalg.inv(np.where(singular[..., None, None], np.eye(3), Ji))
        return J, singular

    # -- tool_pose -------------------------------------------------------------------------------

    def _chain(self, p, theta):
        """Frames along the chain: (P, R_tool, axis directions in frame 0, axis points in frame 0)."""
        Rc = rotation_of_p(p)
        tc = np.array(p, dtype=float)
        omegas, centres = [], []
        for j in range(self.n):
            centres.append(tc + _mv(Rc, self.points[j]))
            omegas.append(_mv(Rc, self.w[j]))
            rot = _rodrigues(self.w[j], np.cos(theta[..., j]), np.sin(theta[..., j]))
            tc = tc + _mv(Rc, self.points[j] - _mv(rot, self.points[j]))
            Rc = Rc @ rot
        return tc + _mv(Rc, self.t0), Rc @ self.R0, omegas, centres

    def _pose_args(self, p, theta):
        p = _vec(p, 3, "p")
        if self.n:
            if theta is None:
                raise ValueError(f"theta must have shape (..., {self.n})")
            theta = _vec(theta, self.n, "theta")
        else:
            theta = np.zeros(p.shape[:-1] + (0,))
        shape = np.broadcast_shapes(p.shape[:-1], theta.shape[:-1])
        p = np.broadcast_to(p, shape + (3,))
        theta = np.broadcast_to(theta, shape + (self.n,))
        with np.errstate(all="ignore"):
            invalid = ~(np.all(np.isfinite(p), -1) & np.all(np.isfinite(theta), -1)) | (
                np.hypot(p[..., 0], p[..., 2]) == 0
            )
        p = np.where(invalid[..., None], [0.0, 0.0, 1.0], p)
        theta = np.where(invalid[..., None], 0.0, theta)
        outside = ~self.in_box(p)
        if self.n:
            outside |= ~np.all((theta >= self.limits[:, 0]) & (theta <= self.limits[:, 1]), -1)
        status = np.where(invalid, INVALID_INPUT, np.where(outside, OUTSIDE_WORKSPACE, OK)).astype(np.int8)
        return p, theta, invalid, status

    def tool_pose(self, p, theta=None, return_status=False):
        """T (..., 12) = (P, R_tool row-major) of the tool for platform position p (..., 3) and wrist
        angles theta (..., n) (no theta for a rigid tool)."""
        p, theta, invalid, status = self._pose_args(p, theta)
        P, Rt, _, _ = self._chain(p, theta)
        T = np.concatenate([P, Rt.reshape(Rt.shape[:-2] + (9,))], -1)
        T[invalid] = np.nan
        return (T, status) if return_status else T

    # -- tool_jacobian -------------------------------------------------------------------------

    def tool_jacobian(self, p, theta=None, return_status=False):
        """The 6 x N Jacobian (..., 6, N): rows v (mm/s) then omega (rad/s) of the tool frame in
        frame 0, columns per unit joint rate (legs mm/s, wrist rad/s)."""
        p, theta, invalid, status = self._pose_args(p, theta)
        P, _, omegas, centres = self._chain(p, theta)
        Om = self.omega(p)
        G = np.concatenate([np.eye(3) - _skew(P - p) @ Om, Om], -2)
        J, singular = self.jacobian_parallel(p)
        cols = [G @ J] + [np.concatenate([np.cross(om, P - cj), om], -1)[..., None] for om, cj in zip(omegas, centres)]
        full = np.concatenate(cols, -1)
        status = np.where(~invalid & singular, SINGULAR, status).astype(np.int8)
        full[invalid | singular] = np.nan
        return (full, status) if return_status else full

    # -- tool_ik ---------------------------------------------------------------------------------

    def _ik_args(self, T, ref):
        T = _vec(T, 12, "T")
        shape = T.shape[:-1]
        if ref is not None:
            ref = _vec(ref, self.N, "ref")
            shape = np.broadcast_shapes(shape, ref.shape[:-1])
            ref = np.broadcast_to(ref, shape + (self.N,)).reshape(-1, self.N)
        T = np.broadcast_to(T, shape + (12,)).reshape(-1, 12)
        return T, ref, shape

    def tool_ik_branches(self, T):
        """Every regular branch, flat over T (m, 12): a dict with the platform position 'p' (m, 3),
        the legs 'q' (m, 3), 'theta' (m, 2, n) principal angles of branches + and -, the
        singularity measure 's' (m,), 'invalid' (m,) and the pieces the singular branch needs."""
        with np.errstate(all="ignore"):
            P, Rt = T[:, 0:3], T[:, 3:12].reshape(-1, 3, 3)
            invalid = ~np.all(np.isfinite(T), -1)
            Rt = np.where(invalid[:, None, None], np.eye(3), Rt)
            P = np.where(invalid[:, None], 1.0, P)
            gram = np.swapaxes(Rt, -1, -2) @ Rt - np.eye(3)
            invalid |= ~(np.max(np.abs(gram), axis=(-1, -2)) <= ORTHONORMAL_TOL) | ~(np.linalg.det(Rt) > 0)
            W = P - (_mv(Rt, self.d) if self.n == 3 else self.ell * Rt[:, :, 2])
            rho, nW = np.hypot(W[:, 0], W[:, 2]), np.linalg.norm(W, axis=-1)
            invalid |= ~(rho > 0) | ~(nW > max(self.h, 0.0))
            W = np.where(invalid[:, None], [0.0, 0.0, abs(self.h) + 1.0], W)
            nW = np.linalg.norm(W, axis=-1)
            p = W * ((nW - self.h) / nW)[:, None]
            R = rotation_of_p(W)
            w1, w2 = self.w[0], self.w[1]
            if self.n == 3:
                Qd = np.swapaxes(R, -1, -2) @ Rt @ self.R0.T
                v = _mv(Qd, self.w[2])
            else:
                Qd = None
                v = _mv(np.swapaxes(R, -1, -2), Rt[:, :, 2])
            u = self.u
            c12 = w1 @ w2
            den = 1.0 - c12 * c12
            av, bu = v @ w1, u @ w2
            a = (av - c12 * bu) / den
            b = (bu - c12 * av) / den
            x = np.linalg.norm(np.cross(w1, v), axis=-1)
            N = x * x - (bu - c12 * av) ** 2 / den  # see Machine._wrist_ik
            invalid |= ~(N >= -REACH_TOL)
            g = np.sqrt(np.maximum(N, 0.0) / den)
            s = x / np.linalg.norm(v, axis=-1)
            thetas = []
            for sign in (1.0, -1.0):
                z = a[:, None] * w1 + b[:, None] * w2 + (sign * g)[:, None] * np.cross(w1, w2)
                Y2, X2 = _sp1(w2, np.broadcast_to(u, z.shape), z)
                Y1, X1 = _sp1(w1, z, v)
                th = [np.arctan2(Y1, X1), np.arctan2(Y2, X2)]
                if self.n == 3:
                    th.append(self._theta3(_unit_cs(Y1, X1), _unit_cs(Y2, X2), Qd))
                thetas.append(np.stack(th, -1))
        return {"p": p, "q": self.legs(p), "theta": np.stack(thetas, 1), "s": s, "invalid": invalid, "v": v, "Qd": Qd}

    def _theta3(self, cs1, cs2, Qd):
        rot1 = _rodrigues(self.w[0], *cs1)
        rot2 = _rodrigues(self.w[1], *cs2)
        m = _mv(np.swapaxes(rot2, -1, -2), _mv(np.swapaxes(rot1, -1, -2), _mv(Qd, self.e)))
        return np.arctan2(m @ self.f, m @ self.e)

    def tool_ik_singular(self, sol, free):
        """The singular branch's principal angles (m, n), theta_1 = free (m,) kept as given."""
        rot1 = _rodrigues(self.w[0], np.cos(free), np.sin(free))
        v1 = _mv(np.swapaxes(rot1, -1, -2), sol["v"])
        Y2, X2 = _sp1(self.w[1], np.broadcast_to(self.u, v1.shape), v1)
        th = [free, np.arctan2(Y2, X2)]
        if self.n == 3:
            th.append(self._theta3((np.cos(free), np.sin(free)), _unit_cs(Y2, X2), sol["Qd"]))
        return np.stack(th, -1)

    def tool_ik(self, T, ref=None, return_status=False):
        """Joints (..., N) = {q1, q2, q3, theta_1 .. theta_n} for the tool pose T (..., 12), the
        branch nearest ref (..., N) or, without ref, the one with theta_2 >= 0 (the larger principal
        theta_2); see the module's conventions.  Rigid tool: joints (..., 3), ref not taken."""
        if self.n == 0:
            if ref is not None:
                raise ValueError("a rigid tool's tool_ik takes no ref (the legs are unique)")
            return self._rigid_ik(T, return_status)
        T, ref, shape = self._ik_args(T, ref)
        sol = self.tool_ik_branches(T)
        invalid = sol["invalid"]
        if ref is not None:
            invalid = invalid | ~np.all(np.isfinite(ref), -1)
            rw = np.where(np.isfinite(ref[:, 3:]), ref[:, 3:], 0.0)
        th = sol["theta"]  # (m, 2, n)
        reps, fits = [], []
        for k in range(2):
            rep, fit = represent(th[:, k], None if ref is None else rw, self.limits)
            reps.append(rep)
            fits.append(fit)
        if ref is None:
            key = [-th[:, k, 1] for k in range(2)]  # smaller is better: the larger theta_2
        else:
            key = [np.sum(wrap(th[:, k] - rw) ** 2, -1) for k in range(2)]
        # prefer a branch that fits the limits; then the key; ties: the larger principal theta_2
        take_minus = np.where(
            fits[0] != fits[1], fits[1], (key[1] < key[0]) | ((key[1] == key[0]) & (th[:, 1, 1] > th[:, 0, 1]))
        )
        theta = np.where(take_minus[:, None], reps[1], reps[0])
        fit = np.where(take_minus, fits[1], fits[0])
        # the singular branch: theta_1 kept from ref (0 without ref)
        singular = ~invalid & ~(sol["s"] > SINGULAR_TOL)
        if np.any(singular):
            free = np.zeros(len(T)) if ref is None else rw[:, 0]
            ths = self.tool_ik_singular(sol, free)
            rep, fit_s = represent(ths[:, 1:], None if ref is None else rw[:, 1:], self.limits[1:])
            rep = np.concatenate([free[:, None], rep], -1)  # theta_1 kept exactly, never shifted
            fit_s &= (free >= self.limits[0, 0]) & (free <= self.limits[0, 1])
            theta = np.where(singular[:, None], rep, theta)
            fit = np.where(singular, fit_s, fit)
        outside = ~self.in_box(sol["p"]) | ~fit
        status = np.where(
            invalid, INVALID_INPUT, np.where(singular, SINGULAR, np.where(outside, OUTSIDE_WORKSPACE, OK))
        )
        joints = np.concatenate([sol["q"], theta], -1)
        joints[invalid] = np.nan
        joints = joints.reshape(shape + (self.N,))
        status = status.astype(np.int8).reshape(shape)
        return (joints, status) if return_status else joints

    def _rigid_ik(self, T, return_status):
        T = _vec(T, 12, "T")
        shape = T.shape[:-1]
        T = T.reshape(-1, 12)
        tx, ty, tz = self.t0
        with np.errstate(all="ignore"):
            invalid = ~np.all(np.isfinite(T), -1)
            P = np.where(invalid[:, None], [0.0, 0.0, 1000.0], T[:, 0:3])
            Px, Py, Pz = P[:, 0], P[:, 1], P[:, 2]
            S = Px * Px + Py * Py + Pz * Pz - tx * tx - ty * ty
            D = Px * Px + Pz * Pz - tx * tx
            rhoP2 = Px * Px + Pz * Pz
            invalid |= ~(S >= 0) | ~(D >= 0) | ~(rhoP2 > 0)
            rS, rD = np.sqrt(np.maximum(S, 0)), np.sqrt(np.maximum(D, 0))
            L = ty * ty + S
            cands = []
            for eps in (1.0, -1.0):
                for kap in (-1.0, 1.0):
                    s = eps * rS
                    r = s - tz
                    cb = (Py * ty - kap * s * rD) / L
                    sb = (Py * s + kap * ty * rD) / L
                    u3 = cb * s - sb * ty
                    ca = (Px * tx + Pz * u3) / rhoP2
                    sa = (Px * u3 - Pz * tx) / rhoP2
                    p = np.stack([r * sa * cb, r * sb, r * ca * cb], -1)
                    phys = (r > 0) & (cb > 0) & (ca > 0)
                    cands.append((p, phys, phys & self.in_box(p)))
        # the first physical branch inside the box, else the first physical one (order: (+1, -1) first)
        p = np.full((len(T), 3), np.nan)
        chosen = np.zeros(len(T), dtype=bool)
        inside = np.zeros(len(T), dtype=bool)
        for want_box in (True, False):
            for cp, phys, box in cands:
                take = ~chosen & (box if want_box else phys)
                p = np.where(take[:, None], cp, p)
                inside |= take & box
                chosen |= take
        invalid |= ~chosen
        q = self.legs(np.where(invalid[:, None], [0.0, 0.0, 1000.0], p))
        status = np.where(invalid, INVALID_INPUT, np.where(inside, OK, OUTSIDE_WORKSPACE)).astype(np.int8)
        q[invalid] = np.nan
        q, status = q.reshape(shape + (3,)), status.reshape(shape)
        return (q, status) if return_status else q

    # -- tool_fk ---------------------------------------------------------------------------------

    @property
    def parallel(self):
        """The generated Python kernels of the parallel structure (dk_newton), as given."""
        if self._parallel is None:
            raise ValueError("tool_fk needs the generated parallel-structure kernels: NumpyMachine(geo, parallel=...)")
        return self._parallel

    def tool_fk(self, joints, p_seed=None, max_iter=None, tol=None, return_status=False):
        """dk_newton (the generated Python twin) on the legs, then tool_pose: returns T (..., 12) and
        the Newton iterations, with return_status=True also the status (dk_newton's when it did not
        give a pose, INVALID_INPUT for a bad wrist angle, else the worse of the two)."""
        joints = _vec(joints, self.N, "joints")
        par = self.parallel
        kw = {}
        if max_iter is not None:
            kw["max_iter"] = max_iter
        if tol is not None:
            kw["tol"] = tol
        p, iterations, st = par.dk_newton(joints[..., :3], p_seed, return_status=True, **kw)
        T, st_pose = self.tool_pose(p, joints[..., 3:] if self.n else None, return_status=True)
        posed = (st == OK) | (st == OUTSIDE_WORKSPACE)
        status = np.where(posed, np.maximum(st, st_pose), st).astype(np.int8)
        T = np.where(posed[..., None], T, np.nan)
        return (T, iterations, status) if return_status else (T, iterations)
