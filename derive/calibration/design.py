"""`--suggest N`: poses that make the identification well conditioned.

Candidates: a grid over the workspace box, inset by INSET of each range from the bounds (so that
a commanded pose is inside the box of the machine as built, which differs from the drawing by a
fraction of a millimetre): GRID = 5 radii x 9 alpha x 9 beta values (405 poses).  For each
candidate c the block B_c = J_c D^-1 (3 x 21) is the residual Jacobian at the nominal
parameters, J_c, with the columns scaled by D, the column norms over all candidates (one fixed
scaling, so that the criterion compares sets); the information of a set is M = sum B_c^T B_c.

Greedy selection without repeats: while M is singular (fewer than 7 poses: each leg has 7
parameters and one reading per pose), the candidate that most increases log det(M + eps I);
then the one that most increases the smallest eigenvalue of M (E-optimal: the smallest singular
value of the stacked, scaled Jacobian).  Then exchange passes: a selected pose is replaced by an
unselected candidate whenever that raises the smallest eigenvalue, until a pass changes nothing
(at most EXCHANGE_PASSES).
"""

from __future__ import annotations

import numpy as np

from . import measurement as ms

GRID = (5, 9, 9)
INSET = 0.02
EXCHANGE_PASSES = 3


def candidates(geo, grid=GRID, inset: float = INSET) -> np.ndarray:
    def span(lo, hi, n):
        w = (hi - lo) * inset
        return np.linspace(lo + w, hi - w, n)

    r, al, be = np.meshgrid(
        span(*geo.r_range, grid[0]), span(*geo.alpha_range, grid[1]), span(*geo.beta_range, grid[2]), indexing="ij"
    )
    r, al, be = r.ravel(), al.ravel(), be.ravel()
    return np.stack([r * np.sin(al) * np.cos(be), r * np.sin(be), r * np.cos(al) * np.cos(be)], axis=1)


def blocks(model: ms.MeasurementModel, P: np.ndarray, t) -> np.ndarray:
    """J_k (n, 3, 21): the residual Jacobian at the nominal parameters at exact poses P."""
    theta = ms.theta_of(model.geo)
    ev = model.evaluate(P, theta, t)
    return ev["dm_dp"] @ np.linalg.solve(ev["Jq"], ev["Jth"])


def _lambda_min(M):
    return np.linalg.eigvalsh(M)[..., 0]


def suggest(model: ms.MeasurementModel, n: int, t) -> tuple[np.ndarray, dict]:
    """n poses (n, 3) from the candidate grid, and a summary of the design."""
    P = candidates(model.geo)
    J = blocks(model, P, t)
    D = np.linalg.norm(J.reshape(-1, ms.N_PARAMS), axis=0) / np.sqrt(len(P))
    B = J / D
    G = np.einsum("cki,ckj->cij", B, B)  # each candidate's information (c, 21, 21)
    eps = 1e-9 * float(np.trace(G.sum(axis=0))) / ms.N_PARAMS / len(P)
    chosen: list[int] = []
    M = np.zeros((ms.N_PARAMS, ms.N_PARAMS))
    free = np.ones(len(P), dtype=bool)
    for _ in range(min(n, len(P))):
        trial = M[None] + G
        # the log-determinant while fewer poses than would make it finite, then the smallest eigenvalue
        score = np.linalg.slogdet(trial + eps * np.eye(ms.N_PARAMS))[1] if len(chosen) < 7 else _lambda_min(trial)
        score[~free] = -np.inf
        c = int(np.argmax(score))
        chosen.append(c)
        free[c] = False
        M = M + G[c]
    best = _lambda_min(M)
    for _ in range(EXCHANGE_PASSES):
        changed = False
        for slot in range(len(chosen)):
            base = M - G[chosen[slot]]
            score = _lambda_min(base[None] + G)
            score[~free] = -np.inf
            c = int(np.argmax(score))
            if score[c] > best * (1 + 1e-9):
                free[chosen[slot]], free[c] = True, False
                chosen[slot] = c
                M, best, changed = base + G[c], float(score[c]), True
        if not changed:
            break
    return P[chosen], {"candidates": len(P), "grid": list(GRID), "inset": INSET, "smallest_eigenvalue": float(best)}
