"""The parameter covariance after a least-squares solve, written once for every estimator.

At the minimum of ``f = 0.5 ||r||^2`` over n parameters from m residuals with independent noise of
variance sigma^2 per residual, the first-order covariance of the estimate is

    Cov = sigma^2 (J^T J)^-1,        sigma^2 = 2 f / (m - n) = ||r||^2 / (m - n)

with sigma^2 estimated from the residuals with the m - n degrees of freedom (unbiased for a linear
model), or known beforehand (residuals already whitened by the noise model: sigma^2 = 1).

The inverse is taken in the Jacobi scaling ``A = D As D``, ``D = diag(A)^(1/2)``:
``A^-1 = D^-1 As^-1 D^-1``, where ``As`` has a unit diagonal, so that parameters of every magnitude
(pixels, radians, millimetres) are treated alike; a scaled condition number above
:data:`COND_LIMIT` means a parameter (combination) the data do not determine, and raises
:class:`SingularNormalMatrix` instead of returning round-off.

:func:`covariance_after_solve` takes either a dense Jacobian (the hand-eye methods) or the arrow
normal equations of the block-sparse solver (Stage 1's bundle adjustment), whose global block is
inverted through the Schur complement ``S = U - sum_b W_b V_b^-1 W_b^T`` in O(n_blocks):

    (J^T J)^-1 = [ S^-1                    -S^-1 W V^-1                      ]
                 [ -V^-1 W^T S^-1           V^-1 + V^-1 W^T S^-1 W V^-1      ]

This module imports nothing of rigcal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["COND_LIMIT", "SingularNormalMatrix", "Covariance", "residual_variance", "scaled_inverse",
           "covariance_from_normal_equations", "covariance_from_jacobian", "covariance_after_solve"]

#: scaled condition number of J^T J beyond which a parameter counts as not determined by the data
COND_LIMIT = 1e14


class SingularNormalMatrix(np.linalg.LinAlgError):
    """The normal matrix is (numerically) singular: some parameter is not observable."""


class ArrowSystem(Protocol):
    """The undamped arrow-shaped normal equations (:class:`rigcal.solve.lm.NormalEquations`)."""

    U: Array            # (Pg, Pg)
    V: Array            # (nb, B, B)
    W: Array            # (nb, Pg, B)
    cost: float         # 0.5 ||r||^2
    n_residuals: int    # m


@dataclass
class Covariance:
    """Parameter covariance ``sigma^2 (J^T J)^-1``: the global block and each station's diagonal block.

    A dense problem has only a global block (``block_cov`` (0, 0, 0), ``global_block_cov`` (0, n, 0)).
    ``dof`` is m - n when ``sigma2`` was estimated from the residuals, None when it was given.
    """

    sigma2: float                 # residual variance per component used for the scaling
    global_cov: Array             # (Pg, Pg)
    block_cov: Array              # (nb, B, B)
    global_block_cov: Array       # (nb, Pg, B)  cross-covariance of the global block with each station
    dof: int | None = None

    @property
    def global_std(self) -> Array:
        return np.sqrt(np.clip(np.diag(self.global_cov), 0.0, None))

    @property
    def block_std(self) -> Array:
        return np.sqrt(np.clip(np.einsum("bii->bi", self.block_cov), 0.0, None))


def residual_variance(cost: float, n_residuals: int, n_parameters: int) -> float:
    """``sigma^2 = 2 cost / (m - n)``, the per-residual noise variance with m - n degrees of freedom.

    ``cost`` is ``0.5 ||r||^2`` at the solution; with m <= n (no redundancy) the divisor is 1.
    """
    return 2.0 * float(cost) / max(int(n_residuals) - int(n_parameters), 1)


def scaled_inverse(A: Array, *, cond_limit: float = COND_LIMIT) -> Array:
    """``A^-1`` of a symmetric positive (semi-)definite (n, n) matrix, in the Jacobi scaling.

    ``A = D As D`` with ``D = diag(A)^(1/2)``; ``A^-1 = D^-1 As^-1 D^-1``.  Raises
    :class:`SingularNormalMatrix` when ``cond(As) > cond_limit`` (inv() of a numerically singular
    matrix returns garbage, not an error).  An empty matrix gives an empty inverse.
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"scaled_inverse needs a square matrix, got shape {A.shape}")
    if A.size == 0:
        return np.zeros((0, 0))
    d = np.sqrt(np.maximum(np.diag(A), 1e-300))
    dd = np.outer(d, d)
    As = A / dd
    if not np.all(np.isfinite(As)) or np.linalg.cond(As) > cond_limit:
        raise SingularNormalMatrix("singular normal matrix")
    return np.linalg.inv(As) / dd


def covariance_from_normal_equations(ne: ArrowSystem, sigma2: float) -> Covariance:
    """Blocks of ``sigma2 * (J^T J)^-1`` from the undamped arrow matrix, in O(n_blocks).

    With S = U - W V^-1 W^T the inverse has blocks ``S^-1`` (global), ``-S^-1 W_b V_b^-1`` (cross) and
    ``V_b^-1 + V_b^-1 W_b^T S^-1 W_b V_b^-1`` (station b).  ``S^-1`` is the scaled inverse; a
    singular S (an unobservable global parameter) raises :class:`SingularNormalMatrix`, a singular
    station block ``np.linalg.LinAlgError``.
    """
    Vinv = np.linalg.inv(ne.V)
    WVinv = ne.W @ Vinv
    S = ne.U - np.einsum("bij,bkj->ik", WVinv, ne.W)
    Sinv = scaled_inverse(S)
    cross = -np.einsum("ij,bjk->bik", Sinv, WVinv)                      # (nb, Pg, B)
    blocks = Vinv - np.einsum("bji,bjk->bik", WVinv, cross)             # V^-1 + V^-1 W^T S^-1 W V^-1
    return Covariance(sigma2, sigma2 * Sinv, sigma2 * blocks, sigma2 * cross)


def covariance_from_jacobian(J: Array, sigma2: float = 1.0) -> Array:
    """``sigma2 * (J^T J)^-1`` (n, n) of a dense (m, n) Jacobian; raises :class:`SingularNormalMatrix`."""
    return sigma2 * scaled_inverse(J.T @ J)


def covariance_after_solve(system: Array | ArrowSystem, residuals: Array | None = None, *,
                           sigma2: float | None = None) -> Covariance:
    """The covariance ``sigma^2 (J^T J)^-1`` at the solution of a least-squares solve.

    ``system`` is either the dense Jacobian (m, n) at the solution, with ``residuals`` (m,) there,
    or the undamped, unweighted normal equations of the block-sparse solver
    (:func:`rigcal.solve.lm.levenberg_marquardt` returns them), which carry the cost and m.
    ``sigma2`` None estimates it from the residuals (:func:`residual_variance`, m - n degrees of
    freedom); give it when the residuals are already whitened (``sigma2=1``).
    Raises :class:`SingularNormalMatrix` when a parameter is not determined.
    """
    if isinstance(system, np.ndarray):
        J = system
        if J.ndim != 2:
            raise ValueError(f"the Jacobian must be (m, n), got shape {J.shape}")
        m, n = J.shape
        dof = None
        if sigma2 is None:
            if residuals is None:
                raise ValueError("the residuals are needed to estimate sigma^2")
            r = np.asarray(residuals, dtype=float).ravel()
            if r.size != m:
                raise ValueError(f"{r.size} residuals for a Jacobian of {m} rows")
            sigma2, dof = residual_variance(0.5 * float(r @ r), m, n), m - n
        return Covariance(float(sigma2), covariance_from_jacobian(J, float(sigma2)), np.zeros((0, 0, 0)),
                          np.zeros((0, n, 0)), dof)
    ne = system
    n = ne.U.shape[0] + ne.V.shape[0] * ne.V.shape[1]
    dof = None
    if sigma2 is None:
        sigma2, dof = residual_variance(ne.cost, ne.n_residuals, n), ne.n_residuals - n
    cov = covariance_from_normal_equations(ne, float(sigma2))
    cov.dof = dof
    return cov
