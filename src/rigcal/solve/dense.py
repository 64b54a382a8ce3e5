"""Levenberg–Marquardt for small dense problems (a few dozen parameters, no per-station blocks).

Hand-eye problems (12 parameters of X and Z, optionally intrinsics and pattern scale) have no
block structure worth exploiting; this is the same algorithm as :func:`rigcal.solve.lm.levenberg_marquardt`
on a dense Jacobian: Marquardt's scaled damping ``diag(J^T J)`` (Jacobi column scaling), Nielsen's
damping update (Nielsen, "Damping parameter in Marquardt's method", IMM-REP-1999-05), termination
on the relative cost change, the scaled step or the scaled gradient, else the iteration limit
(reported, never hidden).

The problem is given as three callables over an opaque *state* (for example a tuple of poses):
``linearize(state) -> (r (m,), J (m, n))``, ``residuals(state) -> r (m,)`` and
``retract(state, dx (n,)) -> state``, so rotations are updated on the manifold.

This module imports nothing of rigcal beyond :mod:`rigcal.solve`.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from rigcal.solve.lm import MAX_LAMBDA, SolverReport, nielsen_accept, nielsen_reject

Array = NDArray[np.float64]

__all__ = ["dense_levenberg_marquardt", "covariance_from_jacobian"]


def dense_levenberg_marquardt(linearize: Callable[[Any], tuple[Array, Array]],
                              residuals: Callable[[Any], Array],
                              retract: Callable[[Any, Array], Any],
                              state: Any, *, max_iterations: int = 100, cost_tol: float = 1e-14,
                              step_tol: float = 1e-12, gradient_tol: float = 1e-10,
                              initial_lambda: float = 1e-6) -> tuple[Any, SolverReport, Array, Array]:
    """Minimise ``0.5 * ||r(state)||^2``.

    Returns ``(state, report, r, J)`` with the residuals and Jacobian at the final state (for the
    covariance ``sigma^2 (J^T J)^-1``, see :func:`covariance_from_jacobian`).
    """
    r, J = linearize(state)
    cost = 0.5 * float(r @ r)
    initial_cost, history = cost, [cost]
    lam, nu = initial_lambda, 2.0
    termination, converged, it = "max iterations", False, 0
    while it < max_iterations:
        it += 1
        A = J.T @ J
        g = J.T @ r
        diag = np.maximum(np.diag(A), 1e-300)
        # scaled gradient: cosine between the residual and each Jacobian column
        if np.max(np.abs(g) / np.sqrt(diag * max(2.0 * cost, 1e-300)), initial=0.0) < gradient_tol:
            termination, converged = "converged: gradient", True
            it -= 1
            break
        try:
            dx = np.linalg.solve(A + lam * np.diag(diag), -g)
        except np.linalg.LinAlgError:
            lam, nu = nielsen_reject(lam, nu)
            continue
        new_state = retract(state, dx)
        r_new = residuals(new_state)
        new_cost = 0.5 * float(r_new @ r_new)
        pred = -float(dx @ g) - 0.5 * float(dx @ A @ dx)
        rho = (cost - new_cost) / pred if pred > 0 else -1.0
        if np.isfinite(new_cost) and rho > 0:
            old_cost = cost
            state = new_state
            r, J = linearize(state)
            cost = 0.5 * float(r @ r)
            history.append(cost)
            lam = nielsen_accept(lam, rho)
            nu = 2.0
            if abs(old_cost - cost) <= cost_tol * max(old_cost, 1e-300):
                termination, converged = "converged: cost", True
                break
            if np.linalg.norm(dx * np.sqrt(diag)) <= step_tol * (np.sqrt(2.0 * old_cost) + step_tol):
                termination, converged = "converged: step", True
                break
        else:
            lam, nu = nielsen_reject(lam, nu)
            if lam > MAX_LAMBDA:
                termination, converged = "converged: step", True   # no further decrease is possible
                break
    report = SolverReport(termination, converged, it, initial_cost, cost, int(r.size), int(J.shape[1]), history)
    return state, report, r, J


def covariance_from_jacobian(J: Array, sigma2: float = 1.0) -> Array:
    """``sigma2 * (J^T J)^-1``; raises ``np.linalg.LinAlgError`` when a parameter is unobservable."""
    A = J.T @ J
    # a relative condition test: inv() of a numerically singular matrix would return garbage
    d = np.sqrt(np.maximum(np.diag(A), 1e-300))
    As = A / np.outer(d, d)
    if np.linalg.cond(As) > 1e14:
        raise np.linalg.LinAlgError("singular normal matrix")
    return sigma2 * np.linalg.inv(As) / np.outer(d, d)
