"""Simulated calibration scenes for wide lenses (fisheye, omnidirectional): a planar board seen over
the whole field of view, up to ``max_angle_deg`` off the optical axis.

The pinhole scene (:func:`rigcal.simulate.scene.simulate_scene`) places the board in a cone of the
pinhole's field; a fisheye sees 180 degrees, so here each station draws the board centre's direction
uniformly in angle off axis (``0 .. max_angle_deg - margin``), at a distance where the board spans
20..45 degrees, faces it towards the camera and tilts it by 10..50 degrees.  A pose is kept when every
point is imaged at least 3 px inside the image and no point is further than ``max_angle_deg`` off axis
(89 degrees by default, so OpenCV's fisheye functions, which stop at 90, see every point).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rigcal.calib.board_warp import WARP_KINDS, warped_points
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import InputError
from rigcal.geometry import matrix_from_rotvec, transform_from_Rt, transform_points
from rigcal.simulate.scene import SceneTruth, target_points

#: poses drawn per station before giving up
MAX_ATTEMPTS = 500
IMAGE_MARGIN_PX = 3.0


def fisheye_camera(image_size: tuple[int, int] = (1280, 1024), fov_deg: float = 180.0,
                   coefficients: dict | None = None, name: str = "cam0") -> CameraModel:
    """A KB4 camera whose ``fov_deg`` field (full angle) spans the image's shorter side (the corners
    see further)."""
    w, h = image_size
    coeffs = coefficients or {"k1": -0.012, "k2": 0.003, "k3": -0.0008, "k4": 0.0001}
    half = np.radians(fov_deg / 2.0)
    t2 = half * half
    theta_d = half * (1 + coeffs.get("k1", 0) * t2 + coeffs.get("k2", 0) * t2 ** 2 + coeffs.get("k3", 0) * t2 ** 3
                      + coeffs.get("k4", 0) * t2 ** 4)
    f = 0.97 * (min(w, h) / 2.0) / theta_d
    return CameraModel(w, h, f, f * 1.002, (w - 1) / 2.0 + 3.1, (h - 1) / 2.0 - 2.3, 0.0, None, dict(coeffs), name,
                       model="kb4")


def simulate_wide_scene(camera: CameraModel, n_stations: int = 30, grid: tuple[int, int] = (12, 9),
                        pitch: float = 30.0, pixel_sigma: float = 0.3, max_angle_deg: float = 89.0,
                        seed: int = 0, warp: tuple[float, ...] = ()
                        ) -> tuple[Dataset, SceneTruth]:
    """A one-camera scene of a planar board over a wide field (module docstring); ``(dataset, truth)``.

    ``warp = (c_x, c_y)``: the board is not flat but the paraboloid of
    :func:`rigcal.calib.board_warp.warped_points` (length units of ``pitch``; 2 or 5 coefficients)."""
    if n_stations < 1:
        raise InputError(f"at least one station is needed, got {n_stations}", option="n_stations")
    rng = np.random.default_rng(seed)
    cam = dataclasses.replace(camera, name="cam0", distortion=dict(camera.distortion))
    X, ids = target_points(grid, pitch, True, rng)
    # the views hold the nominal (flat) board, the pixels are those of the true (warped) one
    X_true = warped_points(X, np.asarray(warp, float), X[:, :2].min(0), X[:, :2].max(0)) if len(warp) else X
    size = float(np.max(X[:, :2].max(0) - X[:, :2].min(0)))
    centre = np.r_[(X[:, :2].max(0) + X[:, :2].min(0)) / 2.0, 0.0]
    max_angle = np.radians(max_angle_deg)
    poses, views = [], []
    for s in range(n_stations):
        for _ in range(MAX_ATTEMPTS):
            theta = rng.uniform(0.0, max_angle - np.radians(15.0))
            phi = rng.uniform(-np.pi, np.pi)
            d = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
            span = np.radians(rng.uniform(20.0, 45.0))
            dist = size / (2.0 * np.tan(span / 2.0))
            # the board's z axis along the viewing direction (facing the camera), then tilted and spun
            z = d
            x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
            x /= np.linalg.norm(x)
            R_face = np.stack([x, np.cross(z, x), z], axis=1)
            tilt = np.radians(rng.uniform(10.0, 50.0)) * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a), 0])
            R = R_face @ matrix_from_rotvec(tilt) @ matrix_from_rotvec([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
            T = transform_from_Rt(R, dist * d - R @ centre)
            p = transform_points(T, X_true)
            ang = np.arctan2(np.hypot(p[:, 0], p[:, 1]), p[:, 2])
            uv = cam.project(p)
            m = IMAGE_MARGIN_PX
            inside = (np.isfinite(uv).all(1) & (uv[:, 0] >= m - 0.5) & (uv[:, 0] <= cam.width - 0.5 - m)
                      & (uv[:, 1] >= m - 0.5) & (uv[:, 1] <= cam.height - 0.5 - m))
            if inside.all() and ang.max() <= max_angle:
                break
        else:
            raise InputError(f"station {s}: no board pose of {MAX_ATTEMPTS} fits the image within "
                             f"{max_angle_deg} degrees")
        poses.append(T)
        views.append(View(object_points=X.copy(), image_points=uv + rng.standard_normal(uv.shape) * pixel_sigma,
                          image_size=cam.image_size, point_ids=ids.copy()))
    stations = [Station(views=[v], T_world_tcp=None, name=f"shot{s}") for s, v in enumerate(views)]
    truth = SceneTruth(cameras=[cam], T_cam_cam0=[np.eye(4)], T_cam0_object=poses, T_tcp_cam0=None,
                       T_world_object=None, T_world_tcp_true=None, T_world_tcp_measured=None,
                       pixel_sigma=float(pixel_sigma), outliers=[], T_world_cam0=None, T_tcp_object=None,
                       board_warp=None if not len(warp) else {
                           "kind": next(k for k, n in WARP_KINDS.items() if n == len(warp)), "coefficients": [float(c) for c in warp],
                           "extent": [X[:, :2].min(0).tolist(), X[:, :2].max(0).tolist()]})
    return Dataset(stations=stations, camera_names=["cam0"]), truth
