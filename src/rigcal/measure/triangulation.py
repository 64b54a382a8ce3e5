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
from rigcal.result import Calibration, ModelSet

Array = NDArray[np.float64]

METHODS = ("linear", "iterative", "midpoint", "ml")
ITERATIVE_ROUNDS = 5
ML_ITERATIONS = 20
#: rays nearly parallel: the condition number of H_X^T H_X above this
PARALLEL_COND = 1e12

OK, TOO_FEW, PARALLEL = "ok", "seen by fewer than 2 cameras", "rays nearly parallel"
STATUSES = (OK, TOO_FEW, PARALLEL)


@dataclass
class Triangulation:
    """Points ``X`` (M, 3) in the measurement frame, their covariance ``cov`` (M, 3, 3), the pixel RMS of
    their reprojection ``rms_px`` (M,), the number of cameras ``n_cameras`` (M,) and ``status`` (M,)
    (:data:`OK`, :data:`TOO_FEW`, :data:`PARALLEL`); X and cov are NaN where status is not OK."""

    X: Array
    cov: Array
    rms_px: Array
    n_cameras: NDArray[np.int64]
    status: NDArray[np.object_]          # the status strings (one shared object each)

    @property
    def std(self) -> Array:
        """(M, 3) standard deviations of X, Y, Z."""
        return np.sqrt(np.maximum(np.einsum("mii->mi", self.cov), 0.0))


@dataclass
class _Rig:
    """What triangulation needs of a rig read from another tool's file: its cameras and extrinsics."""

    cameras: list
    camera_names: list
    T_cam_cam0: list
    T_cam0_object: list
    covariance: object = None


def _models_as_rig(models: ModelSet, station: int | None, pixel_sigma: float | None,
                   with_calibration_covariance: bool) -> _Rig:
    """A :class:`ModelSet` without its calibration as the rig :func:`triangulate` works on; InputError
    for what it does not carry."""
    if pixel_sigma is None:
        raise InputError(f"{models.source or 'the model file'} carries no pixel noise: give pixel_sigma",
                         option="pixel_noise")
    if station is not None:
        raise InputError("a model file has no station frames: triangulate in the rig frame (station None)")
    if with_calibration_covariance:
        raise InputError("the calibration's part of the point covariance needs a rigcal calibration (the rig's "
                         "joint covariance); this file has none", option="with_calibration_covariance")
    return _Rig(list(models.cameras), list(models.camera_names), [np.asarray(T, float) for T in models.T_cam_cam0], [])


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


def triangulate(cal: Calibration | ModelSet, uv: ArrayLike, station: int | None = None, method: str = "ml",
                pixel_sigma: float | None = None, with_calibration_covariance: bool = False,
                inverse_model: bool = False) -> Triangulation:
    """Triangulate points from their pixels ``uv`` (C, M, 2) in the C cameras of ``cal`` (NaN: not seen).

    ``cal`` is a rigcal :class:`Calibration` or any :class:`ModelSet` (a rig read from another tool's files:
    ``rigcal.load``); a model set without its calibration carries no pixel noise (give ``pixel_sigma``), no
    station frames and no rig covariance (``with_calibration_covariance`` needs a rigcal calibration).

    ``station`` picks the measurement frame (the object frame of that station; None: the rig frame
    cam0).  ``pixel_sigma`` (pixels) defaults to the calibration's residual sigma.
    ``inverse_model=True`` back-projects the pixels for the start by the cameras' fitted inverse models
    (closed form, :mod:`rigcal.inverse_model`) instead of iterative undistortion (which still serves
    the pixels beyond the inverse model's region); ``ml`` then refines through the exact forward model
    either way.  A pixel where the distortion is not invertible counts
    as not seen.  See the module docstring for the methods and the covariance.  The work is done in
    chunks of :data:`CHUNK_POINTS` points: time and memory linear in M.
    """
    if method not in METHODS:
        raise InputError(f"unknown triangulation method {method!r}; the methods are {', '.join(METHODS)}")
    if isinstance(cal, ModelSet):
        if cal.calibration is not None:
            cal = cal.calibration
        else:
            cal = _models_as_rig(cal, station, pixel_sigma, with_calibration_covariance)
    uv = np.asarray(uv, dtype=float)
    C = len(cal.cameras)
    if uv.ndim != 3 or uv.shape[0] != C or uv.shape[2] != 2:
        raise InputError(f"triangulate: pixels must have shape ({C}, M, 2) (one row per camera), got {uv.shape}")
    if inverse_model:
        for cam in cal.cameras:
            if cam.inverse is None:
                raise InputError(f"camera {cam.name}: the calibration holds no inverse model (fit one when "
                                 "calibrating) for back-projection by the inverse model", option="inverse_model")
            cam.inverse.check_fits(cam.params, f"camera {cam.name}")
    if with_calibration_covariance and (cal.covariance is None or cal.covariance.matrix is None):
        raise InputError("the calibration has no covariance: the calibration part of the point covariance needs one")
    M = uv.shape[1]
    R, t = _frame_poses(cal, station)
    sigma2 = float(cal.covariance.sigma2) if pixel_sigma is None else float(pixel_sigma) ** 2
    X = np.empty((M, 3))
    cov = np.empty((M, 3, 3))
    rms = np.empty(M)
    n_cam = np.empty(M, dtype=np.int64)
    code = np.empty(M, dtype=np.int8)                  # index into STATUSES
    for a in range(0, M, CHUNK_POINTS):
        b = min(a + CHUNK_POINTS, M)
        n_cam[a:b], code[a:b] = _triangulate_chunk(cal, uv[:, a:b], R, t, method, sigma2, station,
                                                   with_calibration_covariance, inverse_model,
                                                   X[a:b], cov[a:b], rms[a:b])
    # an object array of the three interned strings: 8 bytes a point (a unicode array would take 112)
    return Triangulation(X, cov, rms, n_cam, np.array(STATUSES, dtype=object)[code])


def triangulate_rays(rays: list, T_cam_frame: ArrayLike) -> Array:
    """Linear triangulation (n, 3) of points every camera sees, from their undistorted normalised rays
    ``rays[c]`` (n, 2) in cameras with poses ``T_cam_frame`` (C, 4, 4) (frame -> camera): the ``linear``
    method of :func:`triangulate` without a calibration object (e.g. a camera and a projector calibrated
    separately).  Noise-free rays give the exact point."""
    T = np.asarray(T_cam_frame, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or len(rays) != T.shape[0] or len(rays) < 2:
        raise InputError(f"triangulate_rays: 2+ cameras, one (n, 2) ray array and one 4x4 pose each; got "
                         f"{len(rays)} ray arrays and poses of shape {T.shape}")
    rays = [np.asarray(r, dtype=float) for r in rays]
    n = rays[0].shape[0]
    X = _linear([(r[:, 0], r[:, 1]) for r in rays], np.ones((len(rays), n), bool), T[:, :3, :3], T[:, :3, 3])
    return np.stack(X, axis=-1)


# --------------------------------------------------------------------------------------------
# the numerics work on component arrays (one per coordinate, one entry per point) over chunks of
# CHUNK_POINTS points: every temporary stays in the CPU cache, and no (M, 3, 3) stack is multiplied
# --------------------------------------------------------------------------------------------

#: points per chunk: the few dozen temporaries of a chunk stay within a 2 MB cache
CHUNK_POINTS = 8192

Sym3 = list  # the 6 upper-triangle components (n00, n01, n02, n11, n12, n22) of symmetric 3x3 matrices


def _solve_sym3(n: Sym3, b: list) -> tuple[list, Sym3, Array]:
    """``X = N^-1 b`` for symmetric 3x3 ``N`` (components), by the adjugate; also ``N^-1`` and ``det N``."""
    n00, n01, n02, n11, n12, n22 = n
    c00 = n11 * n22 - n12 * n12
    c01 = n02 * n12 - n01 * n22
    c02 = n01 * n12 - n02 * n11
    c11 = n00 * n22 - n02 * n02
    c12 = n01 * n02 - n00 * n12
    c22 = n00 * n11 - n01 * n01
    det = n00 * c00 + n01 * c01 + n02 * c02
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_det = 1.0 / det
        inv = [c * inv_det for c in (c00, c01, c02, c11, c12, c22)]
        i00, i01, i02, i11, i12, i22 = inv
        X = [i00 * b[0] + i01 * b[1] + i02 * b[2], i01 * b[0] + i11 * b[1] + i12 * b[2],
             i02 * b[0] + i12 * b[1] + i22 * b[2]]
    return X, inv, det


def _zeros_sym(m: int) -> tuple[Sym3, list]:
    return [np.zeros(m) for _ in range(6)], [np.zeros(m) for _ in range(3)]


def _add(n: Sym3, g: list, terms: tuple, gs: tuple, sel: NDArray[np.bool_] | None) -> None:
    """``N += terms``, ``g += gs`` (components) on the points ``sel`` (None: all)."""
    for acc, add in zip(n + g, terms + gs):
        if sel is None:
            acc += add
        else:
            acc[sel] += add


def _accumulate(n: Sym3, g: list, rows: list, rhs: Array, sel: NDArray[np.bool_] | None) -> None:
    """``N += a a^T``, ``g += a rhs`` for one row ``a = rows`` (3 components), on the points ``sel`` (None: all)."""
    a0, a1, a2 = rows
    _add(n, g, (a0 * a0, a0 * a1, a0 * a2, a1 * a1, a1 * a2, a2 * a2), (a0 * rhs, a1 * rhs, a2 * rhs), sel)


def _linear(rays: list, seen: NDArray[np.bool_], R: Array, t: Array, rounds: int = 1) -> list:
    """Linear (rounds = 1) or Hartley-Sturm iterative triangulation (3 component arrays) of the normalised
    rays ``rays[c] = (x, y)`` (restricted to the points camera c sees, ``seen[c]``; None: none).

    Each camera gives the DLT rows ``x P3 - P1``, ``y P3 - P2`` (P = [R | t]); the point is finite (in
    front of the cameras), so X solves the rows' first three columns against minus the fourth in least
    squares: 3x3 normal equations, by the adjugate (the homogeneous 4x4 eigenvector costs 10x more).
    Hartley-Sturm divides each camera's rows by the depth ``P3 . X`` of the previous solution."""
    C, m = seen.shape
    X: list = [np.full(m, np.nan)] * 3
    weight: list = [None] * C
    for _ in range(rounds):
        n, g = _zeros_sym(m)
        for c in range(C):
            if rays[c] is None:
                continue
            sel = None if seen[c].all() else seen[c]
            x, y = rays[c]
            P = np.concatenate([R[c], t[c][:, None]], axis=1)
            for coord, k in ((x, 0), (y, 1)):
                a = [coord * P[2, j] - P[k, j] for j in range(4)]
                if weight[c] is not None:
                    a = [ai * weight[c] for ai in a]
                _accumulate(n, g, a[:3], -a[3], sel)
        X, _, _ = _solve_sym3(n, g)
        if rounds > 1:
            with np.errstate(invalid="ignore"):
                for c in range(C):
                    if rays[c] is None:
                        continue
                    depth = X[0] * R[c, 2, 0] + X[1] * R[c, 2, 1] + X[2] * R[c, 2, 2] + t[c, 2]
                    if not seen[c].all():
                        depth = depth[seen[c]]
                    ok = np.isfinite(depth) & (np.abs(depth) > 0)
                    weight[c] = np.where(ok, 1.0 / np.where(ok, np.abs(depth), 1.0), 1.0)
    return X


def _midpoint(rays: list, seen: NDArray[np.bool_], R: Array, t: Array) -> list:
    """The least-squares closest point (3 components) to the rays of the cameras that see each point:
    ``sum_c (I - d d^T) X = sum_c (I - d d^T) o_c`` (unit directions d, camera centres o_c)."""
    C, m = seen.shape
    n, g = _zeros_sym(m)
    for c in range(C):
        if rays[c] is None:
            continue
        sel = None if seen[c].all() else seen[c]
        x, y = rays[c]
        Rc = R[c]
        d = [x * Rc[0, j] + y * Rc[1, j] + Rc[2, j] for j in range(3)]      # R^T (x, y, 1)
        inv_len = 1.0 / np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        d = [di * inv_len for di in d]
        o = -Rc.T @ t[c]
        do = d[0] * o[0] + d[1] * o[1] + d[2] * o[2]
        terms = (1.0 - d[0] * d[0], -d[0] * d[1], -d[0] * d[2], 1.0 - d[1] * d[1], -d[1] * d[2], 1.0 - d[2] * d[2])
        rhs = (o[0] - d[0] * do, o[1] - d[1] * do, o[2] - d[2] * do)
        _add(n, g, terms, rhs, sel)
    X, _, det = _solve_sym3(n, g)
    bad = ~(np.abs(det) > 1e-300)
    return [np.where(bad, np.nan, xi) for xi in X]


def _camera_terms(cam, Rc: Array, tc: Array, X: list, u_obs: Array, v_obs: Array, jacobians: bool) -> tuple:
    """Residuals ``(ru, rv)`` of one camera at points X (components) and, with ``jacobians``, the rows of
    ``H_X = d (u, v) / d X`` (two lists of 3 components)."""
    P = [X[0] * Rc[j, 0] + X[1] * Rc[j, 1] + X[2] * Rc[j, 2] + tc[j] for j in range(3)]
    u, v, J_p, _ = cam.project_components(P[0], P[1], P[2], jacobians=jacobians)
    ru = u - u_obs
    rv = v - v_obs
    if not jacobians:
        return ru, rv, None, None
    Hu = [J_p[0][0] * Rc[0, k] + J_p[0][1] * Rc[1, k] + J_p[0][2] * Rc[2, k] for k in range(3)]
    Hv = [J_p[1][0] * Rc[0, k] + J_p[1][1] * Rc[1, k] + J_p[1][2] * Rc[2, k] for k in range(3)]
    return ru, rv, Hu, Hv


def _normal_terms(cal: Calibration, X: list, uv: Array, seen: NDArray[np.bool_], R: Array, t: Array,
                  jacobians: bool = True) -> tuple:
    """``H_X^T H_X`` (components), ``H_X^T r`` and the cost ``sum r^2`` (m,) over the cameras that see each
    point (without ``jacobians`` only the cost; inf where not finite)."""
    m = X[0].shape[0]
    n, g = _zeros_sym(m) if jacobians else (None, None)
    cost = np.zeros(m)
    with np.errstate(invalid="ignore", over="ignore"):
        for c, cam in enumerate(cal.cameras):
            s = seen[c]
            full = bool(s.all())
            if not (full or s.any()):
                continue
            Xs = X if full else [xi[s] for xi in X]
            uo = uv[c, :, 0] if full else uv[c, s, 0]
            vo = uv[c, :, 1] if full else uv[c, s, 1]
            ru, rv, Hu, Hv = _camera_terms(cam, R[c], t[c], Xs, uo, vo, jacobians)
            sel = None if full else s
            if sel is None:
                cost += ru * ru + rv * rv
            else:
                cost[sel] += ru * ru + rv * rv
            if jacobians:
                _accumulate(n, g, Hu, ru, sel)
                _accumulate(n, g, Hv, rv, sel)
    cost[~np.isfinite(cost)] = np.inf
    return n, g, cost


def _ml(cal: Calibration, X: list, uv: Array, seen: NDArray[np.bool_], R: Array, t: Array) -> list:
    """Gauss-Newton on the reprojection error from ``X`` (components), on the points still moving only; a
    step is kept where it lowers the point's cost (else halved, up to 8 times)."""
    X = [xi.copy() for xi in X]
    active = np.flatnonzero(np.isfinite(X[0]) & np.isfinite(X[1]) & np.isfinite(X[2]))
    _, _, cost = _normal_terms(cal, [xi[active] for xi in X], uv[:, active], seen[:, active], R, t, False)
    for _ in range(ML_ITERATIONS):
        if active.size == 0:
            break
        Xa = [xi[active] for xi in X]
        uva, seena = uv[:, active], seen[:, active]
        n, g, _ = _normal_terms(cal, Xa, uva, seena, R, t)
        delta, _, det = _solve_sym3(n, g)
        ok = np.isfinite(det) & (np.abs(det) > 0)
        for d in delta:
            ok &= np.isfinite(d)
        delta = [np.where(ok, -d, 0.0) for d in delta]
        step, todo, accepted = delta, ok.copy(), np.zeros(active.size, bool)
        idx = np.arange(active.size)
        for _ in range(8):
            sub = idx[todo]
            trial = [Xa[k][sub] + step[k][sub] for k in range(3)]
            _, _, new = _normal_terms(cal, trial, uva[:, sub], seena[:, sub], R, t, False)
            better = new <= cost[sub]
            b = sub[better]
            for k in range(3):
                Xa[k][b] = trial[k][better]
            cost[b] = new[better]
            accepted[b] = True
            todo[b] = False
            if not todo.any():
                break
            step = [0.5 * s_ for s_ in step]
        for k in range(3):
            X[k][active] = Xa[k]
        big = np.zeros(active.size, bool)
        for k in range(3):
            big |= np.abs(delta[k]) > 1e-12 * (1.0 + np.abs(Xa[k]))
        moving = accepted & big
        active, cost = active[moving], cost[moving]
    return X


def _rays(cal: Calibration, uv: Array, seen: NDArray[np.bool_], inverse_model: bool) -> list:
    """Per camera the undistorted normalised rays ``(x, y)`` of the pixels it sees (None: none); a pixel where
    the distortion is not invertible is marked not seen (``seen`` is updated in place)."""
    rays: list = [None] * len(cal.cameras)
    for c, cam in enumerate(cal.cameras):
        s = seen[c]
        if not s.any():
            continue
        full = bool(s.all())
        u = uv[c, :, 0] if full else uv[c, s, 0]
        v = uv[c, :, 1] if full else uv[c, s, 1]
        if inverse_model:
            x, y = cam.unproject_components(u, v)
            miss = ~(np.isfinite(x) & np.isfinite(y))
            if miss.any():                # beyond the inverse model's region: iterative undistortion there
                ray = cam.unproject(np.stack([u[miss], v[miss]], axis=-1))
                x[miss], y[miss] = ray[:, 0], ray[:, 1]
        else:
            ray = cam.unproject(np.stack([u, v], axis=-1))
            x, y = ray[:, 0], ray[:, 1]
        fine = np.isfinite(x) & np.isfinite(y)
        if not fine.all():
            seen[c, np.flatnonzero(s)[~fine]] = False
            x, y = x[fine], y[fine]
        rays[c] = (x, y) if x.size else None
    return rays


def _triangulate_chunk(cal: Calibration, uv: Array, R: Array, t: Array, method: str, sigma2: float,
                       station: int | None, with_calibration_covariance: bool, inverse_model: bool,
                       X: Array, cov: Array, rms: Array) -> tuple[NDArray[np.int64], NDArray[np.int8]]:
    """:func:`triangulate` on one chunk of m points: fills ``X`` (m, 3), ``cov`` (m, 3, 3), ``rms`` (m,) (NaN
    where the point is not measured); returns ``n_cam`` (m,) and the status codes (m,) (STATUSES)."""
    C, m = uv.shape[:2]
    X[:] = np.nan
    cov[:] = np.nan
    rms[:] = np.nan
    seen = np.isfinite(uv[..., 0]) & np.isfinite(uv[..., 1])
    rays = _rays(cal, uv, seen, inverse_model)
    n_cam = seen.sum(axis=0)
    good = n_cam >= 2
    status = np.where(good, STATUSES.index(OK), STATUSES.index(TOO_FEW)).astype(np.int8)
    if not good.any():
        return n_cam, status
    uv_g, seen_g = uv, seen
    if not good.all():                              # the points seen twice or more only
        for c in range(C):
            if rays[c] is not None:
                keep = good[seen[c]]
                rays[c] = (rays[c][0][keep], rays[c][1][keep]) if keep.any() else None
        uv_g, seen_g = uv[:, good], seen[:, good]
    if method == "midpoint":
        Xg = _midpoint(rays, seen_g, R, t)
    else:
        Xg = _linear(rays, seen_g, R, t, ITERATIVE_ROUNDS if method == "iterative" else 1)
    if method == "ml":
        Xg = _ml(cal, Xg, uv_g, seen_g, R, t)
    n, _, cost = _normal_terms(cal, Xg, uv_g, seen_g, R, t)
    _, inv, _ = _solve_sym3(n, [n[0]] * 3)

    def frobenius(a: Sym3) -> Array:
        return np.sqrt(a[0] ** 2 + a[3] ** 2 + a[5] ** 2 + 2.0 * (a[1] ** 2 + a[2] ** 2 + a[4] ** 2))

    with np.errstate(invalid="ignore", over="ignore"):
        # ||N||_F ||N^-1||_F >= the 2-norm condition number: the same test, without an SVD per point
        cond = frobenius(n) * frobenius(inv)
        rms_g = np.sqrt(cost / n_cam[good])
        valid_g = np.isfinite(Xg[0]) & np.isfinite(Xg[1]) & np.isfinite(Xg[2]) & (cond < PARALLEL_COND)
    gi = np.flatnonzero(good)
    status[gi[~valid_g]] = STATUSES.index(PARALLEL)
    vi = gi[valid_g]
    X[vi] = np.stack([xi[valid_g] for xi in Xg], axis=-1)
    rms[vi] = rms_g[valid_g]
    Ninv = np.empty((vi.size, 3, 3))
    for k, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        Ninv[:, i, j] = inv[k][valid_g]
        Ninv[:, j, i] = inv[k][valid_g]
    cov[vi] = sigma2 * Ninv
    if with_calibration_covariance and vi.size:
        cov[vi] += _calibration_part(cal, X[vi], seen[:, vi], R, t, station, Ninv)
    return n_cam, status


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
