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

from rigcal.errors import InputError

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
    As = 0.5 * (As + As.T)               # symmetric to the last bit (the rounding of forming A is not)
    if not np.all(np.isfinite(As)) or np.linalg.cond(As) > cond_limit:
        raise SingularNormalMatrix("singular normal matrix")
    inv = np.linalg.inv(As)
    # inv() of a badly conditioned symmetric matrix is symmetric only to cond * eps: a covariance must be
    # exactly (a strongly correlated model such as the rational one showed 5e-5 relative asymmetry)
    return 0.5 * (inv + inv.T) / dd


def covariance_from_normal_equations(ne: ArrowSystem, sigma2: float) -> Covariance:
    """Blocks of ``sigma2 * (J^T J)^-1`` from the undamped arrow matrix, in O(n_blocks).

    With S = U - W V^-1 W^T the inverse has blocks ``S^-1`` (global), ``-S^-1 W_b V_b^-1`` (cross) and
    ``V_b^-1 + V_b^-1 W_b^T S^-1 W_b V_b^-1`` (station b).  ``S^-1`` is the scaled inverse; a
    singular S (an unobservable global parameter) raises :class:`SingularNormalMatrix`, a singular
    station block ``np.linalg.LinAlgError``.
    """
    Vinv = np.linalg.inv(ne.V)
    WVinv = ne.W @ Vinv
    S = ne.U - np.tensordot(WVinv, ne.W, axes=([0, 2], [0, 2]))       # one BLAS product, not a loop
    Sinv = scaled_inverse(S)
    cross = -(Sinv @ WVinv)                                             # (nb, Pg, B)
    blocks = Vinv - np.swapaxes(WVinv, 1, 2) @ cross                    # V^-1 + V^-1 W^T S^-1 W V^-1
    blocks = 0.5 * (blocks + np.swapaxes(blocks, 1, 2))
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


def check_covariance(C: np.ndarray, name: str = "covariance", rel_tol: float = 1e-8) -> np.ndarray:
    """Return ``C`` (P, P) as a float array after checking it can be a covariance: square, finite,
    symmetric and positive semi-definite (eigenvalues >= -``rel_tol`` times the largest, which
    leaves room for the rounding of a file). ``name`` starts the message.

    >>> check_covariance(np.diag([1.0, -0.5]))
    Traceback (most recent call last):
    ...
    rigcal.errors.InputError: covariance: diagonal entry 1 is -0.5: a variance cannot be negative
    """
    C = np.asarray(C, dtype=float)
    if C.ndim != 2 or C.shape[0] != C.shape[1]:
        raise InputError(f"{name}: must be a square matrix, got shape {C.shape}")
    if not np.all(np.isfinite(C)):
        raise InputError(f"{name}: has non-finite values")
    d = np.diag(C)
    if np.any(d < 0):
        i = int(np.flatnonzero(d < 0)[0])
        raise InputError(f"{name}: diagonal entry {i} is {d[i]:.3g}: a variance cannot be negative")
    scale = float(np.max(np.abs(C), initial=0.0))
    if scale == 0.0:
        return C
    if np.max(np.abs(C - C.T)) > 1e-6 * scale:
        raise InputError(f"{name}: is not symmetric")
    low = float(np.linalg.eigvalsh(0.5 * (C + C.T))[0])
    if low < -rel_tol * scale:
        raise InputError(f"{name}: is not positive semi-definite (smallest eigenvalue {low:.3g})")
    return C
