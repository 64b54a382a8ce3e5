"""Images to calibration on real image sets, against OpenCV and the reference results shipped with them.

The OpenCV stereo set is bundled with rigcal, so those checks always run; the ROS-Industrial sets live
in ../shared/data and their checks skip, saying so, where that folder is absent.
"""

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.data import opencv_left_right_path
from rigcal.data.references import BOUGUET_STEREO_T_MM
from rigcal.dataset import Dataset, Station, View
from rigcal.detect import detect_file, parse_pattern

OPENCV_MODEL = ("radial3", "radial5", "radial7", "decentering2")       # k1 k2 p1 p2 k3
NO_REJECT = Stage1Options(terms=OPENCV_MODEL, reject=False)            # all points, as OpenCV uses them
CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)

# detection and calibration of the real image sets against their reference results
pytestmark = pytest.mark.slow
BOARD = np.zeros((54, 3))
BOARD[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 30.0
SHARED = Path(os.environ.get("RIGCAL_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def view_of(detection):
    return View(detection.object_points, detection.image_points, detection.image_size, detection.point_ids)


def opencv_corners(files, half_window):
    """cv2.findChessboardCorners + cornerSubPix: the OpenCV pipeline's corners (None where not found)."""
    out = []
    for f in files:
        gray = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(gray, (9, 6))
        out.append(cv2.cornerSubPix(gray, c, (half_window, half_window), (-1, -1), CRITERIA).reshape(-1, 2)
                   if ok else None)
    return out


def opencv_calibration(corners):
    obj = [BOARD.astype(np.float32)] * len(corners)
    rms, K, dist, _, _, std, _, _ = cv2.calibrateCameraExtended(obj, [c.astype(np.float32) for c in corners],
                                                               (640, 480), None, None)
    return rms, np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]]), std[:4, 0]


@pytest.fixture(scope="module")
def images():
    folder = opencv_left_right_path()
    return sorted(folder.glob("left*.jpg")), sorted(folder.glob("right*.jpg"))


@pytest.fixture(scope="module")
def detections(images):
    spec = parse_pattern("chessboard:9x6:30")
    return [[detect_file(f, spec) for f in files] for files in images]


def test_rigcal_detects_the_board_wherever_opencv_does(images, detections):
    for files, dets in zip(images, detections):
        cv_found = [c is not None for c in opencv_corners(files, 11)]
        assert all(d.found for d, ok in zip(dets, cv_found) if ok)
        assert sum(cv_found) == len(files) == 13


@pytest.mark.parametrize("camera", [0, 1], ids=["left", "right"])
def test_single_camera_agrees_with_opencv(camera, images, detections):
    cal = calibrate_stage1(Dataset([Station([view_of(d)]) for d in detections[camera]]), NO_REJECT)
    ours = cal.cameras[0].params[:4]
    # OpenCV with the corner window that suits this board (7: its best here, lowest RMS); its own std
    rms_cv, K_cv, std_cv = opencv_calibration(opencv_corners(images[camera], 7))
    assert np.all(np.abs(ours - K_cv) <= 3 * std_cv), (ours, K_cv, std_cv)
    assert cal.rms <= 1.02 * rms_cv          # rigcal's corners fit at least as well as OpenCV's


def test_on_opencvs_own_corners_rigcal_reproduces_opencvs_calibration(images):
    corners = opencv_corners(images[0], 11)      # the OpenCV samples' 11x11 window
    rms_cv, K_cv, std_cv = opencv_calibration(corners)
    ds = Dataset([Station([View(BOARD, c.astype(float), (640, 480))]) for c in corners])
    cal = calibrate_stage1(ds, NO_REJECT)
    assert np.all(np.abs(cal.cameras[0].params[:4] - K_cv) <= 0.05 * std_cv)
    assert cal.rms == pytest.approx(rms_cv, rel=5e-3)


def test_stereo_baseline_agrees_with_opencv_and_bouguet(images, detections):
    ds = Dataset([Station([view_of(a), view_of(b)]) for a, b in zip(*detections)], ["left", "right"])
    baseline = np.linalg.norm(calibrate_stage1(ds, Stage1Options(terms=OPENCV_MODEL)).T_cam_cam0[1][:3, 3])
    for half_window in (11, 7):
        left, right = (opencv_corners(files, half_window) for files in images)
        obj = [BOARD.astype(np.float32)] * len(left)
        f32 = lambda cs: [c.astype(np.float32) for c in cs]  # noqa: E731
        r1 = cv2.calibrateCamera(obj, f32(left), (640, 480), None, None)
        r2 = cv2.calibrateCamera(obj, f32(right), (640, 480), None, None)
        out = cv2.stereoCalibrate(obj, f32(left), f32(right), r1[1], r1[2], r2[1], r2[2], (640, 480),
                                  flags=cv2.CALIB_USE_INTRINSIC_GUESS)
        assert abs(baseline / np.linalg.norm(out[6]) - 1) < 0.005
    assert abs(baseline / np.linalg.norm(BOUGUET_STEREO_T_MM) - 1) < 0.01


def shared_set(name):
    folder = SHARED / name / "images"
    if not folder.is_dir():
        pytest.skip(f"{folder} is absent (the larger real data sets live in ../shared/data)")
    return sorted(folder.glob("*.png"))


def calibrate_set(files, pattern, terms):
    spec = parse_pattern(pattern)
    views = [view_of(d) for d in (detect_file(f, spec) for f in files) if d.found]
    assert len(views) == len(files)
    return calibrate_stage1(Dataset([Station([v]) for v in views]), Stage1Options(terms=terms, reject=False))


def assert_within_3_std(cal, reference):
    cam, std = cal.cameras[0], cal.camera_std(0)
    for name, value in reference.items():
        z = (cam.params[cam.param_names.index(name)] - value) / std[name]
        assert abs(z) <= 3, f"{name}: {z:+.2f} std from the reference"


def test_circle_grid_set_matches_its_reference_intrinsics():
    files = shared_set("ic_handeye_circlegrid_10x10")
    # robot_cal_tools' intrinsic calibration of this set (reference/camera_intr_calibrated.yaml);
    # it is matched by OpenCV's 5-coefficient model on all points
    cal = calibrate_set(files, "circles:10x10:25.4", OPENCV_MODEL)
    assert cal.rms < 0.5                                   # upstream's intrinsic test: sqrt(cost/obs) < 0.5 px
    assert_within_3_std(cal, {"fx": 542.324, "fy": 543.515, "cx": 320.474, "cy": 226.039})


def test_charuco_set_matches_its_reference_intrinsics():
    files = shared_set("ic_handeye_charuco_static_cam")
    # industrial_calibration's calibrated pinhole intrinsics (reference/camera_intr.yaml): no distortion
    cal = calibrate_set(files, "charuco:5x7:36.195:18.256:DICT_6X6_250", ())
    assert cal.rms < 1.5                                   # upstream's threshold, sqrt(cost/obs) < 1.5 px
    assert_within_3_std(cal, {"fx": 1352.02747, "fy": 1356.14287, "cx": 789.67065, "cy": 627.2995})


# ----------------------------------------------------------------- issue 10 b): no gross point kept
# Every board a good OpenCV detector finds is found, and a calibration on all the detected points
# (no outlier rejection) has no residual beyond 5 pixel sigmas. The distortion model must fit the
# lens, or its systematic residuals at the image border are what exceeds 5 sigma: the circle-grid
# set needs the full model (7.5 sigma with k1, k2 alone, all of it in the outer 30 px of the image).
FULL_MODEL = ("radial3", "radial5", "radial7", "decentering2", "decentering4", "thinprism2", "thinprism4")


def max_residual_in_sigmas(cal):
    return float(np.linalg.norm(cal.residuals, axis=1).max() / np.sqrt(cal.covariance.sigma2))


@pytest.mark.parametrize("camera", [0, 1], ids=["left", "right"])
def test_stereo_set_no_reject_calibration_has_no_residual_beyond_5_sigma(camera, detections):
    cal = calibrate_stage1(Dataset([Station([view_of(d)]) for d in detections[camera]]),
                           Stage1Options(reject=False))                       # rigcal's default model
    assert max_residual_in_sigmas(cal) <= 5.0


def test_stereo_set_boards_found_wherever_sb_finds_them(images, detections):
    for files, dets in zip(images, detections):
        for f, d in zip(files, dets):
            ok, _ = cv2.findChessboardCornersSB(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE), (9, 6),
                                                cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
            assert d.found or not ok, f.name


def test_circle_grid_set_every_board_found_and_no_residual_beyond_5_sigma():
    files = shared_set("ic_handeye_circlegrid_10x10")
    params = cv2.SimpleBlobDetector_Params()
    params.minArea, params.maxArea = 25, 5000
    params.filterByConvexity = params.filterByInertia = params.filterByCircularity = False
    found_cv = 0
    for f in files:
        gray = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        found_cv += any(cv2.findCirclesGrid(gray, (10, 10), flags=cv2.CALIB_CB_SYMMETRIC_GRID, blobDetector=b)[0]
                        for b in (None, cv2.SimpleBlobDetector_create(params)))
    spec = parse_pattern("circles:10x10:25.4")
    assert sum(detect_file(f, spec).found for f in files) >= found_cv
    cal = calibrate_set(files, "circles:10x10:25.4", FULL_MODEL)             # asserts every board found
    assert max_residual_in_sigmas(cal) <= 5.0


def test_charuco_set_every_board_found_and_no_residual_beyond_5_sigma():
    files = shared_set("ic_handeye_charuco_static_cam")
    spec = parse_pattern("charuco:5x7:36.195:18.256:DICT_6X6_250")
    board = cv2.aruco.CharucoBoard((5, 7), 36.195, 18.256, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    detector = cv2.aruco.CharucoDetector(board)
    for f in files:
        corners, ids, _, _ = detector.detectBoard(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
        assert detect_file(f, spec).n_points >= (0 if ids is None else len(ids)), f.name
    cal = calibrate_set(files, "charuco:5x7:36.195:18.256:DICT_6X6_250", ("radial3", "radial5"))
    assert max_residual_in_sigmas(cal) <= 5.0
