"""Closed-form initial values for Stage 1: intrinsics, per-view poses, rig extrinsics, station poses.

* Planar target: Zhang, "A flexible new technique for camera calibration", MSR-TR-98-71 (1998):
  per-view homographies ``H ~ K [r1 r2 t]`` give two linear constraints each on
  ``B = K^-T K^-1``; K follows in closed form (appendix B), the poses from ``K^-1 H``.
* 3-D target: DLT of the 3x4 projection matrix per view (Hartley & Zisserman, MVG, 7.1), then the
  RQ decomposition ``P[:, :3] = K R``.
* Rig extrinsics ``T_cam_cam0`` by robust averaging of ``T_cam_object(s) @ T_cam0_object(s)^-1`` over the
  stations both cameras see, so a single bad station cannot spoil it.

Distortion starts at zero: the bundle adjustment estimates it.  A wide lens (fisheye, omni:
``Lens.wide``) is initialised by :mod:`rigcal.calib.wide_init` instead: a focal-length search over the
unprojection of its base model, as Zhang's homographies of pixels fail beyond 90 degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.focal_sweep import PARALLEL_DEG, planes_parallel, sweep_focal
from rigcal.calib.planar_views import padded as _padded
from rigcal.calib.planar_views import poses_from_homographies
from rigcal.calib.wide_init import initialise_wide
from rigcal.camera import CameraModel, lens_model
from rigcal.dataset import Dataset
from rigcal.errors import DegenerateDataError

Array = NDArray[np.float64]

MIN_POINTS_HOMOGRAPHY = 4
MIN_POINTS_DLT = 6


class InitialisationError(DegenerateDataError):
    """The data do not allow a closed-form start (too few views or points, degenerate geometry)."""


@dataclass
class InitialGuess:
    cameras: list[CameraModel]
    T_cam_cam0: list[Array]              # per camera, [0] = identity
    T_cam0_object: list[Array | None]    # per station; None where no camera could locate the target
    T_cam_object: list[list[Array | None]]   # [camera][station] per-view poses used
    #: the board warp's coefficients to start from (None: a flat board; used when Stage 1 estimates one)
    #: and the board extent ``(lo, hi)`` they are normalised over (None: the extent of the data's points;
    #: a re-solve over a subset of a calibration's points must keep the calibration's)
    warp: Array | None = None
    warp_extent: tuple[Array, Array] | None = None
    #: (M,) the observations a warm start takes as inliers (a calibration of the same observations with
    #: other terms): the first solve uses them, the rejection rounds test every point again (None: all)
    inlier: NDArray[np.bool_] | None = None


def target_plane_frame(points: Array) -> tuple[Array, bool]:
    """``T_plane_object`` that puts a planar target into z = 0, and whether the target is planar.

    The plane is the least-squares plane of the points; planar means the out-of-plane spread is below
    1e-9 of the target size.
    """
    c = points.mean(axis=0)
    _, s, Vt = np.linalg.svd(points - c, full_matrices=False)
    size = s[0] if s.size else 0.0
    planar = s.size < 3 or s[-1] <= 1e-9 * max(size, 1e-300)
    if np.ptp(points[:, 2]) <= 1e-12 * max(1.0, np.abs(points).max()):
        return np.eye(4), True   # already z = const: keep the object frame (up to a z shift)
    R = Vt.copy()
    if np.linalg.det(R) < 0:
        R[2] *= -1
    return geo.transform_from_Rt(R, -R @ c), bool(planar)


def _v(H: Array, i: int, j: int) -> Array:
    """Zhang's v_ij vector with h_i^T B h_j = v_ij^T b, b = (B11, B12, B22, B13, B23, B33)."""
    hi, hj = H[..., :, i], H[..., :, j]
    return np.stack([hi[..., 0] * hj[..., 0], hi[..., 0] * hj[..., 1] + hi[..., 1] * hj[..., 0],
                     hi[..., 1] * hj[..., 1], hi[..., 2] * hj[..., 0] + hi[..., 0] * hj[..., 2],
                     hi[..., 2] * hj[..., 1] + hi[..., 1] * hj[..., 2], hi[..., 2] * hj[..., 2]], axis=-1)


def zhang_intrinsics(H: Array, image_size: tuple[int, int], zero_skew: bool = True) -> Array:
    """Camera matrix K from homographies (n, 3, 3) of a planar target (Zhang 1998, section 3.1).

    The homographies are first expressed in pixel coordinates centred and scaled by the image size,
    which conditions the linear system.  With ``zero_skew`` the constraint B12 = 0 is added (exact for
    a zero-skew camera, and it makes 2 views sufficient).  If the closed form is degenerate (fewer
    than 3 general views, or B not positive definite because of noise/distortion), the principal
    point is fixed at the image centre and only fx, fy are solved.
    """
    w, h = image_size
    s = max(w, h)
    N = np.array([[1.0 / s, 0, -(w - 1) / 2 / s], [0, 1.0 / s, -(h - 1) / 2 / s], [0, 0, 1]])
    Hn = N @ H
    Hn = Hn / np.linalg.norm(Hn, axis=(1, 2), keepdims=True)
    rows = np.concatenate([_v(Hn, 0, 1), _v(Hn, 0, 0) - _v(Hn, 1, 1)], axis=0)
    if zero_skew:
        rows = np.concatenate([rows, np.array([[0, 1.0, 0, 0, 0, 0]]) * np.abs(rows).max()], axis=0)
    K = None
    if len(H) >= 3 or (zero_skew and len(H) >= 2):
        _, _, Vt = np.linalg.svd(rows, full_matrices=False)
        b = Vt[-1]
        K = _k_from_b(b)
    if K is None:
        K = _focal_only(Hn)
    if K is None:
        if planes_parallel(H, image_size):
            raise InitialisationError("the views do not determine the focal length: all target planes are "
                                      f"parallel (their normals within {PARALLEL_DEG:g} degrees); tilt the target")
        raise InitialisationError("the closed form gives no focal length (strong distortion bends the "
                                  "homographies)")
    return np.linalg.inv(N) @ K


def _k_from_b(b: Array) -> Array | None:
    """Zhang's appendix B: K from b = (B11, B12, B22, B13, B23, B33) (up to scale); None if invalid."""
    B11, B12, B22, B13, B23, B33 = b
    den = B11 * B22 - B12 ** 2
    if abs(den) < 1e-300 or abs(B11) < 1e-300:
        return None
    v0 = (B12 * B13 - B11 * B23) / den
    lam = B33 - (B13 ** 2 + v0 * (B12 * B13 - B11 * B23)) / B11
    if lam / B11 <= 0 or lam * B11 / den <= 0:
        return None
    alpha = np.sqrt(lam / B11)
    beta = np.sqrt(lam * B11 / den)
    gamma = -B12 * alpha ** 2 * beta / lam
    u0 = gamma * v0 / beta - B13 * alpha ** 2 / lam
    return np.array([[alpha, gamma, u0], [0, beta, v0], [0, 0, 1.0]])


def _focal_only(Hn: Array) -> Array | None:
    """fx, fy with the principal point at the (normalised) origin and zero skew.

    With K = diag(fx, fy, 1), B = diag(1/fx^2, 1/fy^2, 1) and the two Zhang constraints per view are
    linear in (1/fx^2, 1/fy^2) with a known right-hand side.
    """
    v01, v00, v11 = _v(Hn, 0, 1), _v(Hn, 0, 0), _v(Hn, 1, 1)
    A = np.concatenate([v01[:, [0, 2]], (v00 - v11)[:, [0, 2]]])
    y = -np.concatenate([v01[:, 5], (v00 - v11)[:, 5]])
    sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    if np.any(sol <= 0):
        return None
    return np.diag([1 / np.sqrt(sol[0]), 1 / np.sqrt(sol[1]), 1.0])


def _planar_start(H: Array, template: CameraModel, xy: list[Array], uv: list[Array], estimate_skew: bool):
    """``(K, T_cam_plane)`` of Zhang's closed form when it gives a K, else ``(None, (camera, T_cam_plane))``
    of the focal-length search (:mod:`rigcal.calib.focal_sweep`): for strong lenses, whose distortion bends
    the homographies so that B is not positive definite; truly parallel target planes raise
    :class:`InitialisationError`."""
    size = template.image_size
    if planes_parallel(H, size):
        # no focal length follows from parallel planes, whatever the closed form makes of the noise
        raise InitialisationError(f"camera {template.name}: the views do not determine the focal length: all "
                                  f"target planes are parallel (their normals within {PARALLEL_DEG:g} degrees); "
                                  "tilt the target")
    try:
        K = zhang_intrinsics(H, size, zero_skew=not estimate_skew)
    except InitialisationError:
        K = None
    if K is not None and K[0, 0] > 0 and K[1, 1] > 0:
        # a strong lens bends the homographies, but where Zhang still gives a K the bundle adjustment
        # converges from it (measured: docs/model-check.md)
        return K, poses_from_homographies(K, H)
    return None, sweep_focal(template, xy, uv)


def dlt_projection(X: Array, uv: Array, mask: Array) -> Array:
    """Normalised DLT of 3x4 projection matrices, batched over views: X (V, n, 3), uv (V, n, 2)."""
    m = mask[..., None].astype(float)
    cnt = np.maximum(m.sum(1), 1.0)
    cX = (X * m).sum(1) / cnt
    cu = (uv * m).sum(1) / cnt
    sX = np.sqrt(3) / np.maximum((np.linalg.norm(X - cX[:, None], axis=-1) * mask).sum(1) / cnt[:, 0], 1e-300)
    su = np.sqrt(2) / np.maximum((np.linalg.norm(uv - cu[:, None], axis=-1) * mask).sum(1) / cnt[:, 0], 1e-300)
    Xn = (X - cX[:, None]) * sX[:, None, None]
    un = (uv - cu[:, None]) * su[:, None, None]
    Xh = np.concatenate([Xn, np.ones(Xn.shape[:-1] + (1,))], -1)
    z = np.zeros_like(Xh)
    r1 = np.concatenate([Xh, z, -un[..., :1] * Xh], -1) * m
    r2 = np.concatenate([z, Xh, -un[..., 1:] * Xh], -1) * m
    A = np.concatenate([r1, r2], axis=1)
    _, vecs = np.linalg.eigh(np.swapaxes(A, 1, 2) @ A)
    Pn = vecs[:, :, 0].reshape(-1, 3, 4)
    TX = np.zeros((len(X), 4, 4))
    TX[:, :3, :3] = sX[:, None, None] * np.eye(3)
    TX[:, :3, 3] = -sX[:, None] * cX
    TX[:, 3, 3] = 1
    Tu = np.zeros((len(X), 3, 3))
    Tu[:, :2, :2] = su[:, None, None] * np.eye(2)
    Tu[:, :2, 2] = -su[:, None] * cu
    Tu[:, 2, 2] = 1
    return np.linalg.inv(Tu) @ Pn @ TX


def decompose_projection(P: Array) -> tuple[Array, Array]:
    """K (K[2, 2] = 1) and ``T_cam_object`` from a 3x4 projection matrix ``P = lambda K [R | t]``.

    The sign of P is fixed so that det(P[:, :3]) > 0 (a proper rotation); then the RQ decomposition
    gives ``P[:, :3] = K' R`` with positive diagonal, ``lambda = K'[2, 2]`` and ``t = K'^-1 P[:, 3]``.
    """
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    Kp, R = geo.rq(P[:, :3])
    t = np.linalg.solve(Kp, P[:, 3])
    return Kp / Kp[2, 2], geo.transform_from_Rt(R, t)


#: a view whose points' second principal extent is below this fraction of the first lies on a line:
#: it determines no homography (nor pose), and left in it would spoil Zhang's closed form for all
COLLINEAR_TOL = 1e-3


def _span_planes(point_sets: list[Array]) -> NDArray[np.bool_]:
    """Per set of (n_i, d) points (d = 2 or 3): True when they are not all on one line (up to
    :data:`COLLINEAR_TOL`), all sets at once.

    The second singular value of the centred points against the first: the square roots of the
    scatter matrix's eigenvalues (batched d x d problems over the zero-padded sets)."""
    if not point_sets:
        return np.zeros(0, bool)
    d = point_sets[0].shape[1]
    counts = np.array([len(p) for p in point_sets])
    P = np.zeros((len(point_sets), int(counts.max()), d))
    mask = np.arange(P.shape[1])[None, :] < counts[:, None]
    P[mask] = np.concatenate(point_sets)
    C = (P - P.sum(axis=1, keepdims=True) / counts[:, None, None]) * mask[..., None]
    ev = np.linalg.eigvalsh(np.einsum("nli,nlj->nij", C, C))[:, ::-1]
    return (ev[:, 0] > 0) & (ev[:, 1] > COLLINEAR_TOL ** 2 * ev[:, 0])


def initialise(dataset: Dataset, terms: tuple[str, ...] | None | Sequence[tuple[str, ...] | None],
               estimate_skew: bool = False, model: str | Sequence[str] = "callab") -> InitialGuess:
    """Initial intrinsics of every camera (lens ``model`` with ``terms``, None: the model's default;
    either one for every camera or a list, one per camera), per-view poses, rig extrinsics and station
    poses.

    Views with too few points, or whose target or image points lie on one line, are left without a
    pose (their stations are not solved unless another camera locates them)."""
    n_cam = dataset.n_cameras
    models = [model] * n_cam if isinstance(model, str) else list(model)
    per_terms = list(terms) if terms is not None and len(terms) and not isinstance(terms[0], str) else \
        [terms] * n_cam
    if len(models) != n_cam or len(per_terms) != n_cam:
        raise ValueError(f"{len(models)} models and {len(per_terms)} term lists for {n_cam} cameras")
    obj_all = np.concatenate([v.object_points for s in dataset.stations for v in s.views if v.n_points])
    T_plane_object, planar = target_plane_frame(obj_all)
    n_st = dataset.n_stations
    cameras: list[CameraModel] = []
    T_cam_object: list[list[Array | None]] = []
    for c in range(n_cam):
        model = models[c]
        lens = lens_model(model)
        terms = lens.check_terms(lens.default_terms if per_terms[c] is None else per_terms[c])
        coeffs = {p: 0.0 for p in lens.params_of_terms(terms)}
        size = dataset.image_size(c)
        name = dataset.camera_names[c]
        idx = [s for s in range(n_st) if dataset.stations[s].views[c].n_points >=
               (MIN_POINTS_HOMOGRAPHY if planar else MIN_POINTS_DLT)]
        spread = (_span_planes([dataset.stations[s].views[c].object_points for s in idx])
                  & _span_planes([dataset.stations[s].views[c].image_points for s in idx]))
        idx = [s for s, ok in zip(idx, spread) if ok]
        poses: list[Array | None] = [None] * n_st
        if lens.wide:
            need = 3 if planar else 1
            if len(idx) < need:
                raise InitialisationError(f"camera {name}: {len(idx)} usable views; at least {need} are needed")
            obj = [dataset.stations[s].views[c].object_points for s in idx]
            if planar:
                obj = [geo.transform_points(T_plane_object, o)[:, :2] for o in obj]
            src, dst, mask = _padded(obj, [dataset.stations[s].views[c].image_points for s in idx])
            template = CameraModel(size[0], size[1], 1.0, 1.0, 0.0, 0.0, 0.0, terms, dict(coeffs), name, model=model)
            cam, T_cam_view, _ = initialise_wide(template, src, dst, mask, planar)
            for k, s in enumerate(idx):
                poses[s] = T_cam_view[k] @ T_plane_object if planar else T_cam_view[k]
            cameras.append(cam)
            T_cam_object.append(poses)
            continue
        if planar:
            if len(idx) < 3:
                raise InitialisationError(
                    f"camera {name}: {len(idx)} usable views of the planar target; at least 3 are needed")
            xy = [geo.transform_points(T_plane_object, dataset.stations[s].views[c].object_points)[:, :2]
                  for s in idx]
            uv = [dataset.stations[s].views[c].image_points for s in idx]
            src, dst, mask = _padded(xy, uv)
            H = geo.homography_dlt(src, dst, mask)
            template = CameraModel(size[0], size[1], 1.0, 1.0, (size[0] - 1) / 2, (size[1] - 1) / 2, 0.0, terms,
                                   dict(coeffs), dataset.camera_names[c], model=model)
            K, T_cam_plane = _planar_start(H, template, xy, uv, estimate_skew)
            if K is None:            # the focal-length search's camera, with its radial coefficients
                cameras.append(T_cam_plane[0])
                T_cam_plane = T_cam_plane[1]
                for k, s in enumerate(idx):
                    poses[s] = T_cam_plane[k] @ T_plane_object
                T_cam_object.append(_imageable(poses, cameras[-1], dataset, c))
                continue
            for k, s in enumerate(idx):
                poses[s] = T_cam_plane[k] @ T_plane_object
        else:
            if len(idx) < 1:
                raise InitialisationError(f"camera {name}: no view with >= {MIN_POINTS_DLT} points of the 3-D target")
            X = [dataset.stations[s].views[c].object_points for s in idx]
            uv = [dataset.stations[s].views[c].image_points for s in idx]
            src, dst, mask = _padded(X, uv)
            P = dlt_projection(src, dst, mask)
            Ks = []
            for k, s in enumerate(idx):
                Kk, T = decompose_projection(P[k])
                Ks.append(Kk)
                poses[s] = T
            K = np.median(np.stack(Ks), axis=0)
        skew = K[0, 1] if estimate_skew else 0.0
        cameras.append(CameraModel(width=size[0], height=size[1], fx=K[0, 0], fy=K[1, 1], cx=K[0, 2],
                                   cy=K[1, 2], skew=skew, terms=terms, distortion=dict(coeffs), name=name,
                                   model=model))
        T_cam_object.append(_imageable(poses, cameras[-1], dataset, c))
    T_cam_cam0 = rig_extrinsics(T_cam_object, dataset.camera_names)
    T_cam0_object: list[Array | None] = []
    for s in range(n_st):
        est = None
        for c in range(n_cam):
            if T_cam_object[c][s] is not None:
                est = geo.invert_transform(T_cam_cam0[c]) @ T_cam_object[c][s]
                break
        T_cam0_object.append(est)
    return InitialGuess(cameras, T_cam_cam0, T_cam0_object, T_cam_object)


def _imageable(poses: list[Array | None], camera: CameraModel, dataset: Dataset, c: int) -> list[Array | None]:
    """``poses`` with None for a view the start cannot image (a point behind the camera, a pixel the start
    camera cannot project): its station then starts from another camera's view or is left unsolved,
    rather than making the first cost infinite."""
    out = list(poses)
    for s, T in enumerate(poses):
        if T is None:
            continue
        X = dataset.stations[s].views[c].object_points
        p = X @ T[:3, :3].T + T[:3, 3]
        if np.any(p[:, 2] <= 0) or not np.all(np.isfinite(camera.project(p))):
            out[s] = None
    if not any(T is not None for T in out) and any(T is not None for T in poses):
        return list(poses)              # nothing would be left: the solve says what is wrong
    return out


def rig_extrinsics(T_cam_object: list[list[Array | None]], names: list[str]) -> list[Array]:
    """``T_cam_cam0`` for every camera by robust averaging over shared stations.

    Cameras that share no station with cam0 are linked through another camera already placed
    (T_c_cam0 = T_c_k @ T_k_cam0).  A camera that cannot be linked raises InitialisationError.
    """
    n_cam = len(T_cam_object)
    placed: dict[int, Array] = {0: np.eye(4)}
    while len(placed) < n_cam:
        progress = False
        for c in range(n_cam):
            if c in placed:
                continue
            for k in list(placed):
                rel = [T_cam_object[c][s] @ geo.invert_transform(T_cam_object[k][s])
                       for s in range(len(T_cam_object[c]))
                       if T_cam_object[c][s] is not None and T_cam_object[k][s] is not None]
                if rel:
                    T_c_k, _ = geo.robust_average_transforms(np.stack(rel))
                    placed[c] = T_c_k @ placed[k]
                    progress = True
                    break
        if not progress:
            missing = [names[c] for c in range(n_cam) if c not in placed]
            raise InitialisationError(
                f"camera(s) {', '.join(missing)} share no station with the rest of the rig: "
                "their pose relative to the rig cannot be determined")
    return [placed[c] for c in range(n_cam)]
