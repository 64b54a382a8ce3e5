"""The projector as an inverse camera, calibrated through a calibrated camera (seed 001).

A projector draws its pixels onto a plane; a camera that sees the plane gives each projected point's
position on it, and the pairs (plane point, projector pixel) calibrate the projector like a camera.
Data: a camera calibration of the plane at several poses (its stations: a printed target on the
plane) and correspondences ``pose,cam_u,cam_v,proj_u,proj_v`` (``pose`` a station name of the
calibration: the plane pose the point was projected on).

* :func:`plane_points`: each camera pixel undistorted into a ray, met with its station's target plane
  (``z = 0`` of ``T_cam0_object``): the point in the target frame and in cam0.
* :func:`calibrate_projector_dlt`: the seed's way — the projector's projection matrix by DLT from the
  points in cam0 (the poses together make them non-coplanar), decomposed into K (with skew), R, t: the
  projector's pose ``T_proj_cam0`` in the camera's frame; no distortion.
* :func:`calibrate_projector_ml`: maximum likelihood jointly with the camera: Stage 1 on a rig of two
  cameras, the camera (its own views of the target) and the projector (the plane points as its target,
  its pixels as its image points), the plane poses shared; the projector's intrinsics (``terms``: its
  distortion), the rig pose ``T_proj_cam0`` and the covariance of everything.  The result is an ordinary
  rigcal calibration: ``rigcal triangulate`` measures with it (camera pixel + projector pixel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.calib.init import initialise
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.classical.dlt import dlt_calibrate
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import DegenerateDataError, InputError
from rigcal.io.measurements import Correspondences
from rigcal.result import Calibration

Array = NDArray[np.float64]

PROJECTOR = "projector"


def plane_points(cal: Calibration, corr: Correspondences) -> tuple[Array, Array, NDArray[np.int64]]:
    """``(points in the target frame (n, 3), in cam0 (n, 3), station index (n,))`` of the projected points
    (module docstring).  Unknown poses and points whose ray misses the plane raise InputError."""
    index = {n: s for s, n in enumerate(cal.station_names)}
    unknown = sorted(set(corr.pose) - set(index))
    if unknown:
        raise InputError(f"pose {unknown[0]!r} is not a station of the camera calibration "
                         f"({', '.join(cal.station_names[:6])}{'...' if len(cal.station_names) > 6 else ''})")
    st = np.array([index[p] for p in corr.pose])
    cam = cal.cameras[0]
    rays = cam.unproject(corr.cam_uv)
    if not np.all(np.isfinite(rays)):
        raise InputError("some camera pixels cannot be undistorted (outside the calibrated model)")
    X_obj = np.zeros((len(st), 3))
    X_cam = np.zeros((len(st), 3))
    for s in np.unique(st):
        T = cal.T_cam0_object[s]
        if T is None:
            raise InputError(f"station {cal.station_names[s]} has no solved plane pose")
        T = np.asarray(T, dtype=float)
        sel = st == s
        n, t = T[:3, 2], T[:3, 3]
        d = rays[sel]
        lam = (n @ t) / (d @ n)
        if np.any(~(lam > 0)):
            raise InputError(f"pose {cal.station_names[s]}: a camera ray does not meet the plane in front of it")
        P = lam[:, None] * d
        X_cam[sel] = P
        X_obj[sel] = (P - t) @ T[:3, :3]
    return X_obj, X_cam, st


@dataclass
class ProjectorDLT:
    camera: CameraModel          # the projector as a pinhole camera
    T_proj_cam0: Array
    rms_px: float


def calibrate_projector_dlt(cal: Calibration, corr: Correspondences,
                            size: tuple[int, int] | None = None) -> ProjectorDLT:
    """The projector by DLT through the camera (module docstring); ``size`` its pixels (w, h)."""
    _, X_cam, st = plane_points(cal, corr)
    if len(np.unique(st)) < 2:
        raise DegenerateDataError("the projected points lie on one plane pose: the DLT needs two or more")
    r = dlt_calibrate(X_cam, corr.proj_uv)
    w, h = size or corr.proj_size or _guess_size(corr.proj_uv)
    return ProjectorDLT(r.camera((w, h), PROJECTOR), r.T_cam_world, r.rms_px)


def _guess_size(uv: Array) -> tuple[int, int]:
    return int(np.ceil(uv[:, 0].max() + 1)), int(np.ceil(uv[:, 1].max() + 1))


def calibrate_projector_ml(cal: Calibration, corr: Correspondences, terms: tuple[str, ...] = (),
                           size: tuple[int, int] | None = None) -> Calibration:
    """Camera and projector in one Stage 1 solve (module docstring)."""
    X_obj, _, st = plane_points(cal, corr)
    w, h = size or corr.proj_size or _guess_size(corr.proj_uv)
    o = cal.observations
    stations = []
    for s, name in enumerate(cal.station_names):
        sel = (o.station == s) & (o.camera == 0) & cal.inlier
        psel = st == s
        if not sel.any() or not psel.any():
            continue
        cam_view = View(o.object_points[sel], o.image_points[sel], cal.cameras[0].image_size, o.point_id[sel])
        proj_view = View(X_obj[psel], corr.proj_uv[psel], (w, h))
        stations.append(Station([cam_view, proj_view], name=name))
    if len(stations) < 3:
        raise DegenerateDataError(f"{len(stations)} plane poses carry both the target and projected points: "
                                  "the joint calibration needs 3 or more")
    data = Dataset(stations, [cal.camera_names[0], PROJECTOR])
    cam_terms = tuple(cal.cameras[0].terms)
    # Stage 1 takes each camera's terms from its initial model: the camera's own, the projector's ``terms``
    init = initialise(data, cam_terms)
    p = init.cameras[1]
    init.cameras[1] = CameraModel(p.width, p.height, p.fx, p.fy, p.cx, p.cy, terms=tuple(terms), name=PROJECTOR)
    return calibrate_stage1(data, Stage1Options(terms=cam_terms, reject=False), initial=init)
