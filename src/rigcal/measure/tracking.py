"""Tracking one target in 3-D from per-frame detections in N cameras: triangulation, then a
constant-velocity Kalman filter (seed 003: a ball tracked by four cameras).

Each frame: the cameras that detected the target give a point by maximum-likelihood triangulation
(:func:`rigcal.measure.triangulation.triangulate`) with its covariance ``R`` from the pixel noise.  A
measurement is *gated*: its reprojection RMS must be at most ``gate_px`` and, once the filter runs, its
innovation's squared Mahalanobis distance at most ``gate_chi2`` (3 degrees of freedom).  When the
measurement of all cameras fails, the subsets without one camera are tried (a false detection in one
camera is dropped).  The filter (state ``(X, V)``, 6) predicts with ``dt = 1 / fps`` and white
acceleration noise of spectral density ``q`` (target units^2 / s^3; Bar-Shalom, *Estimation with
Applications to Tracking and Navigation*, 6.3.2; when not given, ``q`` is the value of a grid of decades
that maximises the innovations' likelihood, so that the reported velocity std fits the target's actual
motion); a gated measurement updates it.  A frame without a
measurement is a prediction only; after ``max_missing`` such frames the track is lost and restarts at
the next measurement (re-acquisition, velocity unknown).  A measurement that passes the pixel gate but
not the filter's for ``reacquire_after`` frames in a row is a manoeuvre the constant-velocity model did
not foresee (a false detection in one camera fails the pixel gate, not only the filter's): the filter
restarts at it rather than coasting on a prediction that has left the target.

The filter runs on the pixel-noise covariance of each measurement, which is independent from frame to
frame; the calibration's own error is the same in every frame, so the reported position std adds its
part of the measurement's covariance (``with_calibration_covariance``) to the filtered one.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rigcal.measure.triangulation import OK, triangulate
from rigcal.result import Calibration

Array = NDArray[np.float64]


@dataclass
class TrackPoint:
    """The filter's estimate at one frame; ``cameras`` the names used (empty: prediction only)."""

    frame: int
    t: float
    X: Array
    V: Array
    std_X: Array
    std_V: Array
    rms_px: float
    cameras: list[str] = field(default_factory=list)
    status: str = "measured"          # measured | predicted | lost


@dataclass
class TrackerOptions:
    fps: float = 30.0
    #: white acceleration noise spectral density (units^2 / s^3); None: estimated from the data
    q: float | None = None
    gate_px: float = 3.0
    gate_chi2: float = 16.27          # 99.9 % of chi^2 with 3 dof
    max_missing: int = 15
    reacquire_after: int = 2          # frames in a row of pixel-consistent measurements the filter rejects
    pixel_sigma: float | None = None  # default: the calibration's
    #: report the position std with the calibration's own uncertainty (which filtering cannot reduce:
    #: it is the same in every frame), beside the filtered pixel noise
    with_calibration_covariance: bool = True


#: the process noises :func:`estimate_q` chooses from (units^2 / s^3): a decade apart, from a target at
#: rest (1e-2) to a thrown ball in millimetres (1e9)
Q_GRID = 10.0 ** np.arange(-2, 10)


def _cv_matrices(dt: float, q: float) -> tuple[Array, Array]:
    F = np.eye(6)
    F[:3, 3:] = dt * np.eye(3)
    Q = np.zeros((6, 6))
    Q[:3, :3] = q * dt ** 3 / 3 * np.eye(3)
    Q[:3, 3:] = Q[3:, :3] = q * dt ** 2 / 2 * np.eye(3)
    Q[3:, 3:] = q * dt * np.eye(3)
    return F, Q


def _subsets(n_cameras: int) -> list[tuple[int, ...]]:
    """All the cameras, then every set without one (when there are 3 or more)."""
    full = tuple(range(n_cameras))
    return [full] + (list(itertools.combinations(full, n_cameras - 1)) if n_cameras > 2 else [])


def _candidates(cal: Calibration, uv: Array, opts: TrackerOptions):
    """Every frame's triangulation from each camera subset, in one batched call: X (F, S, 3), cov
    (F, S, 3, 3), rms (F, S), usable (F, S) (measured, within gate_px, every camera of the subset saw it)."""
    Fn, C = uv.shape[:2]
    subs = _subsets(C)
    batch = np.full((C, Fn, len(subs), 2), np.nan)
    for k, sub in enumerate(subs):
        batch[list(sub), :, k] = np.swapaxes(uv[:, list(sub)], 0, 1)
    flat = batch.reshape(C, Fn * len(subs), 2)
    tri = triangulate(cal, flat, pixel_sigma=opts.pixel_sigma)
    shape = (Fn, len(subs))
    cal_part = np.zeros(shape + (3, 3))
    if opts.with_calibration_covariance:
        both = triangulate(cal, flat, pixel_sigma=opts.pixel_sigma, with_calibration_covariance=True)
        cal_part = (both.cov - tri.cov).reshape(shape + (3, 3))
    full = np.array([[np.isfinite(uv[f, list(sub)]).all() for sub in subs] for f in range(Fn)])
    usable = (tri.status.reshape(shape) == OK) & (tri.rms_px.reshape(shape) <= opts.gate_px) & full
    return (subs, tri.X.reshape(shape + (3,)), tri.cov.reshape(shape + (3, 3)), tri.rms_px.reshape(shape), usable,
            cal_part)


def _least_rms(k_order, rms, usable):
    """The usable subset of least reprojection RMS (all cameras first when usable), or None."""
    if usable[0]:
        return 0
    ks = [k for k in k_order if usable[k]]
    return min(ks, key=lambda k: rms[k]) if ks else None


def _choose(k_order, X, cov, rms, usable, x_pred, P_pred, gate):
    """The measurement of one frame: all cameras if usable and gated, else the gated subset of least rms."""
    best = None
    for k in k_order:
        if not usable[k]:
            continue
        if x_pred is not None:
            innov = X[k] - x_pred[:3]
            if float(innov @ np.linalg.solve(P_pred[:3, :3] + cov[k], innov)) > gate:
                continue
        if k == 0:
            return 0
        if best is None or rms[k] < rms[best]:
            best = k
    return best


def track(cal: Calibration, frames: list[int], uv: Array, opts: TrackerOptions | None = None) -> list[TrackPoint]:
    """Track through ``frames`` (F,) with detections ``uv`` (F, C, 2) (NaN: not detected).  One
    :class:`TrackPoint` per frame, in the rig frame cam0 (module docstring).  With ``opts.q`` None the
    process noise is the one of :data:`Q_GRID` that maximises the likelihood of the innovations
    (:func:`estimate_q`)."""
    opts = opts or TrackerOptions()
    candidates = _candidates(cal, np.asarray(uv, dtype=float), opts)
    q = opts.q if opts.q is not None else estimate_q(cal, frames, uv, opts, candidates)
    return _filter(cal, frames, np.asarray(uv, dtype=float), opts, q, candidates)[0]


def estimate_q(cal: Calibration, frames: list[int], uv: Array, opts: TrackerOptions, candidates=None) -> float:
    """The process noise (white acceleration spectral density, units^2/s^3) of :data:`Q_GRID` with the
    largest innovation log-likelihood ``-1/2 sum (nu^T S^-1 nu + log det S)`` per filter update (the
    maximum-likelihood choice of a Kalman filter's noise, Bar-Shalom et al. 2001, 11.6), on the
    frames the filter updates with; a frame whose measurement the gate refuses costs the gate."""
    uv = np.asarray(uv, dtype=float)
    candidates = candidates or _candidates(cal, uv, opts)
    best, best_ll = Q_GRID[0], -np.inf
    for q in Q_GRID:
        _, ll = _filter(cal, frames, uv, opts, float(q), candidates)
        if ll > best_ll:
            best, best_ll = float(q), ll
    return best


def _filter(cal: Calibration, frames: list[int], uv: Array, opts: TrackerOptions, q: float,
            candidates) -> tuple[list[TrackPoint], float]:
    """The filter with process noise ``q``: the track and its innovation log-likelihood per frame."""
    dt = 1.0 / opts.fps
    F, Q = _cv_matrices(dt, q)
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    subs, Xs, covs, rmss, usable, cal_parts = candidates
    loglik, n_terms = 0.0, 0
    cal_part = np.zeros((3, 3))
    order = list(range(len(subs)))
    x = P = None
    missing = rejected = 0
    out: list[TrackPoint] = []
    prev_frame = None
    for i, frame in enumerate(frames):
        steps = 1 if prev_frame is None else max(int(frame - prev_frame), 1)
        prev_frame = frame
        if x is not None:
            for _ in range(steps):
                x = F @ x
                P = F @ P @ F.T + Q
        k = _choose(order, Xs[i], covs[i], rmss[i], usable[i], x, P, opts.gate_chi2)
        status = "measured"
        if k is None and x is not None and usable[i].any():
            loglik -= 0.5 * opts.gate_chi2                   # a refused measurement: at least the gate
            n_terms += 1
            rejected += 1
            if rejected >= opts.reacquire_after:          # the model lost the target, the cameras did not
                k = _least_rms(order, rmss[i], usable[i])
                x = P = None
        else:
            rejected = 0
        if k is None:
            missing += 1
            if x is None or missing > opts.max_missing:
                x = P = None
                nan3 = np.full(3, np.nan)
                out.append(TrackPoint(frame, frame * dt, nan3, nan3, nan3, nan3, float("nan"), [], "lost"))
                continue
            status, cams, rms = "predicted", [], float("nan")
        else:
            X, R, rms, cal_part = Xs[i, k], covs[i, k], float(rmss[i, k]), cal_parts[i, k]
            cams = [cal.camera_names[c] for c in subs[k] if np.isfinite(uv[i, c]).all()]
            missing = 0
            if x is None:                # (re-)acquisition: position measured, velocity unknown
                x = np.r_[X, np.zeros(3)]
                P = np.zeros((6, 6))
                P[:3, :3] = R
                P[3:, 3:] = np.eye(3) * 1e12
            else:
                S = H @ P @ H.T + R
                nu = X - H @ x
                loglik -= 0.5 * (float(nu @ np.linalg.solve(S, nu)) + float(np.linalg.slogdet(S)[1]))
                n_terms += 1
                K = np.linalg.solve(S, H @ P).T
                x = x + K @ nu
                P = (np.eye(6) - K @ H) @ P
                P = 0.5 * (P + P.T)
        sd = np.sqrt(np.maximum(np.diag(P), 0.0))
        sd[:3] = np.sqrt(np.maximum(np.diag(P[:3, :3] + cal_part), 0.0))   # the calibration's error does not average out
        out.append(TrackPoint(frame, frame * dt, x[:3].copy(), x[3:].copy(), sd[:3], sd[3:], rms, cams, status))
    return out, (loglik / n_terms if n_terms else -np.inf)
