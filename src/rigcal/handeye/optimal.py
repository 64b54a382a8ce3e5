"""Optimal hand-eye calibration: maximum likelihood under the positioning system's errors.

Strobl & Hirzinger, "Optimal Hand-Eye Calibration", IROS 2006; DLR CalLab manual, Stage 2.

Model (generic AX = ZB form, see :mod:`rigcal.handeye.closed_form`): per station s the robot reading
``A_s = T_world_tcp_s``, the camera-derived pose ``B_s`` and the unknowns X, Z satisfy
``A_s X = Z B_s``; the robot pose they predict is ``A_s^pred = Z B_s X^-1``.

* eye-in-hand: ``X = T_tcp_cam0``, ``Z = T_world_object``, ``B_s = T_object_cam0_s``;
* eye-to-hand: ``X = T_tcp_object``, ``Z = T_world_cam0``, ``B_s = T_cam0_object_s``.

The readings carry independent Gaussian errors, with different precisions in position and
orientation (CalLab: "independent, non-identically distributed Gaussian distributions both in
position and in orientation").  Per station the discrepancy ``Delta_s = A_s^-1 A_s^pred`` (in the TCP
frame) gives ``e_s = (w_s, t_s)``: the rotation vector (rad) and the translation.  With the
camera poses taken as exact, the negative log-likelihood is, up to constants,

    sum_s |t_s|^2 / sigma_t^2 + |w_s|^2 / sigma_r^2  =  (1 / sigma_t^2) sum_s d(A_s, A_s^pred)^2

with the metric on SE(3) ``d^2 = |t|^2 + rho^2 theta^2`` that merges distances and angles through
the precision ratio ``rho = sigma_t / sigma_r`` (length per radian).  The ratio is a property of
the positioning system and unknown: sigma_t and sigma_r are re-estimated from the residuals and
the fit repeated until the ratio is self-consistent — the metric adapts to the system.  The
estimate is restricted maximum likelihood (REML: it accounts for the 12 fitted parameters), by
Fisher scoring; without camera uncertainty it is about ``sigma_t^2 = sum |t_s|^2 / (3n - 6)`` (and
the same for sigma_r).

Beyond the paper, the camera poses' own uncertainty enters the error model: the Stage 1 joint
covariance of all station poses (correlated through the shared intrinsics), carried into the
errors, ``Cov(e) = J_B Sigma_B J_B^T + diag(sigma_r^2 I, sigma_t^2 I, ...)``.  Then sigma_t and
sigma_r are the positioning system's own — the camera's share is not blamed on the robot — and
the fit is the maximum-likelihood estimate given the Stage 1 result (to first order the same as
one joint adjustment of pixels and robot poses).  Without a camera covariance this reduces to the
paper's model.  A robot error far below what the cameras resolve has its variance estimate at the
boundary (floored at 1e-3 of the camera's share).

Minimisation: Nelder–Mead (as CalLab does) on the 12 perturbation coordinates of X and Z, scaled by
the current sigmas (a final run with restarts at the self-consistent sigmas), or Levenberg–Marquardt
on the whitened residuals (analytic Jacobian); both reach the same optimum.  The
covariance of X, Z is ``(J^T J)^-1`` of the whitened residuals, in the perturbation convention of
:mod:`rigcal.geometry` (X.rx..X.tz, Z.rx..Z.tz).

With ``estimate_scale`` the pattern's scale ``s`` is a 13th parameter: a pattern whose true size is
``s`` times the nominal one gives Stage 1 station poses whose translations are ``1/s`` of the true
ones, so ``B_s`` is replaced by ``(R_B, s t_B)`` (Strobl & Hirzinger, ICRA 2008: metric robot motion
makes the scale observable).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.calib.stage1 import CalibrationError
from rigcal.errors import DegenerateDataError, InputError
from rigcal.geometry import (
    adjoint,
    check_transform,
    dx_error_vector,
    perturb_pose,
    pose_error_vector,
    twist_of_perturbation,
)
from rigcal.solve import covariance_after_solve, dense_levenberg_marquardt
from rigcal.solve.lm import SolverReport

Array = NDArray[np.float64]

__all__ = ["OptimalResult", "optimal_handeye", "predicted_tcp_poses", "error_model_jacobians"]

_PARAM_NAMES = ["X.rx", "X.ry", "X.rz", "X.tx", "X.ty", "X.tz", "Z.rx", "Z.ry", "Z.rz", "Z.tx", "Z.ty", "Z.tz"]
SOLVERS = ("nelder-mead", "lm")


@dataclass
class OptimalResult:
    """The optimal hand-eye estimate and everything that produced it."""

    X: Array
    Z: Array
    scale: float                      # pattern scale (1.0 unless estimated)
    sigma_t: float                    # positioning system std per axis, length units
    sigma_r: float                    # positioning system std per axis, rad
    names: list[str]
    covariance: Array                 # over `names`
    errors: Array                     # (n, 6) e_s = (w, t) of A_s^-1 A_s^pred at the solution
    robot_errors: Array               # (n, 6) the part of e_s attributed to the robot (= errors without camera cov)
    report: SolverReport
    solver: str
    ratio_iterations: int
    ratio_converged: bool
    ratio_history: list[float] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def ratio(self) -> float:
        """Precision ratio sigma_t / sigma_r (length units per radian)."""
        return self.sigma_t / self.sigma_r

    def std(self) -> dict[str, float]:
        return dict(zip(self.names, np.sqrt(np.clip(np.diag(self.covariance), 0, None)).tolist()))


def _scaled_B(B: Array, scale: float) -> Array:
    if scale == 1.0:
        return B
    Bs = B.copy()
    Bs[:, :3, 3] *= scale
    return Bs


def predicted_tcp_poses(X: ArrayLike, Z: ArrayLike, B: ArrayLike, scale: float = 1.0) -> Array:
    """``A_s^pred = Z B_s X^-1`` (n, 4, 4): the robot poses that X, Z and the camera poses imply."""
    X = np.asarray(X, float)
    Xi = np.eye(4)
    Xi[:3, :3] = X[:3, :3].T
    Xi[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return np.asarray(Z, float) @ _scaled_B(np.asarray(B, float), scale) @ Xi


def error_model_jacobians(A: Array, B: Array, X: Array, Z: Array, scale: float = 1.0
                          ) -> tuple[Array, Array, Array, Array, Array]:
    """Errors and their Jacobians at (X, Z, scale).

    Returns ``e`` (n, 6), ``J_X`` (n, 6, 6), ``J_Z`` (n, 6, 6), ``J_B`` (n, 6, 6) and ``J_s`` (n, 6):
    derivatives of ``e_s`` w.r.t. the perturbations (:func:`rigcal.geometry.perturb_pose`) of X, Z, B_s and
    the scale.  With ``Delta = A^-1 Z B X^-1``, a left twist ``eta`` of Z moves Delta by the twist
    ``Ad(A^-1) eta``, one of B by ``Ad(A^-1 Z) eta`` and one of X by ``-Ad(Delta) eta``.
    """
    Bs = _scaled_B(B, scale)
    A_pred = predicted_tcp_poses(X, Z, B, scale)
    e, Delta = pose_error_vector(A, A_pred)
    E = dx_error_vector(e)
    Ainv = np.linalg.inv(A)
    J_Z = E @ adjoint(Ainv) @ twist_of_perturbation(Z)
    G = Ainv @ Z
    EAdG = E @ adjoint(G)
    # B's perturbation (w, d) moves the scaled pose by (w, scale * d)
    J_B = EAdG @ twist_of_perturbation(Bs) @ np.diag([1.0, 1.0, 1.0, scale, scale, scale])
    J_X = -E @ adjoint(Delta) @ twist_of_perturbation(X)
    # scale: B's translation grows by ds * t_B, a pure translation twist (0, t_B)
    J_s = EAdG[:, :, 3:] @ B[:, :3, 3][..., None]
    return e, J_X, J_Z, J_B, J_s[..., 0]


def _camera_share(J_B: Array, B_cov: Array | None) -> Array | None:
    """``J_B Sigma_B J_B^T`` (6n, 6n): the camera poses' covariance carried into the pose errors."""
    if B_cov is None:
        return None
    n = len(J_B)
    S = B_cov.reshape(n, 6, n, 6)
    return np.einsum("aij,ajbk,blk->aibl", J_B, S, J_B).reshape(6 * n, 6 * n)


def _whitening(sig_r: float, sig_t: float, C_cam: Array | None, n: int) -> tuple[Array, Array]:
    """Covariance C (6n, 6n) of the stacked errors and its whitening W = L^-1 (C = L L^T)."""
    d = np.tile([sig_r ** 2] * 3 + [sig_t ** 2] * 3, n)
    if C_cam is None:
        return np.diag(d), np.diag(1.0 / np.sqrt(d))
    C = C_cam + np.diag(d)
    L = np.linalg.cholesky(C)
    W = np.linalg.solve(L, np.eye(6 * n))
    return C, W


def _variance_components(e: Array, J: Array, C: Array, sig_r: float, sig_t: float) -> tuple[float, float]:
    """REML update of (sigma_r, sigma_t) by one Fisher-scoring step (Harville, JASA 1977).

    ``C = C_cam + sig_r^2 P_r + sig_t^2 P_t`` (P_k selects the rotation / translation components of
    every station), ``J`` (6n, p) the unwhitened Jacobian of the errors at the fitted X, Z.  With
    ``P = C^-1 - C^-1 J (J^T C^-1 J)^-1 J^T C^-1`` the restricted score and information are
    ``s_k = (e^T P P_k P e - tr(P P_k)) / 2`` and ``F_kl = tr(P P_k P P_l) / 2``; REML accounts for
    the fitted degrees of freedom.  Without a camera share this is the closed form
    ``theta_k = sum_k e^2 / (3n - p_k)``.  A step that would make a variance non-positive is
    truncated to 0 (the usual treatment of negative variance-component estimates: that source of
    error is below what the data resolve); the caller floors it.
    """
    n = len(e)
    Ci = np.linalg.inv(C)
    CiJ = Ci @ J
    P = Ci - CiJ @ np.linalg.solve(J.T @ CiJ, CiJ.T)
    Pe = P @ e.ravel()
    masks = [np.tile([1.0, 1.0, 1.0, 0.0, 0.0, 0.0], n).astype(bool)]
    masks.append(~masks[0])
    theta = np.array([sig_r ** 2, sig_t ** 2])
    quad = np.array([float(np.sum(Pe[m] ** 2)) for m in masks])
    trace = np.array([float(np.trace(P[np.ix_(m, m)])) for m in masks])
    F = 0.5 * np.array([[float(np.sum(P[np.ix_(mk, ml)] * P[np.ix_(ml, mk)].T)) for ml in masks] for mk in masks])
    score = 0.5 * (quad - trace)
    try:
        new = theta + np.linalg.solve(F, score)
    except np.linalg.LinAlgError:
        new = theta * quad / np.maximum(trace, 1e-300)
    if not np.all(np.isfinite(new)):
        new = theta * quad / np.maximum(trace, 1e-300)
    new = np.maximum(new, 0.0)
    return math.sqrt(new[0]), math.sqrt(new[1])


def optimal_handeye(A: ArrayLike, B: ArrayLike, X0: ArrayLike, Z0: ArrayLike, *,
                    B_cov: ArrayLike | None = None, solver: str = "nelder-mead",
                    estimate_scale: bool = False, max_ratio_iterations: int = 30, ratio_tol: float = 1e-3,
                    max_iterations: int | None = None) -> OptimalResult:
    """Maximum-likelihood X, Z under the adaptive SE(3) metric (see the module docstring).

    Parameters
    ----------
    A, B:
        (n, 4, 4) robot readings ``T_world_tcp`` and camera-derived poses (generic AX = ZB form).
    X0, Z0:
        Starting values (a closed-form solution).
    B_cov:
        Optional (n, 6, 6) covariance of each B_s's perturbation; adds the camera's share to the
        error model (None: camera poses exact, the paper's model).
    solver:
        ``"nelder-mead"`` (CalLab's default) or ``"lm"``.
    estimate_scale:
        Also estimate the pattern scale (13th parameter).

    Returns an :class:`OptimalResult`; its ``report.termination`` says how the last minimisation
    ended and ``ratio_converged`` whether the precision ratio became self-consistent.
    """
    t_start = time.perf_counter()
    if solver not in SOLVERS:
        raise InputError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}", option="solver")
    A = check_transform(A, name="A (robot poses)", leading=1)
    B = check_transform(B, name="B (camera poses)", leading=1)
    if len(A) != len(B):
        raise InputError(f"{len(A)} robot poses but {len(B)} camera poses")
    n = len(A)
    if n < 3:
        raise DegenerateDataError(f"hand-eye calibration needs at least 3 stations, got {n}")
    C_cam_B = None
    if B_cov is not None:
        C_cam_B = np.asarray(B_cov, float)
        if C_cam_B.shape == (n, 6, 6):                  # independent stations: block-diagonal
            full = np.zeros((6 * n, 6 * n))
            for k in range(n):
                full[6 * k:6 * k + 6, 6 * k:6 * k + 6] = C_cam_B[k]
            C_cam_B = full
        elif C_cam_B.shape != (6 * n, 6 * n):
            raise InputError(f"B_cov must be (n, 6, 6) or (6n, 6n), got {C_cam_B.shape}")
    X = check_transform(X0, name="X0", leading=0)
    Z = check_transform(Z0, name="Z0", leading=0)
    scale = 1.0
    names = _PARAM_NAMES + (["pattern.scale"] if estimate_scale else [])

    e, _, _, J_B, _ = error_model_jacobians(A, B, X, Z, scale)
    sig_r = max(math.sqrt(float(np.mean(e[:, :3] ** 2))), 1e-9)
    sig_t = max(math.sqrt(float(np.mean(e[:, 3:] ** 2))), 1e-9)
    history = [sig_t / sig_r]
    report: SolverReport | None = None
    converged_ratio = False
    it = 0
    for it in range(1, max_ratio_iterations + 1):
        C_cam = _camera_share(J_B, C_cam_B)
        C, W = _whitening(sig_r, sig_t, C_cam, n)
        if solver == "lm":
            (X, Z, scale), report = _solve_lm(A, B, X, Z, scale, W, estimate_scale, max_iterations or 100)
        else:
            # the first simplex spans the closed-form start's error; later ones start at the
            # previous optimum, which only moves as much as the ratio changed
            (X, Z, scale), report = _solve_nelder_mead(A, B, X, Z, scale, W, sig_r, sig_t, estimate_scale,
                                                       max_iterations, simplex_size=2.0 if it == 1 else 0.5,
                                                       polish=False)
        e, J_X, J_Z, J_B, J_s = error_model_jacobians(A, B, X, Z, scale)
        C_cam = _camera_share(J_B, C_cam_B)
        C, _ = _whitening(sig_r, sig_t, C_cam, n)
        J = _stack_jacobian(np.eye(6 * n), J_X, J_Z, J_s if estimate_scale else None)
        new_r, new_t = _variance_components(e, J, C, sig_r, sig_t)
        # A positioning error far below what the cameras resolve is not estimable: the variance
        # component sits at its boundary.  Floor it at 1e-3 of the camera's own std of that
        # component (its influence on the fit is then nil); the iteration then settles there.
        floor_r, floor_t = 1e-12, 1e-12
        if C_cam is not None:
            dc = np.diag(C_cam).reshape(n, 6)
            floor_r = max(floor_r, 1e-3 * math.sqrt(float(np.mean(dc[:, :3]))))
            floor_t = max(floor_t, 1e-3 * math.sqrt(float(np.mean(dc[:, 3:]))))
        new_r, new_t = max(new_r, floor_r), max(new_t, floor_t)
        change = abs(math.log((new_t / new_r) / (sig_t / sig_r)))
        change_abs = max(abs(math.log(new_r / sig_r)), abs(math.log(new_t / sig_t)))
        sig_r, sig_t = new_r, new_t
        history.append(sig_t / sig_r)
        if change < ratio_tol and change_abs < 10 * ratio_tol:
            converged_ratio = True
            break
    assert report is not None
    if solver == "nelder-mead":
        # a final run with restarts at the self-consistent sigmas (a stalled simplex is restarted)
        C_cam = _camera_share(J_B, C_cam_B)
        _, W = _whitening(sig_r, sig_t, C_cam, n)
        (X, Z, scale), report = _solve_nelder_mead(A, B, X, Z, scale, W, sig_r, sig_t, estimate_scale,
                                                   max_iterations, simplex_size=0.5, polish=True)
    # final covariance at the self-consistent sigmas (whitened residuals: no further sigma^2 factor)
    e, J_X, J_Z, J_B, J_s = error_model_jacobians(A, B, X, Z, scale)
    C_cam = _camera_share(J_B, C_cam_B)
    C, W = _whitening(sig_r, sig_t, C_cam, n)
    J = _stack_jacobian(W, J_X, J_Z, J_s if estimate_scale else None)
    try:
        cov = covariance_after_solve(J, sigma2=1.0).global_cov        # (J^T J)^-1, scaled, checked
    except np.linalg.LinAlgError as e:
        raise CalibrationError("the hand-eye parameters are not all observable from these stations (singular "
                               "normal matrix): add stations with rotations about different axes") from e
    # the robot's share of each discrepancy: E[e_robot | e] = Sigma_robot C^-1 e
    S_rob = np.diag([sig_r ** 2] * 3 + [sig_t ** 2] * 3)
    if C_cam is not None:
        robot_e = (np.tile(np.diag(S_rob), n) * np.linalg.solve(C, e.ravel())).reshape(n, 6)
    else:
        robot_e = e.copy()
    return OptimalResult(X=X, Z=Z, scale=scale, sigma_t=sig_t, sigma_r=sig_r, names=names, covariance=cov,
                         errors=e, robot_errors=robot_e, report=report, solver=solver, ratio_iterations=it,
                         ratio_converged=converged_ratio, ratio_history=history,
                         seconds=time.perf_counter() - t_start)


def _stack_jacobian(W: Array, J_X: Array, J_Z: Array, J_s: Array | None) -> Array:
    """Whitened Jacobian (6n, 12 [+1]) of the stacked errors."""
    parts = [J_X, J_Z] + ([J_s[..., None]] if J_s is not None else [])
    J = np.concatenate(parts, axis=2)
    return W @ J.reshape(-1, J.shape[2])


def _retract(state: tuple[Array, Array, float], dx: Array) -> tuple[Array, Array, float]:
    X, Z, s = state
    return perturb_pose(X, dx[:6]), perturb_pose(Z, dx[6:12]), (s + dx[12] if len(dx) > 12 else s)


def _solve_lm(A: Array, B: Array, X: Array, Z: Array, scale: float, W: Array, estimate_scale: bool,
              max_iterations: int) -> tuple[tuple[Array, Array, float], SolverReport]:
    def residuals(state):
        e, _ = pose_error_vector(A, predicted_tcp_poses(state[0], state[1], B, state[2]))
        return W @ e.ravel()

    def linearize(state):
        e, J_X, J_Z, _, J_s = error_model_jacobians(A, B, *state)
        r = W @ e.ravel()
        return r, _stack_jacobian(W, J_X, J_Z, J_s if estimate_scale else None)

    state, report, _, _ = dense_levenberg_marquardt(linearize, residuals, _retract, (X, Z, scale),
                                                    max_iterations=max_iterations)
    return state, report


def _solve_nelder_mead(A: Array, B: Array, X: Array, Z: Array, scale: float, W: Array, sig_r: float,
                       sig_t: float, estimate_scale: bool, max_iterations: int | None,
                       simplex_size: float = 2.0, polish: bool = True
                       ) -> tuple[tuple[Array, Array, float], SolverReport]:
    """Nelder–Mead over perturbation coordinates in units of the current sigmas (well-scaled simplex)."""
    # units: rotations in sigma_r, translations in sigma_t (and X, Z's translations also move
    # with rotations about far-away axes, which the simplex handles); scale in sigma_t / |t_B|
    tB = float(np.median(np.linalg.norm(B[:, :3, 3], axis=1))) or 1.0
    unit = np.array([sig_r] * 3 + [sig_t] * 3 + [sig_r] * 3 + [sig_t] * 3 + ([sig_t / tB] if estimate_scale else []))
    base = (X, Z, scale)
    n_par = 12 + int(estimate_scale)

    def cost(p: Array) -> float:
        Xp, Zp, sp = _retract(base, p * unit)
        e, _ = pose_error_vector(A, predicted_tcp_poses(Xp, Zp, B, sp))
        r = W @ e.ravel()
        return 0.5 * float(r @ r)

    from scipy.optimize import minimize  # scipy.optimize costs 0.35 s at start-up: only when a hand-eye runs

    c0 = cost(np.zeros(n_par))
    maxiter = max_iterations or 400 * n_par
    simplex = np.vstack([np.zeros(n_par), simplex_size * np.eye(n_par)])
    res = minimize(cost, np.zeros(n_par), method="Nelder-Mead",
                   options={"xatol": 1e-5, "fatol": 1e-12 * max(c0, 1.0), "maxiter": maxiter,
                            "maxfev": 2 * maxiter, "adaptive": True, "initial_simplex": simplex})
    # polish restarts: Nelder–Mead can stall on a degenerate simplex; restarting from the best
    # vertex with a fresh, smaller simplex is the standard remedy (it never increases the cost)
    p = res.x
    nfev, nit = res.nfev, res.nit
    for step in ((0.2, 0.02) if polish else ()):
        res2 = minimize(cost, p, method="Nelder-Mead",
                        options={"xatol": 1e-6, "fatol": 1e-13 * max(c0, 1.0), "maxiter": maxiter,
                                 "maxfev": 2 * maxiter, "adaptive": True,
                                 "initial_simplex": np.vstack([p, p + step * np.eye(n_par)])})
        nfev += res2.nfev
        nit += res2.nit
        if res2.fun <= res.fun:
            p, res = res2.x, res2
    if res.status == 0:
        termination, converged = "converged: simplex size and cost spread below tolerance", True
    else:
        termination, converged = "max iterations", False
    report = SolverReport(termination, converged, int(nit), c0, float(res.fun), 6 * len(A), n_par, [c0, float(res.fun)])
    return _retract(base, p * unit), report
