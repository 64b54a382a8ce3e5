"""Projection uncertainty: how far the pixel of a fixed point may move because the intrinsics are uncertain.

The question (after mrcal's documentation, page "Projection uncertainty"): a calibration gives the
intrinsics ``theta`` with a covariance ``Sigma`` (Stage 1: ``sigma^2 (J^T J)^-1`` under Gaussian pixel
noise); a point seen at pixel ``q`` at some distance would, with another draw of the calibration
noise, be projected to a slightly different pixel.  The covariance of that pixel, to first order, is
what this module computes.  Two definitions of "the same point" are offered:

``frame="camera"`` (the default; works for any model with a covariance, e.g. an imported one)
    The point is held fixed **in the camera frame**: ``p = d * [x, y, 1]`` with ``(x, y)`` the
    undistorted normalised coordinates of ``q`` (``CameraModel.unproject``) and ``d`` the depth
    (camera-frame z, not the range along the ray).  Only the intrinsics move::

        C(q) = J_theta(p) Sigma J_theta(p)^T,     J_theta = d project(p) / d theta   (2 x P)

    Since the intrinsics act on the direction of ``p`` only (``x = X/Z``, ``y = Y/Z``), this ``C``
    does **not** depend on the distance: the argument is accepted for the boards variant and for a
    uniform interface.  It is the covariance of ``project_theta*(p) - project_theta(p)`` over
    re-calibrations ``theta*`` with ``p`` fixed in the camera's own frame.

``frame="boards"`` (mrcal's definition; needs the whole rigcal :class:`~rigcal.result.Calibration`)
    mrcal notes that the camera frame is itself only known through the observed calibration
    objects: a re-calibration that shifts the principal point also turns every board pose, so a
    point fixed relative to the *boards* (the physical world the calibration saw) is the meaningful
    one.  Following mrcal's "mean of the frames" construction, the point ``p`` (camera ``c``'s frame)
    is carried into the frame of each solved station's target, ``p_i = T_object_cam0[i] T_cam0_cam[c] p``,
    and back with the perturbed estimates, averaged over the stations::

        p*_cam0 = mean_i T*_cam0_object[i] p_i,    p* = T*_cam_cam0[c] p*_cam0,    q* = project_theta*(p*)

    The first-order covariance of ``q*`` uses the joint covariance of the intrinsics, the rig
    extrinsics and every station pose (with their cross-covariances, which the calibration keeps).
    This one depends on the distance: near the camera the uncertain board translations matter; at
    infinity only the rotations do.  It is usually smaller than the camera-frame one, because
    the part of an intrinsics error that a rotation of the camera frame absorbs (a principal-point
    shift against a turn of all the boards) does not count.

The derivatives come from :meth:`CameraModel.dx_project` (``J_theta`` w.r.t. the full parameter
vector, ``J_p`` w.r.t. the point); fixed parameters simply have zero rows and columns in ``Sigma``.
Pose perturbations follow the Stage 1 convention ``R <- exp([w]_x) R``, ``t <- t + d``.

Reported scalars: the RMS per axis ``sqrt(trace(C) / 2)`` (the std of u and of v, pooled; for
isotropic ``C`` the std of either coordinate) and the worst-direction std ``sqrt(lambda_max(C))``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.camera import CameraModel, pixel_grid
from rigcal.errors import InputError
from rigcal.geometry import chain_left_rotation, check_shape
from rigcal.result import Calibration, ModelSet, check_models
from rigcal.arguments import check_distance

Array = NDArray[np.float64]

__all__ = ["camera_frame_points", "check_covariance", "models_projection_covariance", "point_projection_covariance",
           "projection_covariance", "projection_covariance_boards", "projection_std", "camera_projection_std", "std_from_covariance", "projection_std_map",
           "nine_points", "FRAMES", "NoCovarianceError"]

#: the two definitions of "the same point" (module docstring)
FRAMES = ("camera", "boards")


class NoCovarianceError(InputError):
    """The model has no parameter covariance (e.g. a model imported without one)."""


# --------------------------------------------------------------------------------------------
# points and grids
# --------------------------------------------------------------------------------------------

def nine_points(camera: CameraModel) -> Array:
    """The 3 x 3 test pixels at 10 %, 50 % and 90 % of the width and height, (9, 2), row by row.

    Fractions are of the image extent ``[-0.5, width - 0.5]`` (pixel centres at integers), so 50 %
    is the image centre ``((w - 1) / 2, (h - 1) / 2)``.  Order: top row left to right, then the
    middle row, then the bottom row.
    """
    f = np.array([0.1, 0.5, 0.9])
    u = -0.5 + f * camera.width
    v = -0.5 + f * camera.height
    vv, uu = np.meshgrid(v, u, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def _check_distance(distance: float | None) -> float:
    d = math.inf if distance is None else float(distance)
    if not d > 0 or math.isnan(d):
        raise InputError(f"the distance must be positive (or None / inf for points at infinity), got {distance}")
    return d


def camera_frame_points(camera: CameraModel, uv: ArrayLike, distance: float | None) -> Array:
    """Camera-frame points ``(N, 3)`` seen at pixels ``uv`` at depth z = ``distance``.

    ``p = distance * [x, y, 1]`` with ``(x, y)`` the undistorted normalised coordinates.  For
    ``distance`` None or inf the rays are returned (projection only uses directions): ``[x, y, 1]``
    for a pinhole-based model, unit rays for a wide one (which sees directions at 90 degrees and
    beyond, where ``[x, y, 1]`` does not exist).  NaN where the undistortion does not converge.
    """
    d = _check_distance(distance)
    uv = check_shape(uv, (2,), "uv", "camera_frame_points", leading=1)
    if math.isinf(d) and camera.lens.wide:
        return camera.unproject(uv, normalize=True)
    ray = camera.unproject(uv)
    return ray if math.isinf(d) else d * ray


# --------------------------------------------------------------------------------------------
# camera-frame covariance
# --------------------------------------------------------------------------------------------

def check_covariance(camera: CameraModel, cov_params: ArrayLike | None) -> Array:
    if cov_params is None:
        raise NoCovarianceError(f"camera {camera.name!r} has no parameter covariance")
    cov = np.asarray(cov_params, dtype=float)
    P = len(camera.param_names)
    if cov.shape != (P, P):
        raise InputError(f"the covariance of camera {camera.name!r} must be ({P}, {P}) in the order "
                         f"{', '.join(camera.param_names)}; got shape {cov.shape}")
    return cov


def point_projection_covariance(camera: CameraModel, cov_params: ArrayLike, p_cam: ArrayLike) -> Array:
    """``J_theta Sigma J_theta^T`` (N, 2, 2) of camera-frame points ``p_cam`` (N, 3) held fixed."""
    cov = check_covariance(camera, cov_params)
    p = check_shape(p_cam, (3,), "p_cam", "point_projection_covariance", leading=1)
    _, _, J = camera.dx_project(p)
    return np.einsum("nip,pq,njq->nij", J, cov, J)


def projection_covariance(camera: CameraModel, cov_params: ArrayLike, uv: ArrayLike,
                          distance: float | None = None) -> Array:
    """Covariance (N, 2, 2) of the pixel of the point seen at ``uv`` (N, 2), held fixed in the camera frame.

    ``p = distance * [x, y, 1]`` with ``(x, y)`` from ``camera.unproject(uv)`` (depth along z);
    ``C = J_theta Sigma J_theta^T`` with ``J_theta = d project(p) / d params`` (``dx_project``) and
    ``Sigma = cov_params`` (P, P) the covariance of ``camera.params`` (``param_names`` order; zero
    rows and columns for fixed parameters).  This is the camera-frame definition (module docstring);
    it does not depend on ``distance``.  mrcal's definition, which also propagates the uncertainty
    of the camera frame relative to the observed boards, is :func:`projection_covariance_boards`.
    NaN where ``uv`` cannot be unprojected.
    """
    return point_projection_covariance(camera, cov_params, camera_frame_points(camera, uv, distance))


# --------------------------------------------------------------------------------------------
# mrcal-style: the point fixed relative to the observed boards
# --------------------------------------------------------------------------------------------

def _global_index(cal: "Calibration", c: int) -> tuple[list[int], list[int]]:
    """Indices (into the covariance's names) of camera ``c``'s free intrinsics and of its rig parameters."""
    prefix = f"{cal.camera_names[c]}."
    names = cal.covariance.names
    intr = [i for i, n in enumerate(names) if n.startswith(prefix) and ".rig." not in n]
    rig = [names.index(f"{prefix}rig.{k}") for k in ("rx", "ry", "rz", "tx", "ty", "tz")] if c > 0 else []
    return intr, rig


def projection_covariance_boards(cal: "Calibration", camera: int, uv: ArrayLike,
                                 distance: float | None = None) -> Array:
    """mrcal-style projection covariance (N, 2, 2) of camera ``camera`` of a rigcal calibration.

    The point seen at ``uv`` at depth ``distance`` (None / inf: at infinity) is held fixed relative to
    the calibration targets, averaged over every solved station (mrcal, "Projection uncertainty": the
    mean of the frames), as set out in the module docstring.  With ``p`` in camera c, ``p0 = T_cam0_cam
    p`` in the rig frame, and the station poses ``(R_i, t_i)`` (n stations), the pixel moves by::

        dq = J_theta dtheta + J_p ( -[p - t_r]_x w_r + d_r
                                    + R_r mean_i ( -[p0 - t_i]_x w_i + d_i ) )

    (``(R_r, t_r)`` the rig extrinsics of camera c with perturbation ``(w_r, d_r)``, none for camera
    0), and ``C = A Cov A^T`` with the joint covariance of the free intrinsics and rig parameters
    (``covariance.matrix``), the station poses (``station_cov``) and their cross-covariances
    (``station_cross``; between two stations ``cross_a^T matrix^-1 cross_b``).  At infinity the
    translation terms vanish (they fall off as 1 / distance).  Raises :class:`NoCovarianceError` when
    the calibration lacks the station covariances.
    """
    d = _check_distance(distance)
    cam = cal.cameras[camera]
    stations = [s for s, T in enumerate(cal.T_cam0_object) if T is not None]
    if not stations:
        raise NoCovarianceError("the calibration has no solved station: the boards' frame is unknown")
    cross = [cal._station_cross(s) for s in stations]
    if any(k is None for k in cross) or any(cal._station_cov(s) is None for s in stations):
        raise NoCovarianceError("the calibration lacks the station-pose covariances the boards-frame "
                                "uncertainty needs (use the camera-frame one)")
    G = cal.covariance.matrix
    Pg, n = G.shape[0], len(stations)
    K = np.concatenate(cross, axis=1)                                   # (Pg, 6n)
    C_ss = cal.stations_joint_covariance(stations)                      # (6n, 6n)
    cov = np.block([[G, K], [K.T, C_ss]])

    p = camera_frame_points(cam, uv, d)                                 # (N, 3) camera c
    N = len(p)
    _, J_p, J_th = cam.dx_project(p)
    T_rig = np.asarray(cal.T_cam_cam0[camera], float)
    R_r, t_r = T_rig[:3, :3], T_rig[:3, 3]
    finite = not math.isinf(d)
    A = np.zeros((N, 2, Pg + 6 * n))
    intr, rig = _global_index(cal, camera)
    A[:, :, intr] = J_th @ cal.free_maps[camera]
    if rig:
        pr = p - t_r if finite else p                                  # R_r p0 (direction at infinity)
        A[:, :, rig[:3]] = chain_left_rotation(J_p, pr)
        if finite:
            A[:, :, rig[3:]] = J_p
    p0 = (p - t_r) @ R_r if finite else p @ R_r                         # R_r^T (p - t_r)
    JR = J_p @ R_r / n                                                  # (N, 2, 3)
    for k, s in enumerate(stations):
        t_i = np.asarray(cal.T_cam0_object[s], float)[:3, 3]
        o = Pg + 6 * k
        A[:, :, o:o + 3] = chain_left_rotation(JR, p0 - t_i if finite else p0)
        if finite:
            A[:, :, o + 3:o + 6] = JR
    return np.einsum("nip,pq,njq->nij", A, cov, A)


# --------------------------------------------------------------------------------------------
# scalars and maps
# --------------------------------------------------------------------------------------------

def std_from_covariance(C: ArrayLike) -> tuple[Array, Array]:
    """``(rms, worst)`` of (N, 2, 2) covariances: ``sqrt(trace / 2)`` and ``sqrt(lambda_max)``."""
    C = np.asarray(C, dtype=float)
    a, b, c = C[..., 0, 0], 0.5 * (C[..., 0, 1] + C[..., 1, 0]), C[..., 1, 1]
    half_tr = 0.5 * (a + c)
    lam_max = half_tr + np.sqrt(np.maximum((0.5 * (a - c)) ** 2 + b * b, 0.0))
    return np.sqrt(np.maximum(half_tr, 0.0)), np.sqrt(np.maximum(lam_max, 0.0))


def camera_projection_std(camera: CameraModel, cov_params: ArrayLike, uv: ArrayLike,
                          distance: float | None = None) -> tuple[Array, Array]:
    """``(rms (N,), worst (N,))`` pixel std of :func:`projection_covariance` (camera frame).

    ``rms = sqrt(trace(C) / 2)`` is the RMS over the two axes, ``worst = sqrt(lambda_max(C))`` the
    std in the worst direction.
    """
    return std_from_covariance(projection_covariance(camera, cov_params, uv, distance))


def projection_std(models: "ModelSet | Calibration", uv: ArrayLike | None = None, camera: int | str | None = None,
                   distance: float | None = None, frame: str = "camera", kind: str = "rms") -> Array:
    """The pixel std of the projection of fixed points, for one camera of a calibration.

    ``models`` is a :class:`~rigcal.result.Calibration` or a :class:`~rigcal.result.ModelSet` (any file
    :func:`rigcal.load` reads); ``uv`` (N, 2) pixels of that camera (default: the 3 x 3
    :func:`nine_points`), the points at depth ``distance`` (camera z, target units; None: infinity),
    held fixed in the camera frame (``frame="camera"``) or relative to the observed boards
    (``frame="boards"``, rigcal calibrations only; module docstring).  Returns (N,) pixels: the RMS
    per axis ``sqrt(trace(C) / 2)`` (``kind="rms"``) or the worst-direction std (``kind="worst"``).
    Raises :class:`NoCovarianceError` when the camera has no covariance.

    >>> import rigcal
    >>> cal = rigcal.calibrate(rigcal.simulate_scene(n_stations=8, seed=3)[0])
    >>> std = rigcal.projection_std(cal, distance=1000.0)
    >>> std.shape, bool((std > 0).all())
    ((9,), True)
    """
    check_models(models, "projection_std")
    distance = check_distance(distance, "projection_std")
    if kind not in ("rms", "worst"):
        raise InputError(f"kind must be 'rms' or 'worst', got {kind!r}")
    models = ModelSet.of(models)
    c = models.camera_index(camera)
    q = nine_points(models.cameras[c]) if uv is None else check_shape(uv, (2,), "uv", "projection_std", leading=1)
    rms, worst = std_from_covariance(models_projection_covariance(models, c, q, distance, frame))
    return rms if kind == "rms" else worst


def models_projection_covariance(models: "ModelSet", camera: int | str, uv: ArrayLike,
                                 distance: float | None = None, frame: str = "camera") -> Array:
    """Projection covariance of one camera of a :class:`ModelSet` in either ``frame`` (module docstring)."""
    c = models.camera_index(camera)
    if frame not in FRAMES:
        raise InputError(f"unknown frame {frame!r}; use one of {', '.join(FRAMES)}", option="frame")
    if frame == "boards":
        if models.calibration is None:
            raise NoCovarianceError("the boards-frame uncertainty needs a rigcal calibration (station poses "
                                    "and their covariances); use the camera frame")
        return projection_covariance_boards(models.calibration, c, uv, distance)
    cov = models.covariances[c]
    if cov is None:
        raise NoCovarianceError(f"camera {models.camera_names[c]!r} has no parameter covariance, which the "
                                "projection uncertainty needs")
    return projection_covariance(models.cameras[c], cov, uv, distance)


def projection_std_map(models: "ModelSet", camera: int, distance: float | None,
                       grid: tuple[int, int] = (16, 12), frame: str = "camera", kind: str = "rms"
                       ) -> tuple[Array, Array, Array]:
    """Projection std over the image of camera ``camera``: ``(u (nu,), v (nv,), std (nv, nu))``.

    ``grid = (nu, nv)`` pixels from the first to the last pixel centre; ``std`` is the RMS per axis
    (``kind="rms"``) or the worst-direction std (``kind="worst"``), in pixels, of the point at depth
    ``distance`` held fixed in the camera frame (``frame="camera"``) or relative to the boards
    (``frame="boards"``, rigcal calibrations only).  Raises :class:`NoCovarianceError` (a ValueError)
    when the camera has no covariance.
    """
    if kind not in ("rms", "worst"):
        raise InputError(f"kind must be 'rms' or 'worst', got {kind!r}")
    c = models.camera_index(camera)
    u, v, q = pixel_grid(models.cameras[c].image_size, grid)
    C = models_projection_covariance(models, c, q.reshape(-1, 2), distance, frame)
    rms, worst = std_from_covariance(C)
    std = (rms if kind == "rms" else worst).reshape(len(v), len(u))
    return u, v, std
