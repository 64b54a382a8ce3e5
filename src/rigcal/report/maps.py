"""The numbers behind the report's plots, vectorised numpy, no plotting.

Per camera: the distortion displacement over the image, the coverage histogram of the observed
points, the per-station RMS, the typical target distance; for the rig: camera frusta and target
outlines in the cam0 frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel, dx_distort, pixel_grid, radial_fold_radius, undistort
from rigcal.geometry import invert_transform
from rigcal.result import Calibration

Array = NDArray[np.float64]

#: distance (target length units) of the uncertainty map when no station pose says better
DEFAULT_IMPORTED_DISTANCE = 1000.0


def distortion_displacement(cam: CameraModel, nu: int = 81, nv: int | None = None
                            ) -> tuple[Array, Array, Array]:
    """``(u, v, d)``: the pixel displacement ``|distorted - undistorted|`` (nv, nu) over the image.

    At each image position ``uv`` (where the lens put the point) ``d`` is the distance to where an
    ideal pinhole camera with the same ``K`` would have put it.  NaN outside the region where the
    model is invertible: where the undistortion does not converge, where it lands on a folded branch
    of the polynomial (Jacobian determinant <= 0), or beyond the first fold of the radial term (a
    strong barrel distortion with k2 > 0 turns back: Newton may then converge to a far, second
    solution that no real lens point has).
    """
    nv = nv or max(2, int(round(nu * cam.height / cam.width)))
    u, v, uv = pixel_grid(cam.image_size, (nu, nv), extent="edges")   # uv (nv, nu, 2)
    if not cam.distortion or not any(cam.distortion.values()):
        return u, v, np.zeros((nv, nu))
    xy, bad = undistorted_normalised(cam, uv)
    x, y = xy[..., 0], xy[..., 1]
    ideal = np.stack([cam.fx * x + cam.skew * y + cam.cx, cam.fy * y + cam.cy], axis=-1)
    d = np.linalg.norm(uv - ideal, axis=-1)
    d[bad] = np.nan
    return u, v, d


def undistorted_normalised(cam: CameraModel, uv: Array) -> tuple[Array, NDArray[np.bool_]]:
    """``(xy, bad)``: undistorted normalised coordinates of pixels ``uv`` (..., 2) and where they are not
    to be trusted (no convergence, a folded branch, beyond the radial fold; see
    :func:`distortion_displacement`)."""
    xy, _ = undistort(cam.normalised_from_pixels(uv), cam.distortion)
    with np.errstate(invalid="ignore"):
        _, J, _ = dx_distort(np.nan_to_num(xy), cam.distortion)
        bad = ~np.all(np.isfinite(xy), axis=-1) | (np.linalg.det(J) <= 0)
        bad |= np.linalg.norm(xy, axis=-1) > radial_fold_radius(cam.distortion)
    return xy, bad


def invertible(cam: CameraModel, u: Array, v: Array) -> NDArray[np.bool_]:
    """(len(v), len(u)): where the model can be inverted at the pixels of the grid ``u`` x ``v``."""
    uv = np.stack(np.meshgrid(np.asarray(u, float), np.asarray(v, float)), axis=-1)
    return ~undistorted_normalised(cam, uv)[1]


def coverage_histogram(cal: Calibration, c: int, cell: float | None = None) -> tuple[Array, Array, Array]:
    """``(u_edges, v_edges, counts (nv, nu))``: the observed image points of camera ``c`` per cell.

    Every observation counts (inliers and dropped points alike: the coverage is where the data
    are).  Cells are square, about 1/24 of the image's width unless ``cell`` (pixels) is given.
    """
    cam = cal.cameras[c]
    cell = cell or cam.width / 24.0
    nu = max(1, int(np.ceil(cam.width / cell)))
    nv = max(1, int(np.ceil(cam.height / cell)))
    ue, ve, _ = pixel_grid(cam.image_size, (nu + 1, nv + 1), extent="edges")     # the cells' edges
    uv = cal.observations.image_points[cal.observations.camera == c]
    counts, _, _ = np.histogram2d(uv[:, 1], uv[:, 0], bins=(ve, ue))
    return ue, ve, counts


def station_rms(cal: Calibration) -> tuple[Array, Array, NDArray[np.int64]]:
    """``(per_camera (S, C), overall (S,), points (S,))``: RMS residual norm of the inliers per station.

    NaN where a station (camera) has no inlier; ``points`` counts the inliers of every camera.
    """
    S, C = len(cal.station_names), len(cal.cameras)
    o = cal.observations
    ok = cal.inlier & np.all(np.isfinite(cal.residuals), axis=1)
    r2 = np.sum(cal.residuals ** 2, axis=1)
    s, c = o.station[ok], o.camera[ok]
    sums = np.zeros((S, C))
    counts = np.zeros((S, C))
    np.add.at(sums, (s, c), r2[ok])
    np.add.at(counts, (s, c), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        per = np.sqrt(sums / counts)
        overall = np.sqrt(sums.sum(1) / counts.sum(1))
    return per, overall, counts.sum(1).astype(np.int64)


def station_depths(cal: Calibration, c: int) -> Array:
    """Depth (z in camera ``c``) of each solved station's observed target centroid; NaN if unsolved."""
    o = cal.observations
    out = np.full(len(cal.station_names), np.nan)
    Tc = np.asarray(cal.T_cam_cam0[c], float)
    for s, T in enumerate(cal.T_cam0_object):
        if T is None or not np.all(np.isfinite(T)):
            continue
        pts = o.object_points[o.station == s]
        centre = pts.mean(axis=0) if len(pts) else np.zeros(3)
        out[s] = (Tc @ np.asarray(T, float) @ np.r_[centre, 1.0])[2]
    return out


def median_depth(cal: Calibration | None, c: int) -> float | None:
    """Median target depth of camera ``c`` over the solved stations; None without any."""
    if cal is None:
        return None
    d = station_depths(cal, c)
    d = d[np.isfinite(d) & (d > 0)]
    return float(np.median(d)) if d.size else None


def frustum(cam: CameraModel, T_cam0_cam: Array, depth: float) -> Array:
    """(5, 3) cam0-frame points: the camera centre and the image corners at ``depth`` (pinhole rays)."""
    corners = np.array([[-0.5, -0.5], [cam.width - 0.5, -0.5], [cam.width - 0.5, cam.height - 0.5],
                        [-0.5, cam.height - 0.5]])
    xy = cam.normalised_from_pixels(corners)
    p = np.concatenate([np.zeros((1, 3)), np.c_[xy * depth, np.full(4, depth)]])
    return p @ T_cam0_cam[:3, :3].T + T_cam0_cam[:3, 3]


def camera_poses(T_cam_cam0: list[Array]) -> list[Array]:
    """``T_cam0_cam`` of every camera."""
    return [invert_transform(np.asarray(T, float)) for T in T_cam_cam0]


def target_outlines(cal: Calibration) -> list[tuple[int, Array]]:
    """Per solved station ``(s, (5, 3))``: the observed target's bounding rectangle in the cam0 frame.

    The rectangle spans the observed object points' x, y range at their mean z (a planar target's
    outline; for a 3-D target the footprint of its points).
    """
    o = cal.observations
    out = []
    for s, T in enumerate(cal.T_cam0_object):
        if T is None or not np.all(np.isfinite(T)):
            continue
        pts = o.object_points[o.station == s]
        if not len(pts):
            continue
        (x0, y0, _), (x1, y1, _) = pts.min(0), pts.max(0)
        z = pts[:, 2].mean()
        rect = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z], [x0, y0, z]])
        T = np.asarray(T, float)
        out.append((s, rect @ T[:3, :3].T + T[:3, 3]))
    return out


def rayleigh_pdf(r: Array, sigma: float) -> Array:
    """Density of |r| for a 2-D isotropic Gaussian of per-coordinate std ``sigma``."""
    return r / sigma ** 2 * np.exp(-0.5 * (r / sigma) ** 2)


def maxwell_pdf(r: Array, sigma: float) -> Array:
    """Density of |e| for a 3-D isotropic Gaussian of per-axis std ``sigma``."""
    return np.sqrt(2 / np.pi) * r ** 2 / sigma ** 3 * np.exp(-0.5 * (r / sigma) ** 2)
