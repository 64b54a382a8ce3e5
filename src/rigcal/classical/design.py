"""Design of the calibration point set of a volumetric (DLT) rig calibration, before any data is taken.

Perez, Cho & Asfour (IJARS 2009) calibrate a stereo camera from n = 7..21 robot positions and find that
a set spread systematically through the workspace beats a random one, and that the error stops
improving beyond about n = 9..11.  This module predicts that from the covariance and checks it by
simulation, for a rig of known (planned or calibrated) cameras and a box-shaped workspace.

Each camera is calibrated from the n points as a projective camera ``P`` (3x4, ``m34 = 1``: 11
parameters, the DLT model: pinhole with skew, no distortion) by maximum likelihood; with pixel noise
``sigma`` its covariance is ``Sigma_P = sigma^2 (J_P^T J_P)^-1`` (J_P the derivative of the n points'
pixels).  A test point X measured in both cameras (pixel noise sigma again) is triangulated by
maximum likelihood; to first order its error covariance is::

    Cov(X) = sigma^2 N^-1 + sum_c G_c Sigma_P,c G_c^T,   N = H_X^T H_X,   G_c = N^-1 H_X,c^T H_P,c

(H the pixel derivatives with respect to X and to camera c's P).  The *predicted error* of a point set
is the RMS over test points spread through the workspace of ``sqrt(trace Cov(X))``.  The simulation
draws the noise ``trials`` times, calibrates each camera (linear DLT, then Gauss-Newton on the 11
parameters, batched over trials), triangulates the noisy test pixels and takes the RMS 3-D error.

Strategies: ``random`` (uniform in the box; a new set each trial, the prediction averaged over the
sets), ``grid`` (a regular 3-D lattice of the box, thinned to n by farthest-point sampling from a
corner), ``optimal`` (greedy: from the grid's first 6 points, add the candidate that lowers the
predicted error most).  Only points both cameras see (in front, inside the image) are used.  The
recommended n is the smallest whose predicted error is within :data:`RECOMMEND_WITHIN` of the largest
n's (more points beyond it buy less than that).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import DegenerateDataError, InputError
from rigcal.result import Calibration

Array = NDArray[np.float64]

STRATEGIES = ("grid", "random", "optimal")
RECOMMEND_WITHIN = 0.10
GN_ITERATIONS = 6


@dataclass
class DesignRow:
    """One line of the design table: n points, the strategy, predicted and simulated RMS 3-D error."""

    n: int
    strategy: str
    predicted: float
    simulated: float


@dataclass
class DesignStudy:
    rows: list[DesignRow]
    recommended_n: int
    strategy: str
    pixel_sigma: float
    trials: int
    designed_points: dict[int, Array]      # n -> (n, 3) the designed set

    def to_dict(self) -> dict:
        return {"strategy": self.strategy, "pixel_sigma": self.pixel_sigma, "trials": self.trials,
                "recommended_n": self.recommended_n,
                "rows": [{"n": r.n, "strategy": r.strategy, "predicted": r.predicted, "simulated": r.simulated}
                         for r in self.rows],
                "designed_points": {str(n): p.tolist() for n, p in self.designed_points.items()}}


def _cameras(cal: Calibration, origin: Array | None = None) -> tuple[Array, list[tuple[int, int]]]:
    """The 3x4 matrices ``K [R | t]`` (C, 3, 4), m34 = 1, in the design frame (module docstring) moved to
    ``origin`` (its point ``origin`` the new zero).  m34 is the depth of the frame's origin in the camera:
    the origin must be in front of every camera (the volume's centre is; the world's own origin, at a
    camera or behind it, would flip the sign of m34 = 1 or divide by zero)."""
    if len(cal.cameras) < 2:
        raise InputError("design: the calibration has one camera; a volumetric design needs two or more")
    stations = [T for T in cal.T_cam0_object if T is not None]
    T0 = np.asarray(stations[0], dtype=float) if stations else np.eye(4)
    shift = np.eye(4)
    if origin is not None:
        shift[:3, 3] = origin
    P = []
    for cam, Tc in zip(cal.cameras, cal.T_cam_cam0):
        M = cam.K @ (np.asarray(Tc, dtype=float) @ T0 @ shift)[:3]
        if not M[2, 3] > 1e-9 * np.linalg.norm(M[2, :3]):
            raise DegenerateDataError(f"design: the volume's centre is not in front of camera {cam.name}: check "
                                      "the volume and the calibration's frame")
        P.append(M / M[2, 3])
    return np.stack(P), [c.image_size for c in cal.cameras]


def _project(P: Array, X: Array) -> Array:
    """Pixels (..., n, 2) of X (n, 3) or (..., n, 3) through P (..., 3, 4)."""
    x = X @ np.swapaxes(P[..., :, :3], -1, -2) + P[..., None, :, 3]
    return x[..., :2] / x[..., 2:]


def _visible(P: Array, sizes: list[tuple[int, int]], X: Array) -> NDArray[np.bool_]:
    ok = np.ones(len(X), bool)
    for Pc, (w, h) in zip(P, sizes):
        depth = X @ Pc[2, :3] + Pc[2, 3]
        uv = _project(Pc, X)
        ok &= (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    return ok


def _jac_P(P: Array, X: Array) -> Array:
    """d uv / d (the 11 entries of P but m34), (..., 2n, 11), rows interleaved u, v."""
    Xh = np.concatenate([X, np.ones(X.shape[:-1] + (1,))], axis=-1)    # (..., n, 4)
    w = Xh @ P[..., 2, :, None]                                        # (..., n, 1)
    uv = _project(P, X)
    n = X.shape[-2]
    J = np.zeros(np.broadcast_shapes(P.shape[:-2], X.shape[:-2]) + (n, 2, 12))
    J[..., 0, 0:4] = Xh / w
    J[..., 1, 4:8] = Xh / w
    J[..., 0, 8:12] = -uv[..., 0:1] * Xh / w
    J[..., 1, 8:12] = -uv[..., 1:2] * Xh / w
    return J[..., :11].reshape(J.shape[:-3] + (2 * n, 11))


def _jac_X(P: Array, X: Array) -> Array:
    """d uv / d X (..., n, 2, 3)."""
    Xh = np.concatenate([X, np.ones(X.shape[:-1] + (1,))], axis=-1)
    w = (Xh @ P[..., 2, :, None])[..., 0]
    uv = _project(P, X)
    A = P[..., None, :2, :3]                                            # (..., 1, 2, 3)
    return (A - uv[..., :, :, None] * P[..., None, None, 2, :3]) / w[..., None, None]


def predicted_error(P: Array, X_cal: Array, X_test: Array, sigma: float) -> float:
    """RMS over the test points of ``sqrt(trace Cov(X))`` for calibration points X_cal (module docstring)."""
    C = len(P)
    N = np.zeros((len(X_test), 3, 3))
    HX = []
    for c in range(C):
        H = _jac_X(P[c], X_test)
        HX.append(H)
        N += np.swapaxes(H, 1, 2) @ H
    Ninv = np.linalg.inv(N)
    cov = sigma ** 2 * Ninv
    for c in range(C):
        J = _jac_P(P[c], X_cal)
        S = sigma ** 2 * np.linalg.inv(J.T @ J)
        HP = _jac_P(P[c], X_test[:, None, :]).reshape(len(X_test), 2, 11)
        G = Ninv @ np.swapaxes(HX[c], 1, 2) @ HP                      # (m, 3, 11)
        cov = cov + G @ S @ np.swapaxes(G, 1, 2)
    return float(np.sqrt(np.mean(np.einsum("mii->m", cov))))


def _dlt_batched(X: Array, uv: Array) -> Array:
    """Linear DLT (m34 = 1 after the homogeneous solve) of T point sets: X (T, n, 3), uv (T, n, 2) -> (T, 3, 4)."""
    T, n, _ = X.shape
    Xh = np.concatenate([X, np.ones((T, n, 1))], axis=-1)
    A = np.zeros((T, 2 * n, 12))
    A[:, 0::2, 0:4] = Xh
    A[:, 0::2, 8:12] = -uv[..., :1] * Xh
    A[:, 1::2, 4:8] = Xh
    A[:, 1::2, 8:12] = -uv[..., 1:] * Xh
    s = np.sqrt(np.mean(A ** 2, axis=1, keepdims=True)) + 1e-300        # column scaling for conditioning
    _, _, Vt = np.linalg.svd(A / s, full_matrices=False)
    p = Vt[:, -1] / s[:, 0]
    P = p.reshape(T, 3, 4)
    return P / P[:, 2:3, 3:4]


def _ml_cameras(X: Array, uv: Array) -> Array:
    """Maximum-likelihood projective cameras of T noisy point sets: DLT, then Gauss-Newton (batched)."""
    P = _dlt_batched(X, uv)
    for _ in range(GN_ITERATIONS):
        r = (_project(P, X) - uv).reshape(len(P), -1)
        J = _jac_P(P, X)
        step = np.linalg.solve(np.swapaxes(J, 1, 2) @ J, -(np.swapaxes(J, 1, 2) @ r[..., None]))[..., 0]
        P = P + np.concatenate([step, np.zeros((len(P), 1))], axis=1).reshape(-1, 3, 4)
    return P


def _triangulate_batched(P: Array, uv: Array) -> Array:
    """ML triangulation of test pixels uv (C, T, m, 2) with cameras P (C, T, 3, 4) -> (T, m, 3)."""
    C, T, m, _ = uv.shape
    A = np.concatenate([np.stack([P[c][:, None, 0, :] - uv[c][..., 0:1] * P[c][:, None, 2, :],
                                  P[c][:, None, 1, :] - uv[c][..., 1:2] * P[c][:, None, 2, :]], axis=-2)
                        for c in range(C)], axis=-2)                  # (T, m, 2C, 4): the linear start
    lhs, rhs = A[..., :3], -A[..., 3]
    X = np.linalg.solve(np.swapaxes(lhs, -1, -2) @ lhs, (np.swapaxes(lhs, -1, -2) @ rhs[..., None]))[..., 0]
    for _ in range(GN_ITERATIONS):
        N = np.zeros((T, m, 3, 3))
        g = np.zeros((T, m, 3))
        for c in range(C):
            H = _jac_X(P[c], X)                                        # (T, m, 2, 3)
            r = _project(P[c], X) - uv[c]
            N += np.swapaxes(H, -1, -2) @ H
            g += np.einsum("tmki,tmk->tmi", H, r)
        X = X - np.linalg.solve(N, g[..., None])[..., 0]
    return X


def simulated_error(P: Array, X_cal: Array, X_test: Array, sigma: float, trials: int,
                    rng: np.random.Generator) -> float:
    """RMS 3-D error of test points over ``trials`` noise draws (module docstring); X_cal (n, 3) or
    (trials, n, 3) (a set per trial)."""
    C = len(P)
    Xc = np.broadcast_to(X_cal, (trials,) + X_cal.shape[-2:]) if X_cal.ndim == 2 else X_cal
    P_hat = np.stack([_ml_cameras(Xc, _project(P[c], Xc) + rng.normal(0, sigma, Xc.shape[:-1] + (2,)))
                      for c in range(C)])                              # (C, T, 3, 4)
    uv = np.stack([_project(P[c], X_test) + rng.normal(0, sigma, (trials,) + X_test.shape[:-1] + (2,))
                   for c in range(C)])                                 # (C, T, m, 2)
    X = _triangulate_batched(P_hat, uv)
    return float(np.sqrt(np.mean(np.sum((X - X_test) ** 2, axis=-1))))


def _box_points(volume: Array, k: int) -> Array:
    axes = [np.linspace(volume[2 * i], volume[2 * i + 1], k) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _farthest(points: Array, n: int) -> Array:
    """n of ``points`` by farthest-point sampling from the first (deterministic)."""
    chosen = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    while len(chosen) < n:
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return points[chosen]


def _uniform(volume: Array, n: int, rng: np.random.Generator, P: Array, sizes, size: tuple = ()) -> Array:
    """Uniform points of the box that every camera sees: shape size + (n, 3)."""
    total = int(np.prod(size, dtype=int)) * n
    out = np.empty((0, 3))
    for _ in range(1000):
        cand = rng.uniform(volume[0::2], volume[1::2], (max(4 * total, 64), 3))
        out = np.concatenate([out, cand[_visible(P, sizes, cand)]])
        if len(out) >= total:
            return out[:total].reshape(size + (n, 3))
    raise DegenerateDataError("design: the cameras see (almost) none of the volume: check the volume and the "
                              "calibration's frame")


def check_volume(volume) -> Array:
    v = np.asarray(volume, dtype=float)
    if v.shape != (6,) or not np.isfinite(v).all() or np.any(v[1::2] <= v[0::2]):
        raise InputError("design: the volume must be X0,X1,Y0,Y1,Z0,Z1 with X0 < X1, Y0 < Y1, Z0 < Z1")
    return v


def design_study(cal: Calibration, volume, n_values, strategy: str = "grid", pixel_sigma: float = 0.5,
                 trials: int = 200, n_test: int = 300, seed: int = 0) -> DesignStudy:
    """The table of n vs predicted and simulated error for random sets and the ``strategy``'s designed
    sets (module docstring).  ``volume`` is X0,X1,Y0,Y1,Z0,Z1 in the calibration's object frame of its
    first station (the world of a volumetric calibration), or the rig frame cam0 without one."""
    if strategy not in STRATEGIES:
        raise InputError(f"unknown design strategy {strategy!r}; the strategies are {', '.join(STRATEGIES)}")
    volume = check_volume(volume)
    n_values = sorted(set(int(n) for n in n_values))
    if not n_values or n_values[0] < 6:
        raise InputError("design: the numbers of points must be >= 6 (a projection matrix needs 6)")
    if not (pixel_sigma > 0 and trials >= 2):
        raise InputError("design: pixel sigma must be > 0 and trials >= 2")
    # the study runs in a frame centred on the volume (errors do not depend on the frame's origin;
    # m34 = 1 needs an origin in front of the cameras), the designed points are given back in the world's
    centre = 0.5 * (volume[0::2] + volume[1::2])
    P, sizes = _cameras(cal, centre)
    volume = volume - np.repeat(centre, 2)
    try:
        study = _study(P, sizes, volume, n_values, strategy, pixel_sigma, trials, n_test, seed)
    except np.linalg.LinAlgError:
        raise DegenerateDataError("design: the test points cannot be triangulated from these cameras (their "
                                  "views of the volume are too alike: a short baseline against the volume's "
                                  "distance, or the volume on the cameras' baseline)") from None
    study.designed_points = {n: X + centre for n, X in study.designed_points.items()}
    return study


def _study(P: Array, sizes, volume: Array, n_values: list[int], strategy: str, pixel_sigma: float, trials: int,
           n_test: int, seed: int) -> DesignStudy:
    """:func:`design_study` in the volume's frame (``volume`` centred on zero)."""
    rng = np.random.default_rng(seed)
    X_test = _uniform(volume, n_test, rng, P, sizes)
    lattice = _box_points(volume, 7)
    lattice = lattice[_visible(P, sizes, lattice)]
    if len(lattice) < max(n_values):
        raise DegenerateDataError(f"design: the cameras see {len(lattice)} of the volume's 343 lattice points, fewer "
                                  f"than {max(n_values)}: check the volume")
    # corner-first farthest-point order of the visible lattice: the grid design of any n is its prefix
    order = _farthest(lattice[np.argsort(np.linalg.norm(lattice - lattice.mean(0), axis=1))[::-1]], len(lattice))
    rows, designed = [], {}
    greedy = list(order[:6])
    for n in n_values:
        sets = _uniform(volume, n, rng, P, sizes, (trials,))
        pred_r = float(np.sqrt(np.mean([predicted_error(P, s, X_test, pixel_sigma) ** 2 for s in sets])))
        sim_r = simulated_error(P, sets, X_test, pixel_sigma, trials, rng)
        rows.append(DesignRow(n, "random", pred_r, sim_r))
        if strategy == "random":
            continue
        if strategy == "grid":
            X_des = order[:n]
        else:
            cand = np.concatenate([lattice, _uniform(volume, 300, rng, P, sizes)])
            while len(greedy) < n:
                errs = [predicted_error(P, np.vstack([greedy, c[None]]), X_test[:100], pixel_sigma) for c in cand]
                greedy.append(cand[int(np.argmin(errs))])
            X_des = np.array(greedy[:n])
        designed[n] = X_des
        rows.append(DesignRow(n, strategy, predicted_error(P, X_des, X_test, pixel_sigma),
                              simulated_error(P, X_des, X_test, pixel_sigma, trials, rng)))
    chosen = [r for r in rows if r.strategy == strategy]
    best = chosen[-1].predicted
    recommended = next(r.n for r in chosen if r.predicted <= (1 + RECOMMEND_WITHIN) * best)
    return DesignStudy(rows, recommended, strategy, float(pixel_sigma), int(trials), designed)
