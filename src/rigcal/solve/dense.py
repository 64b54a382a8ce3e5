"""Levenberg–Marquardt for small dense problems (a few dozen parameters, no per-station blocks).

Hand-eye problems (12 parameters of X and Z, optionally intrinsics and pattern scale) have no
block structure worth exploiting; this is the same algorithm as :func:`rigcal.solve.lm.levenberg_marquardt`
on a dense Jacobian: Marquardt's scaled damping ``diag(J^T J)`` (Jacobi column scaling), Nielsen's
damping update (Nielsen, "Damping parameter in Marquardt's method", IMM-REP-1999-05), termination
on the relative cost change, the scaled step or the scaled gradient, else a stalled damping or the
iteration limit (reported, never hidden): the rules of :mod:`rigcal.solve.termination`, shared with
the block-sparse solver.

The problem is given as three callables over an opaque *state* (for example a tuple of poses):
``linearize(state) -> (r (m,), J (m, n))``, ``residuals(state) -> r (m,)`` and
``retract(state, dx (n,)) -> state``, so rotations are updated on the manifold.

This module imports nothing of rigcal beyond :mod:`rigcal.solve`.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from rigcal.solve.covariance import covariance_from_jacobian
from rigcal.solve.termination import LMControl, SolverReport, predicted_decrease, scaled_step_norm

Array = NDArray[np.float64]

__all__ = ["dense_levenberg_marquardt", "covariance_from_jacobian"]   # the latter from rigcal.solve.covariance


def dense_levenberg_marquardt(linearize: Callable[[Any], tuple[Array, Array]],
                              residuals: Callable[[Any], Array],
                              retract: Callable[[Any, Array], Any],
                              state: Any, *, max_iterations: int = 100, cost_tol: float = 1e-14,
                              step_tol: float = 1e-12, gradient_tol: float = 1e-10,
                              initial_lambda: float = 1e-6) -> tuple[Any, SolverReport, Array, Array]:
    """Minimise ``0.5 * ||r(state)||^2``.

    Returns ``(state, report, r, J)`` with the residuals and Jacobian at the final state (for the
    covariance ``sigma^2 (J^T J)^-1``, see :func:`rigcal.solve.covariance.covariance_after_solve`).
    """
    r, J = linearize(state)
    cost = 0.5 * float(r @ r)
    ctl = LMControl(cost, max_iterations=max_iterations, cost_tol=cost_tol, step_tol=step_tol,
                    gradient_tol=gradient_tol, initial_lambda=initial_lambda, n_residuals=r.size)
    while ctl.next_iteration():
        A = J.T @ J
        g = J.T @ r
        diag = np.diag(A)
        if ctl.gradient_converged(g, diag, cost):
            break
        try:
            dx = np.linalg.solve(A + ctl.lam * np.diag(np.maximum(diag, 1e-300)), -g)
        except np.linalg.LinAlgError:
            ctl.reject()
            continue
        pred = predicted_decrease(dx, g, A @ dx)
        if ctl.model_converged(cost, pred):
            break
        new_state = retract(state, dx)
        r_new = residuals(new_state)
        new_cost = 0.5 * float(r_new @ r_new)
        if ctl.judge(cost, new_cost, pred):
            old_cost = cost
            state = new_state
            r, J = linearize(state)
            cost = 0.5 * float(r @ r)
            if ctl.accepted(old_cost, cost, scaled_step_norm(dx, diag)):
                break
        elif ctl.done:
            break
    report = ctl.report(cost, r.size, J.shape[1])
    return state, report, r, J
