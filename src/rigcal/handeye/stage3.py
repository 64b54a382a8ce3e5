"""Stage 3: the positioning system's accuracy, as the hand-eye solution implies it (CalLab manual, Stage 3).

Given X, Z (:mod:`rigcal.handeye.optimal`), every station's robot reading ``A_s`` can be compared with
the pose ``A_s^pred = Z B_s X^-1`` that the camera saw.  The discrepancy ``e_s = (w_s, t_s)`` of
``A_s^-1 A_s^pred`` (TCP frame; see :func:`rigcal.geometry.pose_error_vector`) is the estimated world->TCP error of
that station: ``|t_s|`` in length units, ``|w_s|`` as an angle.  When the camera poses' covariance is
part of the error model only the robot's share ``Sigma_robot C_s^-1 e_s`` is blamed on the robot.

The corrected readings ``A_s exp(e_s^robot)`` are the poses the robot really had (to the precision
of the estimate).  Projecting the target through X, Z and a robot pose — measured or corrected —
shows the errors in pixels: with the measured poses the residuals are dominated by the robot's
errors, with the corrected ones they fall back to the Stage 1 level when the error model is right
("a measure of the correctness of the ratio used in the last Stage 2").
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.geometry import invert_transform, matrix_from_rotvec
from rigcal.result import PositioningAccuracy  # the result type lives in the base layer; re-exported here

Array = NDArray[np.float64]

__all__ = ["PositioningAccuracy", "positioning_accuracy", "station_pose_from_robot", "apply_error"]


def apply_error(A: Array, e: Array) -> Array:
    """``A_s Delta_s`` with ``Delta_s = (exp(w_s), t_s)`` (n, 4, 4): a reading moved by its error."""
    D = np.tile(np.eye(4), (len(A), 1, 1))
    D[:, :3, :3] = matrix_from_rotvec(e[:, :3])
    D[:, :3, 3] = e[:, 3:]
    return np.asarray(A, float) @ D


def station_pose_from_robot(A: Array, X: Array, Z: Array, eye_to_hand: bool) -> Array:
    """``T_cam0_object`` (n, 4, 4) implied by robot poses A: ``X^-1 A^-1 Z`` (eye-in-hand), ``Z^-1 A X``."""
    if eye_to_hand:
        return invert_transform(Z) @ A @ X
    return invert_transform(X) @ invert_transform(A) @ Z


def _reprojection_rms(cal: Any, stations: Sequence[int], T_cam0_object: Array, object_scale: Array) -> Array:
    """Per station, RMS (px) of the residual norms of its inlier points projected with the given poses."""
    obs = cal.observations
    out = np.full(len(stations), np.nan)
    index = {s: k for k, s in enumerate(stations)}
    sel = np.isin(obs.station, list(stations)) & cal.inlier
    if not sel.any():
        return out
    k_of = np.array([index[s] for s in obs.station[sel]])
    X = obs.object_points[sel] * object_scale
    p0 = np.einsum("nij,nj->ni", T_cam0_object[k_of, :3, :3], X) + T_cam0_object[k_of, :3, 3]
    cams = obs.camera[sel]
    r2 = np.empty(len(X))
    for c, cam in enumerate(cal.cameras):
        m = cams == c
        if m.any():
            T = cal.T_cam_cam0[c]
            pc = p0[m] @ T[:3, :3].T + T[:3, 3]
            r2[m] = np.sum((cam.project(pc) - obs.image_points[sel][m]) ** 2, axis=1)
    sums = np.bincount(k_of, weights=r2, minlength=len(stations))
    counts = np.bincount(k_of, minlength=len(stations))
    ok = counts > 0
    out[ok] = np.sqrt(sums[ok] / counts[ok])
    return out


def positioning_accuracy(cal: Any, stations: Sequence[int], A: Array, X: Array, Z: Array,
                         robot_errors: Array, sigma_t: float, sigma_r: float, *, eye_to_hand: bool = False,
                         object_scale: Sequence[float] = (1.0, 1.0, 1.0)) -> PositioningAccuracy:
    """Stage 3 figures for the stations ``stations`` (indices into ``cal``'s stations).

    ``robot_errors`` (n, 6) are the robot's share of the pose errors (``OptimalResult.robot_errors``);
    ``object_scale`` multiplies the object points (an estimated pattern scale).
    """
    A = np.asarray(A, float)
    e = np.asarray(robot_errors, float)
    A_corr = apply_error(A, e)
    scale = np.asarray(object_scale, float)
    rms_meas = _reprojection_rms(cal, stations, station_pose_from_robot(A, X, Z, eye_to_hand), scale)
    rms_corr = _reprojection_rms(cal, stations, station_pose_from_robot(A_corr, X, Z, eye_to_hand), scale)
    return PositioningAccuracy(
        stations=[cal.station_names[s] for s in stations],
        error_vectors=e,
        translation_error=np.linalg.norm(e[:, 3:], axis=1),
        rotation_error_deg=np.rad2deg(np.linalg.norm(e[:, :3], axis=1)),
        sigma_t=float(sigma_t), sigma_r_deg=float(np.rad2deg(sigma_r)),
        T_world_tcp_measured=A, T_world_tcp_corrected=A_corr,
        reprojection_rms_measured=rms_meas, reprojection_rms_corrected=rms_corr)
