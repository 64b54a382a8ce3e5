"""The damping and the termination rules of Levenberg–Marquardt, written once for every LM loop.

Both :func:`rigcal.solve.lm.levenberg_marquardt` (block-sparse, Schur complement) and
:func:`rigcal.solve.dense.dense_levenberg_marquardt` (dense) drive one :class:`LMControl`; they only
differ in how they build and solve the damped normal equations.

Notation: ``f = 0.5 ||r||^2`` the cost, ``g = J^T r`` the gradient, ``A = J^T J``, ``D = diag(A)``.
The trial step solves ``(A + lam D) dx = -g`` (Marquardt's scaled damping: Jacobi column scaling,
so one damping value suits parameters of every magnitude).  The model predicts the decrease
``pred = -g^T dx - 0.5 dx^T A dx``; the gain ratio ``rho = (f - f(x + dx)) / pred`` accepts the step
when positive and updates the damping by Nielsen's rule (Nielsen, "Damping parameter in Marquardt's
method", IMM-REP-1999-05)::

    accepted:  lam <- lam * max(1/3, 1 - (2 rho - 1)^3),  nu <- 2
    rejected:  lam <- lam * nu,                           nu <- 2 nu

Termination, tested in this order:

* ``"converged: gradient"`` — before a step, the scaled gradient (the cosine between the residual
  vector and each Jacobian column) ``max_i |g_i| / sqrt(D_ii * 2 f) < gradient_tol``;
* ``"converged: cost"`` — before a trial step, when its model promises no more than the tolerance
  and neither does any one parameter, ``pred <= cost_tol * f`` and ``f * max_i cos_i^2 <= cost_tol *
  f`` (the trial is then not evaluated: it could not change the answer beyond the tolerance); after an
  accepted step, ``|f_old - f_new| <= cost_tol * f_old``; or after a
  *rejected* step (trial cost ``f'``) when the model has nothing left to offer:
  ``pred <= cost_tol * f`` and ``f * max_i cos_i^2 <= max(cost_tol * f, |f' - f|)``.
  ``g_i^2 / (2 D_ii) = f cos_i^2`` is the decrease of the model's minimum along parameter i alone,
  a bound that, unlike ``pred``, does not shrink as the damping grows; ``|f' - f|`` for a step the
  model calls negligible is the round-off of the cost.  At a numerical minimum every step is
  rejected through round-off (``pred / f`` ~ 1e-16, ``|f' - f| / f`` ~ 1e-14 in a calibration);
  this ends the solve there, before the damping runs away;
* ``"converged: step"`` — after an accepted step, the scaled step
  ``||sqrt(D) dx|| <= step_tol * (sqrt(2 f_old) + step_tol)``; or after a rejected step whose trial
  point has the same cost to the last bits, ``|f' - f| <= eps f``, although the model predicted more
  than ``cost_tol * f``, *and* the residuals are at the round-off floor, RMS
  ``sqrt(2 f / m) <= ROUNDOFF_RMS`` (1e-9 in the residuals' units: pixels, mm, rad; far below any
  sensor's noise): a fit to noise-free data, or a model compared with itself.  The same
  unchanged cost at residuals above the floor means that the residual does not respond to its
  parameters as the Jacobian says (quantised, or a wrong derivative): that is a stall;
* ``"stalled: damping at its limit, no step decreases the cost"`` — the damping passed
  :data:`MAX_LAMBDA` while the model still promised a decrease along some parameter: the Jacobian
  disagrees with the residuals (a wrong derivative, a discontinuous residual).  Not converged;
* ``"max iterations"`` — the iteration limit (a trial step, accepted or not, is one iteration).
  Not converged; callers warn.

This module imports nothing of rigcal.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

_EPS = float(np.finfo(float).eps)

#: residual RMS (in the residuals' own units) below which a fit is at the floating-point floor
ROUNDOFF_RMS = 1e-9

__all__ = ["SolverReport", "LMControl", "MAX_LAMBDA", "GRADIENT", "COST", "STEP", "STALL", "MAX_ITERATIONS",
           "TERMINATIONS", "nielsen_accept", "nielsen_reject", "scaled_gradient", "scaled_step_norm",
           "predicted_decrease", "ROUNDOFF_RMS"]

GRADIENT = "converged: gradient"
COST = "converged: cost"
STEP = "converged: step"
STALL = "stalled: damping at its limit, no step decreases the cost"
MAX_ITERATIONS = "max iterations"
#: every termination text an LM solve can report
TERMINATIONS = (GRADIENT, COST, STEP, STALL, MAX_ITERATIONS)

#: damping beyond this (a step of about 1/MAX_LAMBDA of the Gauss-Newton one, below the round-off of
#: the parameters) while the model still promises a decrease: the solve has stalled
MAX_LAMBDA = 1e16


@dataclass
class SolverReport:
    """How a solve ended: the termination reason is always reported, never hidden.

    ``termination`` is one of (LM solves, :mod:`rigcal.solve.termination`)

    * ``"converged: gradient"``, ``"converged: cost"``, ``"converged: step"`` (``converged`` True);
    * ``"stalled: damping at its limit, no step decreases the cost"`` (``converged`` False: the
      damping passed :data:`MAX_LAMBDA` with the model still promising a decrease);
    * ``"max iterations"`` (``converged`` False);

    and, for the Nelder–Mead hand-eye solver (:mod:`rigcal.handeye.optimal`),
    ``"converged: simplex size and cost spread below tolerance"`` or ``"max iterations"``.  (A
    closed-form hand-eye result, which runs no solver, reports ``"closed form"`` in its place.)
    ``iterations`` counts trial steps (accepted or rejected), ``rejected`` the rejected ones;
    ``history`` is the cost after each accepted step, starting with the initial cost.
    """

    termination: str
    converged: bool
    iterations: int
    initial_cost: float
    final_cost: float
    n_residuals: int
    n_parameters: int
    history: list[float] = field(default_factory=list)
    rejected: int = 0

    def to_dict(self) -> dict:
        return {"termination": self.termination, "converged": self.converged, "iterations": self.iterations,
                "initial_cost": self.initial_cost, "final_cost": self.final_cost,
                "n_residuals": self.n_residuals, "n_parameters": self.n_parameters}


def nielsen_accept(lam: float, rho: float) -> float:
    """Damping after an accepted step with gain ratio ``rho`` (Nielsen 1999): shrink by at most 3."""
    return lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)


def nielsen_reject(lam: float, nu: float) -> tuple[float, float]:
    """Damping and growth factor after a rejected step: ``lam * nu``, ``nu`` doubled."""
    return lam * nu, 2.0 * nu


def scaled_gradient(gradient: Array, diag: Array, cost: float) -> Array:
    """``|g_i| / sqrt(D_ii * 2 f)``: the cosine between the residual vector and Jacobian column i.

    ``gradient`` (n,) ``g = J^T r``, ``diag`` (n,) ``D = diag(J^T J)``, ``cost`` ``f = 0.5 ||r||^2``.
    Zero columns and a zero cost are floored at 1e-300 (their cosine is then 0, not NaN).
    """
    return np.abs(gradient) / np.sqrt(np.maximum(diag, 1e-300) * max(2.0 * cost, 1e-300))


def scaled_step_norm(step: Array, diag: Array) -> float:
    """``||sqrt(D) dx||``: the step measured in the Jacobi scaling of the parameters (n,) -> float."""
    return float(np.linalg.norm(step * np.sqrt(np.maximum(diag, 0.0))))


def predicted_decrease(step: Array, gradient: Array, JTJ_step: Array) -> float:
    """``-g^T dx - 0.5 dx^T (J^T J) dx``: the decrease of the Gauss-Newton model for the step ``dx``."""
    return -float(step @ gradient) - 0.5 * float(step @ JTJ_step)


class LMControl:
    """Damping, iteration count and termination of one LM run (the rules of the module docstring).

    A loop drives it as::

        ctl = LMControl(cost, max_iterations=..., cost_tol=..., step_tol=..., gradient_tol=...,
                        initial_lambda=..., n_residuals=r.size)
        while ctl.next_iteration():
            if ctl.gradient_converged(g, D, cost):
                break
            dx = solve (A + ctl.lam D) dx = -g          # on a singular system: ctl.reject(); continue
            if ctl.model_converged(cost, pred):          # nothing left to gain: no trial
                break
            if ctl.judge(cost, new_cost, pred):          # accepted: damping decreased
                old, cost = cost, <cost after relinearising at x + dx>
                if ctl.accepted(old, cost, scaled_step_norm(dx, D)):
                    break
            elif ctl.done:                               # rejected and stalled / converged
                break
        report = ctl.report(cost, n_residuals, n_parameters)
    """

    def __init__(self, cost: float, *, max_iterations: int, cost_tol: float, step_tol: float,
                 gradient_tol: float, initial_lambda: float, n_residuals: int) -> None:
        self.max_iterations = int(max_iterations)
        self.cost_tol = float(cost_tol)
        self.step_tol = float(step_tol)
        self.gradient_tol = float(gradient_tol)
        self.lam = float(initial_lambda)
        self.nu = 2.0
        self.iterations = 0
        self.rejected = 0
        self.initial_cost = float(cost)
        self.n_residuals = max(int(n_residuals), 1)
        self.history = [float(cost)]
        self.termination = MAX_ITERATIONS
        self.converged = False
        self.done = False
        self._max_cos2 = np.inf          # max_i cos_i^2 at the current linearisation (module docstring)

    def next_iteration(self) -> bool:
        """Start the next trial step; False once terminated or at the iteration limit."""
        if self.done or self.iterations >= self.max_iterations:
            return False
        self.iterations += 1
        return True

    def _finish(self, termination: str, converged: bool) -> None:
        self.termination, self.converged, self.done = termination, converged, True

    def gradient_converged(self, gradient: Array, diag: Array, cost: float) -> bool:
        """The scaled gradient test at the current linearisation (no step is taken when it passes)."""
        cos = scaled_gradient(gradient, diag, cost)
        cos_max = float(np.max(cos, initial=0.0))
        self._max_cos2 = cos_max ** 2
        if cos_max < self.gradient_tol:
            self._finish(GRADIENT, True)
            self.iterations -= 1                # the test ran before any step of this iteration
            return True
        return False

    def model_converged(self, cost: float, predicted: float) -> bool:
        """Before evaluating a trial step: True (converged on the cost) when the step's model decrease
        and every one-parameter decrease are within the tolerance (module docstring).  Like the
        gradient test, this ends the iteration before a trial, which is not counted."""
        tol = self.cost_tol * max(cost, 1e-300)
        if 0.0 <= predicted <= tol and self._max_cos2 * cost <= tol:
            self._finish(COST, True)
            self.iterations -= 1
            return True
        return False

    def judge(self, cost: float, new_cost: float, predicted: float) -> bool:
        """Accept (True, damping decreased) or reject (False, see :meth:`reject`) a trial step.

        ``cost`` and ``new_cost`` are the costs before and after the step, ``predicted`` the model's
        decrease (:func:`predicted_decrease`).
        """
        rho = (cost - new_cost) / predicted if predicted > 0 else -1.0
        if np.isfinite(new_cost) and rho > 0:
            self.lam = nielsen_accept(self.lam, rho)
            self.nu = 2.0
            return True
        self.reject(cost, predicted, new_cost)
        return False

    def reject(self, cost: float | None = None, predicted: float | None = None,
               new_cost: float | None = None) -> None:
        """A rejected (or unsolvable) trial step: raise the damping; maybe converged or stalled.

        ``cost`` f and ``new_cost`` f' are the costs before and at the trial point, ``predicted`` the
        model's decrease (all None for a step that could not be solved for).  The rejection ends the
        solve (module docstring) as

        * converged on the cost when ``pred <= cost_tol f`` and ``f max cos_i^2 <= max(cost_tol f,
          |f' - f|)``: neither the step nor any one parameter promises more than the tolerance, or
          than the change the cost shows for a step the model calls negligible (its round-off);
        * converged on the step when ``|f' - f| <= eps f`` although ``pred > cost_tol f`` and the
          residual RMS is at most :data:`ROUNDOFF_RMS`: the trial point has the same cost to the
          last bits at the round-off floor of the residuals (e.g. noise-free data);
        * stalled when the damping passes :data:`MAX_LAMBDA`.
        """
        self.rejected += 1
        self.lam, self.nu = nielsen_reject(self.lam, self.nu)
        if cost is not None and predicted is not None:
            finite = new_cost is not None and bool(np.isfinite(new_cost))
            change = abs(new_cost - cost) if finite else 0.0          # a non-finite trial shows no round-off
            tol = self.cost_tol * max(cost, 1e-300)
            if predicted <= tol and self._max_cos2 * cost <= max(tol, change):
                self._finish(COST, True)
                return
            at_floor = np.sqrt(2.0 * max(cost, 0.0) / self.n_residuals) <= ROUNDOFF_RMS
            if finite and change <= _EPS * cost and predicted > tol and at_floor:
                self._finish(STEP, True)
                return
        if self.lam > MAX_LAMBDA:
            self._finish(STALL, False)

    def accepted(self, old_cost: float, new_cost: float, step_norm: float) -> bool:
        """After an accepted step and the relinearisation: the cost and step tests (True: converged).

        ``new_cost`` is the cost at the new linearisation (for IRLS, under the new weights);
        ``step_norm`` the scaled step :func:`scaled_step_norm` of the accepted step.
        """
        self.history.append(float(new_cost))
        if abs(old_cost - new_cost) <= self.cost_tol * max(old_cost, 1e-300):
            self._finish(COST, True)
        elif step_norm <= self.step_tol * (np.sqrt(2.0 * old_cost) + self.step_tol):
            self._finish(STEP, True)
        return self.done

    def report(self, final_cost: float, n_residuals: int, n_parameters: int) -> SolverReport:
        """The :class:`SolverReport` of the run."""
        return SolverReport(self.termination, self.converged, self.iterations, self.initial_cost,
                            float(final_cost), int(n_residuals), int(n_parameters), self.history,
                            self.rejected)

