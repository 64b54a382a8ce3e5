"""Undistorted images, and a distortion model fitted to a dot grid (seed 002, after Ojanen).

**Undistorting an image** (``rigcal undistort``): the output is the image of an ideal pinhole camera
``K_new`` seeing the same rays.  For each output pixel ``q`` the ray ``K_new^-1 (q, 1)`` is projected
through the calibrated model (its forward distortion: exact, no iteration) to the source pixel, which
is sampled bilinearly on OpenCV's 1/32-pixel grid (:mod:`rigcal.camera.remap`: the same pixels as
``cv2.undistort`` for a model OpenCV holds).  ``alpha`` chooses ``K_new`` as OpenCV's getOptimalNewCameraMatrix
does: 0 keeps only valid pixels (the largest centred rectangle inside the undistorted image of the
frame), 1 keeps every source pixel (the bounding box of it), values between interpolate.  A wide
lens (kb4, omni, splined) is framed with its border's rays taken at most
:data:`MAX_PINHOLE_ANGLE_DEG` off the axis: a pinhole image cannot show a ray at 90 degrees.

**Fitting a distortion model to a dot grid** (``rigcal fit-undistortion``), as Ojanen ("Automatic
correction of lens distortion by using digital image processing", 1999) and Perez et al. do: the
undistorted image of a planar grid is a homography of it, so the dots' pixels are fitted by
``distort(H_i g)`` over a homography ``H_i`` per image, the distortion centre ``(cx, cy)`` and the radial
(and any other) coefficients, by least squares.  Only the distortion is determined (a single image says
nothing of the focal length): the model uses a nominal focal length ``f = max(width, height)`` with its
coefficients scaled to it, which is all an undistortion needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.init import target_plane_frame
from rigcal.camera import CameraModel, params_of_terms
from rigcal.camera.remap import remap_image
from rigcal.dataset import Dataset
from rigcal.errors import ConvergenceError, DegenerateDataError, InputError
from rigcal.solve import SolverReport
from rigcal.solve.dense import dense_levenberg_marquardt

Array = NDArray[np.float64]

#: boundary samples per image side for the new camera matrix
BORDER_SAMPLES = 64
#: the widest ray (degrees off the axis) the undistorted (pinhole) image is framed to hold: a fisheye's
#: border reaches 90 degrees and beyond, which no pinhole image shows
MAX_PINHOLE_ANGLE_DEG = 70.0


def _border(width: int, height: int) -> Array:
    t = np.linspace(0.0, 1.0, BORDER_SAMPLES)
    w, h = width - 1.0, height - 1.0
    return np.concatenate([np.column_stack([t * w, np.zeros_like(t)]), np.column_stack([t * w, np.full_like(t, h)]),
                           np.column_stack([np.zeros_like(t), t * h]), np.column_stack([np.full_like(t, w), t * h])])


def new_camera_matrix(camera: CameraModel, alpha: float = 0.0, size: tuple[int, int] | None = None) -> Array:
    """``K_new`` (3, 3) of the undistorted image of ``size`` (default the camera's), by ``alpha`` in [0, 1]
    (module docstring).  The undistorted frame is sampled along its border (the rays of its pixels)."""
    if not (0.0 <= alpha <= 1.0):
        raise InputError(f"alpha must be in [0, 1], got {alpha!r}", option="alpha")
    W, H = size or camera.image_size
    w, h = camera.image_size
    rays = np.asarray(camera.unproject(_border(w, h)), dtype=float)
    if rays.shape[1] == 2:
        rays = np.column_stack([rays, np.ones(len(rays))])
    found = np.isfinite(rays).all(axis=1)
    if not getattr(camera.lens, "wide", False):
        if not found.all():
            raise DegenerateDataError("the distortion model has no inverse at the image border: cannot undistort")
        b = rays[:, :2] / rays[:, 2:3]
    else:
        # a pinhole image cannot hold a fisheye's rays at 90 degrees and beyond: the border's rays are
        # taken at most ``limit`` off the axis (their azimuth kept) to frame the undistorted image, and no
        # farther than the model reaches (a splined model's knots); a border pixel beyond the region the
        # model inverts (outside a circular fisheye's image circle, past the observed field) is taken to
        # see that far, in its direction from the principal point
        fov = getattr(camera.lens, "fov_deg", None)
        limit = np.radians(min(MAX_PINHOLE_ANGLE_DEG, 0.98 * fov / 2.0 if fov else MAX_PINHOLE_ANGLE_DEG))
        uv = _border(w, h)
        az = np.arctan2((uv[:, 1] - camera.cy) / camera.fy, (uv[:, 0] - camera.cx) / camera.fx)
        rays = np.where(found[:, None], rays, np.column_stack([np.cos(az), np.sin(az), np.full(len(az), 1e-12)]))
        rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        theta = np.arccos(np.clip(rays[:, 2], -1.0, 1.0))
        r_xy = np.maximum(np.linalg.norm(rays[:, :2], axis=1), 1e-300)
        b = np.where((theta > limit)[:, None], rays[:, :2] / r_xy[:, None] * np.tan(limit),
                     rays[:, :2] / np.where(theta > limit, 1.0, rays[:, 2])[:, None])
        found[:] = True
    n = BORDER_SAMPLES
    b = np.where(found[:, None], b, np.nan)
    top, bottom, left, right = b[:n], b[n:2 * n], b[2 * n:3 * n], b[3 * n:]
    # inner: the rectangle inside every border curve; outer: the bounding box of the border
    x0_in, x1_in = np.nanmax(left[:, 0]), np.nanmin(right[:, 0])
    y0_in, y1_in = np.nanmax(top[:, 1]), np.nanmin(bottom[:, 1])
    x0_out, x1_out, y0_out, y1_out = (np.nanmin(b[:, 0]), np.nanmax(b[:, 0]), np.nanmin(b[:, 1]),
                                      np.nanmax(b[:, 1]))
    if not (x1_in > x0_in and y1_in > y0_in):
        raise DegenerateDataError("the undistorted image has no valid inner rectangle (the model folds the image)")
    x0, x1 = (1 - alpha) * x0_in + alpha * x0_out, (1 - alpha) * x1_in + alpha * x1_out
    y0, y1 = (1 - alpha) * y0_in + alpha * y0_out, (1 - alpha) * y1_in + alpha * y1_out
    fx, fy = (W - 1) / (x1 - x0), (H - 1) / (y1 - y0)
    return np.array([[fx, 0.0, -fx * x0], [0.0, fy, -fy * y0], [0.0, 0.0, 1.0]])


def undistortion_source_pixels(camera: CameraModel, K_new: Array, size: tuple[int, int] | None = None
                               ) -> NDArray[np.float64]:
    """Source pixel (u, v) in ``camera``'s image of every pixel of the undistorted image, (h, w, 2) float64.

    Output pixel p of the pinhole camera ``K_new`` (size ``size`` = (w, h), default the camera's)
    sees the ray ``K_new^-1 (u, v, 1)``; its source is that ray projected by ``camera``.
    """
    W, H = size or camera.image_size
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    ray = np.stack([(uu - K_new[0, 2]) / K_new[0, 0], (vv - K_new[1, 2]) / K_new[1, 1], np.ones_like(uu)], axis=-1)
    return camera.project(ray)


def undistortion_maps(camera: CameraModel, K_new: Array, size: tuple[int, int] | None = None
                      ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """:func:`undistortion_source_pixels` as float32 ``map_u, map_v`` (h, w) (cv2.remap's float maps)."""
    src = undistortion_source_pixels(camera, K_new, size)
    return src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)


def undistort_image(image: NDArray, camera: CameraModel, alpha: float = 0.0) -> tuple[NDArray, Array]:
    """The undistorted image (same size and type) and its ``K_new``."""
    image = np.asarray(image)
    if image.ndim not in (2, 3) or image.shape[:2] != (camera.height, camera.width):
        raise InputError(f"the image is {image.shape[1]}x{image.shape[0]} but camera {camera.name} is "
                         f"{camera.width}x{camera.height}")
    K_new = new_camera_matrix(camera, alpha)
    return remap_image(image, undistortion_source_pixels(camera, K_new)), K_new


# ----------------------------------------------------------------------------------------------
# fitting the distortion to dot grids
# ----------------------------------------------------------------------------------------------

@dataclass
class GridFit:
    """The fitted camera (nominal focal length), the homographies, the pixel residuals and the solve."""

    camera: CameraModel
    homographies: list[Array]
    residuals: Array
    report: SolverReport

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.residuals ** 2, axis=1))))


def _homography_points(H: Array, g: Array) -> tuple[Array, Array]:
    """Pixels (n, 2) of H (g, 1) and their derivative with respect to H's first 8 entries (n, 2, 8)."""
    gh = np.column_stack([g, np.ones(len(g))])
    x = gh @ H.T
    w = x[:, 2:3]
    p = x[:, :2] / w
    J = np.zeros((len(g), 2, 8))
    J[:, 0, 0:3] = gh / w
    J[:, 1, 3:6] = gh / w
    J[:, 0, 6:8] = -p[:, 0:1] * gh[:, :2] / w
    J[:, 1, 6:8] = -p[:, 1:2] * gh[:, :2] / w
    return p, J


def fit_grid_distortion(dataset: Dataset, terms: tuple[str, ...] = ("radial3", "radial5"),
                        camera: int = 0) -> GridFit:
    """Fit the distortion of camera ``camera`` to planar grid views of ``dataset`` (module docstring).

    Each view's object points must lie on a plane (a dot grid or chessboard); at least 8 points per view.
    """
    views = [st.views[camera] for st in dataset.stations if len(st.views) > camera and st.views[camera].n_points]
    views = [v for v in views if v.n_points >= 8]
    if not views:
        raise DegenerateDataError("fit-undistortion: no view with 8 or more grid points")
    w, h = views[0].image_size
    f = float(max(w, h))
    grids = []
    for v in views:
        T_plane, planar = target_plane_frame(v.object_points)
        if not planar:
            raise DegenerateDataError("fit-undistortion: a view's points are not on one plane (a grid is needed)")
        grids.append(geo.transform_points(T_plane, v.object_points)[:, :2])
    dist = params_of_terms(terms)
    k = len(dist)
    Hs = [geo.homography_dlt(g, v.image_points) for g, v in zip(grids, views)]
    template = CameraModel(w, h, f, f, (w - 1) / 2, (h - 1) / 2, terms=tuple(terms), name=dataset.camera_names[camera])

    def unpack(state):
        c, coeffs, H = state
        return CameraModel(w, h, f, f, float(c[0]), float(c[1]), terms=tuple(terms), distortion=dict(zip(dist, coeffs)),
                                  name=template.name), H

    def linearize(state):
        cam, H = unpack(state)
        rs, Js = [], []
        n_par = 2 + k + 8 * len(views)
        for i, (g, v) in enumerate(zip(grids, views)):
            p, Jh = _homography_points(H[i], g)
            ray = np.column_stack([(p[:, 0] - cam.cx) / f, (p[:, 1] - cam.cy) / f, np.ones(len(p))])
            uv, J_ray, J_th = cam.dx_project(ray)
            J = np.zeros((len(g), 2, n_par))
            J[:, :, 0] = J_th[:, :, 2] - J_ray[:, :, 0] / f          # d / d cx (centre and ray)
            J[:, :, 1] = J_th[:, :, 3] - J_ray[:, :, 1] / f
            J[:, :, 2:2 + k] = J_th[:, :, 5:]
            J[:, :, 2 + k + 8 * i:2 + k + 8 * (i + 1)] = (J_ray[:, :, :2] / f) @ Jh
            rs.append((uv - v.image_points).ravel())
            Js.append(J.reshape(-1, n_par))
        return np.concatenate(rs), np.vstack(Js)

    def retract(state, d):
        c, coeffs, H = state
        Hn = []
        for i, Hi in enumerate(H):
            e = np.append(Hi.ravel()[:8] + d[2 + k + 8 * i:2 + k + 8 * (i + 1)], 1.0)
            Hn.append(e.reshape(3, 3))
        return c + d[:2], coeffs + d[2:2 + k], Hn

    start = (np.array([(w - 1) / 2, (h - 1) / 2]), np.zeros(k), [Hi / Hi[2, 2] for Hi in Hs])
    state, report, r, _ = dense_levenberg_marquardt(linearize, lambda s: linearize(s)[0], retract, start,
                                                    max_iterations=200)
    if not report.converged:
        raise ConvergenceError(f"fit-undistortion: the fit did not converge ({report.termination})")
    cam, H = unpack(state)
    return GridFit(cam, list(H), r.reshape(-1, 2), report)
