"""Triangulation of points seen by N >= 2 calibrated cameras of a rigcal calibration, with covariance.

A point ``X`` (in the *measurement frame*: the object frame of a station of the calibration, e.g. the
robot's world of a volumetric calibration, or the rig frame cam0) projects into camera c as
``uv_c = project_c(R_c X + t_c)`` with ``[R_c | t_c] = T_cam_cam0[c] @ T_cam0_frame``.  Distortion is
handled exactly: pixels are undistorted iteratively into rays for the linear start, and the
maximum-likelihood refinement projects through the full model.

* ``"linear"``: the DLT of the point (Hartley & Zisserman, MVG section 12.2) on the undistorted
  normalised rays: two rows ``x_n P3 - P1``, ``y_n P3 - P2`` per camera, the smallest right singular
  vector of the stacked (2N, 4) system (batched over points).
* ``"iterative"``: Hartley & Sturm's iterative linear method ("Triangulation", CVIU 1997): the linear
  system reweighted by ``1 / (P3 . X)`` of the previous solution, so that each row's algebraic error
  becomes the (normalised) image error; a few rounds.
* ``"midpoint"``: the point closest to all the rays in the least-squares sense,
  ``sum_c (I - d_c d_c^T) (X - o_c) = 0`` (camera centres ``o_c``, unit ray directions ``d_c``).
* ``"ml"``: Gauss-Newton on the pixel reprojection error from the linear point (batched; a few
  iterations; a step is kept only where it lowers the point's cost).

Covariance (first order at the solution, H_X = d r / d X (2N, 3)): from the pixel noise
``sigma^2 (H_X^T H_X)^-1``; with the calibration's own covariance Sigma_theta (its free intrinsics and
rig parameters, and the pose of the frame's station, in the solver's perturbation coordinates) also
``G Sigma_theta G^T``, ``G = (H_X^T H_X)^-1 H_X^T H_theta`` (the point's sensitivity to the
calibration parameters).  Points seen by fewer than 2 cameras, or whose rays are nearly parallel
(``H_X^T H_X`` near singular), are reported (``status``), never guessed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.errors import InputError
from rigcal.geometry import chain_left_rotation
from rigcal.result import Calibration

Array = NDArray[np.float64]

METHODS = ("linear", "iterative", "midpoint", "ml")
ITERATIVE_ROUNDS = 5
ML_ITERATIONS = 20
#: rays nearly parallel: the condition number of H_X^T H_X above this
PARALLEL_COND = 1e12

OK, TOO_FEW, PARALLEL = "ok", "seen by fewer than 2 cameras", "rays nearly parallel"


@dataclass
class Triangulation:
    """Points ``X`` (M, 3) in the measurement frame, their covariance ``cov`` (M, 3, 3), the pixel RMS of
    their reprojection ``rms_px`` (M,), the number of cameras ``n_cameras`` (M,) and ``status`` (M,)
    (:data:`OK`, :data:`TOO_FEW`, :data:`PARALLEL`); X and cov are NaN where status is not OK."""

    X: Array
    cov: Array
    rms_px: Array
    n_cameras: NDArray[np.int64]
    status: NDArray[np.str_]

    @property
    def std(self) -> Array:
        """(M, 3) standard deviations of X, Y, Z."""
        return np.sqrt(np.maximum(np.einsum("mii->mi", self.cov), 0.0))


def _frame_poses(cal: Calibration, station: int | None) -> tuple[Array, Array]:
    """``R_c`` (C, 3, 3), ``t_c`` (C, 3) of ``T_cam_cam0[c] @ T_cam0_frame``."""
    T0 = np.eye(4)
    if station is not None:
        T = cal.T_cam0_object[station] if 0 <= station < len(cal.T_cam0_object) else None
        if T is None:
            raise InputError(f"station {station} has no solved pose in the calibration: no measurement frame")
        T0 = np.asarray(T, dtype=float)
    T = np.stack([np.asarray(Tc, dtype=float) @ T0 for Tc in cal.T_cam_cam0])
    return T[:, :3, :3], T[:, :3, 3]


def inverse_3x3(A: Array) -> tuple[Array, Array]:
    """``(A^-1, det A)`` of a stack of 3x3 matrices (M, 3, 3) by the adjugate (vectorised; NaN where det = 0)."""
    a, b, c = A[:, 0, 0], A[:, 0, 1], A[:, 0, 2]
    d, e, f = A[:, 1, 0], A[:, 1, 1], A[:, 1, 2]
    g, h, i = A[:, 2, 0], A[:, 2, 1], A[:, 2, 2]
    co = np.empty_like(A)
    co[:, 0, 0], co[:, 0, 1], co[:, 0, 2] = e * i - f * h, c * h - b * i, b * f - c * e
    co[:, 1, 0], co[:, 1, 1], co[:, 1, 2] = f * g - d * i, a * i - c * g, c * d - a * f
    co[:, 2, 0], co[:, 2, 1], co[:, 2, 2] = d * h - e * g, b * g - a * h, a * e - b * d
    det = a * co[:, 0, 0] + b * co[:, 1, 0] + c * co[:, 2, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return co / det[:, None, None], det


def _linear(rays: Array, seen: NDArray[np.bool_], R: Array, t: Array, rounds: int = 1) -> Array:
    """Linear (rounds = 1) or Hartley-Sturm iterative triangulation (M, 3) of normalised rays (C, M, 2),
    masked by ``seen`` (C, M): the smallest eigenvector of ``A^T A`` (M, 4, 4), A the 2C DLT rows."""
    C, M = seen.shape
    P = np.concatenate([R, t[:, :, None]], axis=2)                     # (C, 3, 4)
    w = seen.T[:, :, None].astype(float)                              # (M, C, 1)
    x, y = rays[..., 0].T[:, :, None], rays[..., 1].T[:, :, None]     # (M, C, 1)
    rows_u = (x * P[None, :, 2] - P[None, :, 0]) * w                  # (M, C, 4)
    rows_v = (y * P[None, :, 2] - P[None, :, 1]) * w
    scale = np.ones((M, C, 1))
    X = np.full((M, 3), np.nan)
    for _ in range(rounds):
        A = np.concatenate([rows_u / scale, rows_v / scale], axis=1)  # (M, 2C, 4)
        # the point is finite (in front of the cameras): X solves A[:, :3] X = -A[:, 3] in least squares,
        # the 3x3 normal equations by the adjugate (the homogeneous eigenvector costs 10x more per point)
        At = np.swapaxes(A[:, :, :3], 1, 2)
        Ninv, _ = inverse_3x3(At @ A[:, :, :3])
        X = (Ninv @ (At @ -A[:, :, 3:]))[..., 0]
        with np.errstate(invalid="ignore"):
            # Hartley-Sturm: weight each camera's rows by the depth P3 . X of the current solution
            depth = (X @ P[:, 2, :3].T + P[:, 2, 3])[:, :, None]        # (M, C, 1)
        ok = np.isfinite(depth) & (np.abs(depth) > 0)
        scale = np.where(ok, np.abs(depth), 1.0)
    return X


def _midpoint(rays: Array, seen: NDArray[np.bool_], R: Array, t: Array) -> Array:
    """The least-squares closest point (M, 3) to the rays of the cameras that see each point."""
    C, M = seen.shape
    A = np.zeros((M, 3, 3))
    b = np.zeros((M, 3))
    for c in range(C):
        m = seen[c]
        if not m.any():
            continue
        d = np.concatenate([rays[c, m], np.ones((int(m.sum()), 1))], axis=1) @ R[c]     # R^T (x, y, 1)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = -R[c].T @ t[c]                                             # camera centre in the frame
        Pm = np.eye(3)[None] - d[:, :, None] * d[:, None, :]          # (m, 3, 3) projector off the ray
        A[m] += Pm
        b[m] += Pm @ o
    Ainv, det = inverse_3x3(A)
    X = (Ainv @ b[..., None])[..., 0]
    X[~(np.abs(det) > 1e-300)] = np.nan
    return X


def triangulate(cal: Calibration, uv: ArrayLike, station: int | None = None, method: str = "ml",
                pixel_sigma: float | None = None, with_calibration_covariance: bool = False) -> Triangulation:
    """Triangulate points from their pixels ``uv`` (C, M, 2) in the C cameras of ``cal`` (NaN: not seen).

    ``station`` picks the measurement frame (the object frame of that station; None: the rig frame
    cam0).  ``pixel_sigma`` (pixels) defaults to the calibration's residual sigma.  See the module
    docstring for the methods and the covariance.
    """
    if method not in METHODS:
        raise InputError(f"unknown triangulation method {method!r}; the methods are {', '.join(METHODS)}")
    uv = np.asarray(uv, dtype=float)
    C = len(cal.cameras)
    if uv.ndim != 3 or uv.shape[0] != C or uv.shape[2] != 2:
        raise InputError(f"triangulate: pixels must have shape ({C}, M, 2) (one row per camera), got {uv.shape}")
    M = uv.shape[1]
    seen = np.isfinite(uv).all(axis=2)                                 # (C, M)
    n_cam = seen.sum(axis=0)
    R, t = _frame_poses(cal, station)
    rays = np.full((C, M, 2), np.nan)
    for c, cam in enumerate(cal.cameras):
        if seen[c].any():
            rays[c, seen[c]] = cam.unproject(uv[c, seen[c]])[:, :2]
    seen &= np.isfinite(rays).all(axis=2)
    n_cam = seen.sum(axis=0)
    good = n_cam >= 2
    X = np.full((M, 3), np.nan)
    if good.any():
        r0 = np.where(seen[..., None], rays, 0.0)[:, good]
        if method == "midpoint":
            X[good] = _midpoint(r0, seen[:, good], R, t)
        else:
            X[good] = _linear(r0, seen[:, good], R, t, ITERATIVE_ROUNDS if method == "iterative" else 1)
    if method == "ml":
        # Gauss-Newton on the points still moving only (most settle in two or three steps)
        active = np.flatnonzero(good & np.isfinite(X).all(axis=1))
        cost = _point_cost(cal, X[active], uv[:, active], seen[:, active], R, t)
        for _ in range(ML_ITERATIONS):
            if active.size == 0:
                break
            Xa, uva, seena = X[active], uv[:, active], seen[:, active]
            N, g = _normal_terms(cal, Xa, uva, seena, R, t, np.ones(active.size, bool))
            Ninv, det = inverse_3x3(N)
            ok = np.isfinite(det) & (np.abs(det) > 0)
            delta = np.zeros_like(Xa)
            delta[ok] = -(Ninv[ok] @ g[ok][..., None])[..., 0]
            # a step is kept only where it lowers the point's cost (else halved, up to 8 times)
            step, todo, accepted = delta, ok.copy(), np.zeros(active.size, bool)
            for _ in range(8):
                trial = Xa + step
                new = _point_cost(cal, trial, uva, seena, R, t)
                better = todo & (new <= cost)
                Xa = np.where(better[:, None], trial, Xa)
                cost = np.where(better, new, cost)
                accepted |= better
                todo &= ~better
                if not todo.any():
                    break
                step = 0.5 * step
            X[active] = Xa
            moving = accepted & np.any(np.abs(delta) > 1e-12 * (1.0 + np.abs(Xa)), axis=1)
            active, cost = active[moving], cost[moving]
    N, _ = _normal_terms(cal, X, uv, seen, R, t, good)
    r = _residuals(cal, X, uv, seen, R, t)
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.sum(np.where(seen[..., None], r, 0.0) ** 2, axis=(0, 2)) / np.maximum(n_cam, 1))
    status = np.full(M, OK, dtype=object)
    status[~good] = TOO_FEW
    Ninv_all, _ = inverse_3x3(N)
    with np.errstate(invalid="ignore", over="ignore"):
        # ||N||_F ||N^-1||_F >= the 2-norm condition number: the same test, without an SVD per point
        cond = np.linalg.norm(N, axis=(1, 2)) * np.linalg.norm(Ninv_all, axis=(1, 2))
    cond = np.where(good & np.isfinite(cond), cond, np.inf)
    parallel = good & ~(cond < PARALLEL_COND)
    status[parallel] = PARALLEL
    valid = good & ~parallel
    sigma2 = float(cal.covariance.sigma2) if pixel_sigma is None else float(pixel_sigma) ** 2
    cov = np.full((M, 3, 3), np.nan)
    if valid.any():
        Ninv = Ninv_all[valid]
        cov[valid] = sigma2 * Ninv
        if with_calibration_covariance:
            cov[valid] += _calibration_part(cal, X[valid], seen[:, valid], R, t, station, Ninv)
    X[~valid] = np.nan
    rms[~valid] = np.nan
    return Triangulation(X, cov, rms, n_cam.astype(np.int64), status.astype(str))


def _point_cost(cal: Calibration, X: Array, uv: Array, seen: NDArray[np.bool_], R: Array, t: Array) -> Array:
    """Sum of squared residuals (M,) over the cameras that see each point (inf where not finite)."""
    with np.errstate(invalid="ignore", over="ignore"):
        c = np.sum(_residuals(cal, X, uv, seen, R, t) ** 2, axis=(0, 2))
    return np.where(np.isfinite(c), c, np.inf)


def _residuals(cal: Calibration, X: Array, uv: Array, seen: NDArray[np.bool_], R: Array, t: Array) -> Array:
    """Reprojection residuals (C, M, 2), zero where not seen."""
    r = np.zeros(uv.shape)
    for c, cam in enumerate(cal.cameras):
        m = seen[c] & np.isfinite(X).all(axis=1)
        if m.any():
            r[c, m] = cam.project(X[m] @ R[c].T + t[c]) - uv[c, m]
    return r


def _normal_terms(cal: Calibration, X: Array, uv: Array, seen: NDArray[np.bool_], R: Array, t: Array,
                  good: NDArray[np.bool_]) -> tuple[Array, Array]:
    """``H_X^T H_X`` (M, 3, 3) and ``H_X^T r`` (M, 3) summed over the cameras that see each point."""
    M = X.shape[0]
    N = np.zeros((M, 3, 3))
    g = np.zeros((M, 3))
    for c, cam in enumerate(cal.cameras):
        m = seen[c] & good
        if not m.any():
            continue
        pred, J_p, _ = cam.dx_project(X[m] @ R[c].T + t[c])
        H = J_p @ R[c]                                                  # (m, 2, 3)
        r = pred - uv[c, m]
        N[m] += np.swapaxes(H, 1, 2) @ H
        g[m] += np.einsum("mki,mk->mi", H, r)
    return N, g


def _calibration_part(cal: Calibration, X: Array, seen: NDArray[np.bool_], R: Array, t: Array,
                      station: int | None, Ninv: Array) -> Array:
    """``G Sigma_theta G^T`` (m, 3, 3) of the points X (m, 3) (module docstring)."""
    cov = cal.covariance
    if cov is None or cov.matrix is None:
        raise InputError("the calibration has no covariance: the calibration part of the point covariance needs one")
    names = cov.names
    Pg = len(names)
    Sigma = np.asarray(cov.matrix, dtype=float)
    n_pose = 0
    if station is not None:
        sc = cov.station_cov[station] if cov.station_cov else None
        cross = cov.station_cross[station] if cov.station_cross else None
        if sc is None or cross is None:
            raise InputError(f"the calibration lacks the covariance of station {station}'s pose")
        Sigma = np.block([[Sigma, np.asarray(cross)], [np.asarray(cross).T, np.asarray(sc)]])
        n_pose = 6
    T0 = np.eye(4) if station is None else np.asarray(cal.T_cam0_object[station], dtype=float)
    m = len(X)
    G = np.zeros((m, 3, Pg + n_pose))
    p0 = X @ T0[:3, :3].T + T0[:3, 3]                                 # points in cam0
    for c, cam in enumerate(cal.cameras):
        s = seen[c]
        if not s.any():
            continue
        p = X[s] @ R[c].T + t[c]
        _, J_p, J_th = cam.dx_project(p)
        H_X = J_p @ R[c]
        H_th = np.zeros((int(s.sum()), 2, Pg + n_pose))
        prefix = f"{cal.camera_names[c]}."
        intr = [i for i, n in enumerate(names) if n.startswith(prefix) and ".rig." not in n]
        H_th[:, :, intr] = J_th @ cal.free_maps[c]
        Tr = np.asarray(cal.T_cam_cam0[c], dtype=float)
        if c > 0:
            rig = [names.index(f"{prefix}rig.{k}") for k in ("rx", "ry", "rz", "tx", "ty", "tz")]
            H_th[:, :, rig[:3]] = chain_left_rotation(J_p, p0[s] @ Tr[:3, :3].T)
            H_th[:, :, rig[3:]] = J_p
        if n_pose:
            JR = J_p @ Tr[:3, :3]
            H_th[:, :, Pg:Pg + 3] = chain_left_rotation(JR, X[s] @ T0[:3, :3].T)
            H_th[:, :, Pg + 3:] = JR
        G[s] += np.swapaxes(H_X, 1, 2) @ H_th
    G = -(Ninv @ G)
    return G @ Sigma @ np.swapaxes(G, 1, 2)
