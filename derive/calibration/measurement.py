"""The measurement model of the calibration: encoder readings and a tracked target, as CasADi.

Parameters theta (21 numbers, mm), in this order::

    a1x a1y a1z a2x a2y a2z a3x a3y a3z     base points a_i (frame 0)
    b1x b1y b1z b2x b2y b2z b3x b3y b3z     platform points b_i (frame 3)
    o1 o2 o3                                encoder zero offsets

For a pose p (the position of O_3 in frame 0, mm) the model gives

    reading_i(p; theta) = |p + R(p) b_i - a_i| - o_i          (what encoder i shows)
    m(p; t)             = p + R(p) t                           (where the target t, given in frame 3, is)

Nothing is retyped: |p + R b_i - a_i| is the generated ``ik_p`` kernel built with the six
attachment points as inputs (:func:`derive.autodiff.sx.geometry_functions`, kind ``"points"``),
and R(p) is :attr:`derive.model.parallel.Model.R` with x replaced by :attr:`derive.model.parallel.Model.x_of_p`
(trig-free in p), translated node by node into SX (:func:`derive.casadi_model.matrix_to_sx`).
Every derivative below is CasADi's automatic differentiation of those expressions.

The residual (see :mod:`derive.calibration` for why this one): for pose k with readings q_k and
measured target position m_k,

    e_k(theta) = m_k - m(p_k(theta); t),     p_k(theta) solving reading(p; theta) = q_k,

the direct kinematics of the parameterised model, solved by Newton per pose.  Its derivative
follows from the implicit function theorem: with Jq = d reading / dp (= J^-1, the inverse
Jacobian) and Jth = d reading / d theta,

    dp_k/dtheta = -Jq^-1 Jth,      de_k/dtheta = (dm/dp) Jq^-1 Jth.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..autodiff import sx as casadi_export
from ..autodiff.sx import matrix_to_sx
from ..conventions.tolerances import CALIBRATION_POSE_TOL
from ..geometry import Geometry
from ..model import parallel as M

N_PARAMS = 21
NAMES = tuple(
    [f"a{i}{c}" for i in (1, 2, 3) for c in "xyz"] + [f"b{i}{c}" for i in (1, 2, 3) for c in "xyz"] + ["o1", "o2", "o3"]
)
DK_MAX_ITER = 50


def theta_of(geo: Geometry) -> np.ndarray:
    """The 21 parameters of a geometry."""
    return np.concatenate([np.ravel(geo.base_points), np.ravel(geo.platform_points), np.asarray(geo.leg_offsets)])


def split(theta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(base 3x3, platform 3x3, offsets 3): row i of base/platform is a_i / b_i."""
    theta = np.asarray(theta, dtype=float)
    return theta[:9].reshape(3, 3), theta[9:18].reshape(3, 3), theta[18:21].copy()


def _rows(v):
    return ca.vertcat(*[ca.horzcat(v[3 * i], v[3 * i + 1], v[3 * i + 2]) for i in range(3)])


@lru_cache(maxsize=4)
def _functions(name: str, geo: Geometry):
    """pose(p, theta, t) -> (reading, d reading/dp, d reading/dtheta, m, dm/dp) as one SX function."""
    ik_p = casadi_export.geometry_functions(geo, "points", ("ik_p",))["ik_p"]
    p, theta, t = ca.SX.sym("p", 3), ca.SX.sym("theta", N_PARAMS), ca.SX.sym("t", 3)
    reading = ik_p(p, _rows(theta[0:9]), _rows(theta[9:18])) - theta[18:21]
    sym = M.Model((), ())
    R_x = sym.R  # R(alpha, beta), eq. (3)
    x_p = sym.x_of_p  # x(p)
    R_p = R_x.subs(dict(zip(M.X, x_p)), simultaneous=True)
    R = matrix_to_sx(R_p, {M.px: p[0], M.py: p[1], M.pz: p[2]})
    m = p + ca.mtimes(R, t)
    pose = ca.Function(
        "calibration_pose",
        [p, theta, t],
        [reading, ca.jacobian(reading, p), ca.jacobian(reading, theta), m, ca.jacobian(m, p)],
        ["p", "theta", "t"],
        ["reading", "dreading_dp", "dreading_dtheta", "m", "dm_dp"],
    )
    return pose


class MeasurementModel:
    """The measurement model of one nominal geometry, evaluated over many poses at once."""

    def __init__(self, geo: Geometry):
        self.geo = geo
        self.pose = _functions(geo.name, geo)
        self._maps = {}

    def _map(self, n: int):
        if n not in self._maps:
            self._maps[n] = self.pose.map(n)
        return self._maps[n]

    def evaluate(self, P, theta, t) -> dict:
        """All outputs at the poses P (n, 3): reading (n, 3), Jq (n, 3, 3), Jth (n, 3, 21),
        m (n, 3), dm_dp (n, 3, 3)."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        n = len(P)
        out = self._map(n)(P.T, np.asarray(theta, dtype=float), np.asarray(t, dtype=float))
        reading, jq, jth, m, dm = (np.array(o) for o in out)

        def blocks(a, cols):
            return a.reshape(3, n, cols).transpose(1, 0, 2)

        return {
            "reading": reading.T,
            "Jq": blocks(jq, 3),
            "Jth": blocks(jth, N_PARAMS),
            "m": m.T,
            "dm_dp": blocks(dm, 3),
        }

    def readings(self, P, theta) -> np.ndarray:
        return self.evaluate(P, theta, np.zeros(3))["reading"]

    def target(self, P, t) -> np.ndarray:
        return self.evaluate(P, theta_of(self.geo), t)["m"]

    # -- inverse problems by Newton, vectorised over poses -----------------------------------------

    def direct(self, q, theta, seeds, tol: float = CALIBRATION_POSE_TOL, max_iter: int = DK_MAX_ITER):
        """p solving reading(p; theta) = q per pose (rows), by Newton from ``seeds``, with step
        halving when the residual does not decrease.  Returns (p, converged mask)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        p = np.array(np.atleast_2d(seeds), dtype=float)
        ev = self.evaluate(p, theta, np.zeros(3))
        res = ev["reading"] - q
        err = np.max(np.abs(res), axis=1)
        done = err <= tol
        for _ in range(max_iter):
            idx = np.flatnonzero(~done & np.isfinite(err))
            if idx.size == 0:
                break
            with np.errstate(all="ignore"):
                try:
                    step = np.linalg.solve(ev["Jq"][idx], res[idx][:, :, None])[:, :, 0]
                except np.linalg.LinAlgError:
                    step = np.stack([np.linalg.lstsq(J, r, rcond=None)[0] for J, r in zip(ev["Jq"][idx], res[idx])])
            lam = np.ones(idx.size)
            accepted = np.zeros(idx.size, dtype=bool)
            for _h in range(30):
                todo = np.flatnonzero(~accepted)
                if todo.size == 0:
                    break
                trial = p[idx[todo]] - lam[todo, None] * step[todo]
                et = self.evaluate(trial, theta, np.zeros(3))
                rt = et["reading"] - q[idx[todo]]
                errt = np.max(np.abs(rt), axis=1)
                ok = np.isfinite(errt) & (np.sum(rt * rt, axis=1) < np.sum(res[idx[todo]] ** 2, axis=1))
                k = idx[todo[ok]]
                p[k], res[k], err[k] = trial[ok], rt[ok], errt[ok]
                ev["Jq"][k] = et["Jq"][ok]
                accepted[todo[ok]] = True
                lam[todo[~ok]] *= 0.5
            stuck = idx[~accepted]
            err[stuck] = np.nan  # no decrease along the Newton direction: give up on these
            done = err <= tol
        return p, np.asarray(err <= tol)

    def inverse_target(self, m, t, tol: float = 1e-10, max_iter: int = DK_MAX_ITER):
        """p with p + R(p) t = m per row, by Newton from the closed-form radius along m.
        Returns (p, converged mask)."""
        m = np.atleast_2d(np.asarray(m, dtype=float))
        t = np.asarray(t, dtype=float)
        theta = theta_of(self.geo)
        norm = np.linalg.norm(m, axis=1)
        with np.errstate(all="ignore"):
            # |m| = |t + r e_z| gives r exactly; the direction of m is a first guess of p's
            r = -t[2] + np.sqrt(np.maximum(t[2] ** 2 - t @ t + norm**2, 0.0))
            p = m * (r / norm)[:, None]
        ok = np.zeros(len(m), dtype=bool)
        for _ in range(max_iter):
            ev = self.evaluate(p, theta, t)
            res = ev["m"] - m
            ok = np.max(np.abs(res), axis=1) <= tol
            if ok.all() or not np.isfinite(res).all():
                break
            with np.errstate(all="ignore"):
                p = p - np.linalg.solve(ev["dm_dp"], res[:, :, None])[:, :, 0]
        ok = ok & np.all(np.isfinite(p), axis=1)
        return p, ok


@dataclass
class Data:
    """Measured poses: encoder readings q (n, 3) and target positions m (n, 3), mm; target t in frame 3."""

    q: np.ndarray
    m: np.ndarray
    t: np.ndarray
    source: str = ""
    lines: np.ndarray | None = None  # the CSV line of each pose, for messages

    def __len__(self) -> int:
        return len(self.q)

    def line(self, k: int) -> int:
        return int(self.lines[k]) if self.lines is not None else k + 2

    def subset(self, idx) -> Data:
        return Data(self.q[idx], self.m[idx], self.t, self.source, None if self.lines is None else self.lines[idx])


def residuals(model: MeasurementModel, data: Data, theta, seeds, jacobian: bool = True):
    """e (n, 3) = m_measured - m(p(q; theta)); its Jacobian (n, 3, 21) by the implicit function
    theorem; the solved poses p (n, 3) and the converged mask."""
    p, ok = model.direct(data.q, theta, seeds)
    ev = model.evaluate(p, theta, data.t)
    e = data.m - ev["m"]
    if not jacobian:
        return e, None, p, ok
    jac = ev["dm_dp"] @ np.linalg.solve(ev["Jq"], ev["Jth"])
    return e, jac, p, ok
