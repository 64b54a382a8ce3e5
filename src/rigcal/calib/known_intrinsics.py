"""A Stage 1 start from cameras already known: OpenCV's ``CALIB_USE_INTRINSIC_GUESS`` (start from them,
estimate everything) and stereoCalibrate's ``CALIB_FIX_INTRINSIC`` (hold them, solve the rig and the
station poses only).

Each view's pose follows from its pixels' rays through the known camera (``CameraModel.unproject``: any
lens model, a fisheye beyond 90 degrees too) by the direct linear transform on rays of
:func:`rigcal.calib.wide_init.poses_from_rays` (``b x (M a) = 0`` for a ray ``b`` and its target point
``a``); the rig's extrinsics by robust averaging over the stations two cameras share, as the closed-form
start does (:func:`rigcal.calib.init.rig_extrinsics`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.init import MIN_POINTS_HOMOGRAPHY, MIN_POINTS_DLT, InitialGuess, rig_extrinsics, target_plane_frame
from rigcal.calib.planar_views import padded
from rigcal.calib.wide_init import poses_from_rays
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset
from rigcal.errors import InputError

Array = NDArray[np.float64]

__all__ = ["with_terms", "check_known_cameras", "guess_from_cameras", "hold_all"]


def check_known_cameras(dataset: Dataset, cameras: list[CameraModel], source: str = "the model file") -> list[CameraModel]:
    """The known ``cameras`` for the data set's cameras, renamed to them: one per camera of the data in the
    same order, each of the images' size; InputError naming what does not fit."""
    if len(cameras) != dataset.n_cameras:
        raise InputError(f"{source} has {len(cameras)} camera(s), the data {dataset.n_cameras} "
                         f"({', '.join(dataset.camera_names)})")
    out = []
    for c, cam in enumerate(cameras):
        size = dataset.image_size(c)
        if tuple(cam.image_size) != tuple(size):
            raise InputError(f"{source}: camera {cam.name} is {cam.width}x{cam.height} px, the images of camera "
                             f"{dataset.camera_names[c]} are {size[0]}x{size[1]}")
        out.append(dataclasses.replace(cam, name=dataset.camera_names[c], inverse=None))
    return out


def _view_poses(dataset: Dataset, c: int, camera: CameraModel, T_plane_object: Array, planar: bool
                ) -> list[Array | None]:
    """``T_cam_object`` of camera ``c``'s view at every station (None without enough imageable points)."""
    need = MIN_POINTS_HOMOGRAPHY if planar else MIN_POINTS_DLT
    idx, obj, rays = [], [], []
    for s, st in enumerate(dataset.stations):
        v = st.views[c]
        if v.n_points < need:
            continue
        b = camera.unproject(v.image_points, normalize=True)
        ok = np.all(np.isfinite(b), axis=1)
        if ok.sum() < need:
            continue
        X = geo.transform_points(T_plane_object, v.object_points[ok])
        idx.append(s)
        obj.append(X[:, :2] if planar else X)
        rays.append(b[ok])
    poses: list[Array | None] = [None] * dataset.n_stations
    if not idx:
        return poses
    src, dst, mask = padded(obj, [r[:, :2] for r in rays])
    B = np.zeros(mask.shape + (3,))
    B[mask] = np.concatenate(rays)
    T = poses_from_rays(B, src, mask, planar)
    for k, s in enumerate(idx):
        poses[s] = T[k] @ T_plane_object
    return poses


def guess_from_cameras(dataset: Dataset, cameras: list[CameraModel]) -> InitialGuess:
    """The Stage 1 start from known ``cameras`` (one per camera of the data, :func:`check_known_cameras`):
    the cameras as they are, every view's pose through them, the rig extrinsics over the shared stations."""
    obj_all = np.concatenate([v.object_points for s in dataset.stations for v in s.views if v.n_points])
    T_plane_object, planar = target_plane_frame(obj_all)
    T_cam_object = [_view_poses(dataset, c, cam, T_plane_object, planar) for c, cam in enumerate(cameras)]
    T_cam_cam0 = rig_extrinsics(T_cam_object, dataset.camera_names)
    T_cam0_object: list[Array | None] = []
    for s in range(dataset.n_stations):
        est = None
        for c in range(len(cameras)):
            if T_cam_object[c][s] is not None:
                est = geo.invert_transform(T_cam_cam0[c]) @ T_cam_object[c][s]
                break
        T_cam0_object.append(est)
    return InitialGuess(list(cameras), T_cam_cam0, T_cam0_object, T_cam_object)


def hold_all(cameras: list[CameraModel]) -> dict[str, tuple[str, ...]]:
    """Per camera name every parameter of the camera: ``IntrinsicsOptions.camera_fixed`` that holds the
    intrinsics of ``cameras`` (stereoCalibrate's ``CALIB_FIX_INTRINSIC``)."""
    return {cam.name: tuple(cam.param_names) for cam in cameras}


def with_terms(camera: CameraModel, terms: tuple[str, ...]) -> CameraModel:
    """``camera`` with the distortion ``terms`` of its own lens family: the coefficients both have keep
    their values, new ones start at the lens's base value (0), the others are dropped.  A start for a fit
    whose terms the user chose (OpenCV's CALIB_USE_INTRINSIC_GUESS: the guess gives values, the flags the
    model)."""
    lens = camera.lens
    names = lens.params_of_terms(terms)
    base = lens.base_coefficients()
    coeffs = {p: camera.distortion.get(p, base.get(p, 0.0)) for p in names}
    return dataclasses.replace(camera, terms=tuple(terms), distortion=coeffs, inverse=None)
