"""Identification and the nonlinear least-squares solve.

Identifiability.  J (3n x 21) is the Jacobian of the residuals at the nominal parameters over the
data's poses.  Its columns are scaled to unit 2-norm (J_s = J D^-1, D = diag of the column
norms): all 21 parameters are lengths in mm, but their columns differ in size by a factor of ~15
(an offset moves every pose by ~1 mm per mm, a platform point's in-plane coordinates by a few
tenths), and equilibrated columns make the condition number within sqrt(21) of the best any
diagonal scaling can reach (van der Sluis), so that small singular values mean near-dependence
and not merely small columns.  With J_s = U S V^T, the combinations v_j with
s_j < TAU * s_1 are taken as not identified and kept at their nominal values; the solve moves
theta only in the span of the others: theta = theta_0 + D^-1 V_k z.

TAU = 3e-3.  Below it a combination's estimate is amplified more than 1/TAU = 333 times beyond
the best-determined one.  The spectrum of this structure has a gap: the three combinations
"platform point i along the radial link, with encoder offset i" lie at s_j / s_1 = 2.5e-4 to
1.8e-3 and every other combination at >= 5.5e-3 (measured for the HP1 and
tests/geometries/skewed.toml, 21 to 200 random workspace poses, 100 sets each, and the poses of
`--suggest`), and TAU sits in that gap, so that the verdict does not flip from one data set to
the next (see docs/calibration.md).  Exact degeneracies (pose sets on a line or in a plane)
give s_j / s_1 ~ 1e-16 and are always below it.

Solve.  Levenberg-Marquardt on z (Nielsen's damping update), with CasADi's AD Jacobian through
the implicit function theorem (derive.calibration.measurement.residuals); it stops when a step
changes theta by less than 1e-10 mm or the cost by less than 1e-15 relatively.

Outliers.  After a fit, sigma is estimated robustly from the median residual norm (for
isotropic Gaussian noise of standard deviation sigma per coordinate, |e| / sigma follows a
chi distribution with 3 degrees of freedom, median 1.5382; times sqrt(3n / (3n - k)) for the
degrees of freedom the fit takes); poses with |e_k| > K_OUTLIER sigma,
K_OUTLIER = 5 (probability 1.5e-5 per pose under the noise model, so 60 clean poses raise a
false flag with probability 1e-3) are flagged and the fit is repeated without them, until the
flags do not change.

Uncertainty.  sigma^2 = RSS / (3 n - k) over the poses used; Cov(theta) = sigma^2 S (Jz^T Jz)^-1 S^T
with S = D^-1 V_k and Jz = J S at the solution: the covariance with the unidentified
combinations held at their nominal values (their own uncertainty is not in the data).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import measurement as ms

TAU = 3e-3
K_OUTLIER = 5.0
CHI3_MEDIAN = 1.5381722544550522  # median of the chi distribution with 3 degrees of freedom
SIGMA_FLOOR = 1e-9  # mm: noise-free data do not flag rounding as outliers
FOLDS = 5
MAX_ITER = 100


@dataclass
class Identification:
    singular_values: np.ndarray  # of J_s, descending (absolute; divide by [0] for relative)
    V: np.ndarray  # rows: right singular vectors (scaled coordinates)
    scale: np.ndarray  # D: column norms of J
    k: int  # identified combinations
    basis: np.ndarray  # S = D^-1 V_k^T, 21 x k

    @property
    def relative(self) -> np.ndarray:
        return self.singular_values / self.singular_values[0]

    @property
    def condition_all(self) -> float:
        s = self.singular_values
        return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")

    @property
    def condition_identified(self) -> float:
        return float(self.singular_values[0] / self.singular_values[self.k - 1])

    def direction(self, j: int) -> np.ndarray:
        """Combination j as a change of the 21 parameters (mm), largest entry 1."""
        w = self.V[j] / self.scale
        w = w / w[np.argmax(np.abs(w))]
        return w

    def unidentified(self) -> list[int]:
        return list(range(self.k, len(self.singular_values)))


def identify(jac: np.ndarray, tau: float = TAU) -> Identification:
    J = jac.reshape(-1, ms.N_PARAMS)
    D = np.linalg.norm(J, axis=0)
    D = np.where(D > 0, D, 1.0)
    _, S, Vt = np.linalg.svd(J / D, full_matrices=False)
    if len(S) < ms.N_PARAMS:  # fewer equations than parameters: the rest is null
        S = np.concatenate([S, np.zeros(ms.N_PARAMS - len(S))])
        _, _, Vt = np.linalg.svd(np.vstack([J / D, np.zeros((ms.N_PARAMS - J.shape[0], ms.N_PARAMS))]))
    k = int(np.sum(tau * S[0] < S)) if S[0] > 0 else 0
    return Identification(S, Vt, D, k, (Vt[:k] / D).T)


@dataclass
class Fit:
    theta: np.ndarray
    residuals: np.ndarray  # (n, 3) at theta
    poses: np.ndarray  # (n, 3) solved p
    iterations: int
    converged: bool
    cost_history: list = field(default_factory=list)


class DirectKinematicsFailed(RuntimeError):
    pass


def fit(model: ms.MeasurementModel, data: ms.Data, theta0: np.ndarray, basis: np.ndarray, seeds: np.ndarray) -> Fit:
    """Levenberg-Marquardt in theta = theta0 + basis z."""
    theta = np.array(theta0, dtype=float)
    e, J, p, ok = ms.residuals(model, data, theta, seeds)
    if not ok.all():
        raise DirectKinematicsFailed(f"direct kinematics failed at poses {np.flatnonzero(~ok).tolist()}")
    cost = float(np.sum(e * e))
    history = [cost]
    k = basis.shape[1]
    if k == 0:
        return Fit(theta, e, p, 0, True, history)
    lam, nu = None, 2.0
    converged = False
    it = 0
    for it in range(1, MAX_ITER + 1):  # noqa: B007  (the iterations done, read after the loop)
        Jz = J.reshape(-1, ms.N_PARAMS) @ basis
        g = Jz.T @ e.ravel()
        H = Jz.T @ Jz
        if lam is None:
            lam = 1e-6 * float(np.max(np.diag(H)))
        step_ok = False
        while not step_ok:
            dz = -np.linalg.solve(H + lam * np.diag(np.diag(H)), g)
            trial = theta + basis @ dz
            et, Jt, pt, okt = ms.residuals(model, data, trial, p)
            ct = float(np.sum(et * et)) if okt.all() else np.inf
            predicted = -(2 * g @ dz + dz @ H @ dz)
            if ct < cost:
                rho = (cost - ct) / predicted if predicted > 0 else 1.0
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                step_ok = True
            else:
                lam *= nu
                nu *= 2.0
                if lam > 1e20:
                    break
        if not step_ok:
            converged = True  # no decrease possible: at the minimum to rounding
            break
        change = float(np.max(np.abs(trial - theta)))
        rel = (cost - ct) / max(cost, 1e-300)
        theta, e, J, p, cost = trial, et, Jt, pt, ct
        history.append(cost)
        if change < 1e-10 or rel < 1e-15:
            converged = True
            break
    return Fit(theta, e, p, it, converged, history)


def covariance(jac: np.ndarray, basis: np.ndarray, sigma: float) -> np.ndarray:
    Jz = jac.reshape(-1, ms.N_PARAMS) @ basis
    if basis.shape[1] == 0:
        return np.zeros((ms.N_PARAMS, ms.N_PARAMS))
    cz = np.linalg.inv(Jz.T @ Jz) * sigma * sigma
    return basis @ cz @ basis.T


def robust_sigma(e: np.ndarray, k: int) -> float:
    """sigma per coordinate from the median residual norm of a fit with k parameters: the chi-3
    median, and the fitted residuals' loss of 3 n - k degrees of freedom out of 3 n."""
    n3 = 3 * len(e)
    dof = math.sqrt(n3 / (n3 - k)) if n3 > k else 1.0
    return max(float(np.median(np.linalg.norm(e, axis=1))) / CHI3_MEDIAN * dof, SIGMA_FLOOR)


def rms(e: np.ndarray) -> float:
    """Root mean square of the residual norms |e_k| (mm): per coordinate it is this / sqrt(3)."""
    e = np.atleast_2d(e)
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1)))) if len(e) else float("nan")


def max_norm(e: np.ndarray) -> float:
    e = np.atleast_2d(e)
    return float(np.max(np.linalg.norm(e, axis=1))) if len(e) else float("nan")
