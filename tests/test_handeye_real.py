"""Hand-eye on the two real robot sets of ../shared/data, against their upstream thresholds and OpenCV.

Upstream (ros-industrial/industrial_calibration, examples/extrinsic_hand_eye.cpp; see each set's
SOURCE.md) accepts a hand-eye calibration when
  * sqrt(final cost per residual) < 1.5 px, Ceres' cost being 0.5 * sum r^2 over the scalar residuals
    of the points projected through the hand-eye chain: RMS of the residual norms / 2;
  * the mean position difference of the camera-to-target pose from the hand-eye chain and from a
    per-image PnP is < 20 mm (circle grid) / 6 mm (ChArUco), and the mean orientation difference
    < 3 deg / 1.5 deg.
Stage 1's station poses are rigcal's PnP (with its own intrinsics).  The pixel threshold belongs to a
method that minimises pixel errors (upstream's), so it is checked on rigcal's reprojection method;
the pose thresholds on both the optimal and the reprojection method, and the agreement with
cv2.calibrateHandEye (Park, same inputs) is measured with the same pose-difference statistics.
The sets are absent from a user's fresh clone: the tests then skip, saying so.
"""

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigcal.calib.stage1 import Stage1Options
from rigcal.detect import parse_pattern
from rigcal.geometry import invert_transform, rotation_angle
from rigcal.handeye.calibrate import HandEyeOptions
from rigcal.handeye.stage3 import station_pose_from_robot
from rigcal.pipeline.jobs import calibrate_images, run_handeye

OPENCV_MODEL = ("radial3", "radial5", "radial7", "decentering2")

# whole calibrations (detection, Stage 1, hand-eye) of the real robot image sets
pytestmark = pytest.mark.slow


def shared(name: str) -> Path:
    env = os.environ.get("RIGCAL_SHARED_DATA")
    folder = (Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data") / name
    if not (folder / "images").is_dir():
        pytest.skip(f"{folder} is absent (the larger real data sets live in ../shared/data)")
    return folder


def pose_differences(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Mean position (mm) and orientation (deg) differences of two stacks of camera-to-target poses."""
    pos = np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=1)
    ori = np.rad2deg(rotation_angle(np.swapaxes(T_a[:, :3, :3], 1, 2) @ T_b[:, :3, :3]))
    return float(pos.mean()), float(ori.mean())


def chain_poses(cal, he, eye_to_hand):
    X, Z = he.X, he.Z
    st = he.station_indices(cal.station_names)
    A = np.stack([cal.T_world_tcp[s] for s in st])
    return st, A, station_pose_from_robot(A, X, Z, eye_to_hand)


def opencv_park_chain(A, T_pnp, eye_to_hand):
    """Camera-to-target poses from cv2.calibrateHandEye (Park) on the same inputs, as OpenCV documents them."""
    if eye_to_hand:
        G = [invert_transform(a) for a in A]                       # base2gripper
    else:
        G = list(A)                                                # gripper2base
    R, t = cv2.calibrateHandEye([g[:3, :3] for g in G], [g[:3, 3] for g in G], [p[:3, :3] for p in T_pnp],
                                [p[:3, 3] for p in T_pnp], method=cv2.CALIB_HAND_EYE_PARK)
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = R, t.ravel()
    if eye_to_hand:                                                 # H = T_world_cam0; X averaged
        Xs = invert_transform(A) @ H @ T_pnp
        X = np.eye(4)
        U, _, Vt = np.linalg.svd(Xs[:, :3, :3].sum(0))
        X[:3, :3], X[:3, 3] = U @ Vt, Xs[:, :3, 3].mean(0)
        return station_pose_from_robot(A, X, H, True)
    Zs = A @ H @ T_pnp                                              # H = T_tcp_cam0; Z averaged
    Z = np.eye(4)
    U, _, Vt = np.linalg.svd(Zs[:, :3, :3].sum(0))
    Z[:3, :3], Z[:3, 3] = U @ Vt, Zs[:, :3, 3].mean(0)
    return station_pose_from_robot(A, H, Z, False)


CASES = {
    # name: (pattern, Stage 1 options, eye_to_hand, position mm, orientation deg)
    "ic_handeye_circlegrid_10x10": ("circles:10x10:25.4", Stage1Options(terms=OPENCV_MODEL, reject=False), False,
                                    20.0, 3.0),
    "ic_handeye_charuco_static_cam": ("charuco:5x7:36.195:18.256:DICT_6X6_250",
                                      Stage1Options(terms=("radial3", "radial5")), True, 6.0, 1.5),
}


@pytest.fixture(scope="module", params=list(CASES))
def real_set(request):
    name = request.param
    folder = shared(name)
    pattern, options, eye_to_hand, pos_max, ori_max = CASES[name]
    cal, _ = calibrate_images([folder / "images"], parse_pattern(pattern), options, workers=1, progress=False)
    return name, folder, cal, eye_to_hand, pos_max, ori_max


@pytest.mark.parametrize("method", ["optimal", "reprojection"])
def test_real_robot_set_meets_the_upstream_thresholds(real_set, method):
    name, folder, cal, eye_to_hand, pos_max, ori_max = real_set
    assert cal.rms / 2 < 1.5                                        # Stage 1 itself (upstream's intrinsic test)
    run_handeye(cal, HandEyeOptions(method=method, eye_to_hand=eye_to_hand), folder / "poses", pose_units="m")
    he = cal.handeye
    assert he.solver["converged"]
    st, A, T_chain = chain_poses(cal, he, eye_to_hand)
    T_pnp = np.stack([cal.T_cam0_object[s] for s in st])
    pos, ori = pose_differences(T_chain, T_pnp)
    assert pos < pos_max and ori < ori_max, (name, method, pos, ori)
    if method == "reprojection":
        assert he.stage3.reprojection_rms() / 2 < 1.5
    # agreement with OpenCV's Park on the same robot poses and station poses
    pos_cv, ori_cv = pose_differences(T_chain, opencv_park_chain(A, T_pnp, eye_to_hand))
    assert pos_cv < pos_max and ori_cv < ori_max, (name, method, pos_cv, ori_cv)
