"""Detection on the real image sets of ../shared/data (skipped where that folder is absent).

The location is ``<repo>/../shared/data`` (``Path(__file__).resolve().parents[2] / "shared" /
"data"``), or the folder named by the environment variable RIGCAL_SHARED_DATA.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigcal.detect import detect_file, load_image, parse_pattern
from rigcal.detect.charuco import detect_charuco
from rigcal.detect.ellipse_bias import apply_homography, homography_jacobian_det
from rigcal.geometry import homography_dlt

# detection over the real image sets in ../shared/data
pytestmark = pytest.mark.slow


def _shared_data() -> Path:
    env = os.environ.get("RIGCAL_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"


def _image_set(name: str, pattern: str) -> list[Path]:
    folder = _shared_data() / name
    files = sorted(folder.glob(pattern),
                   key=lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)])
    if not files:
        pytest.skip(f"real images {folder}/{pattern} not found (shared data absent; set RIGCAL_SHARED_DATA)")
    return files


@pytest.fixture(scope="module")
def stereo_chessboard() -> list[Path]:
    return _image_set("opencv_left_right", "*.jpg")


@pytest.fixture(scope="module")
def circle_grid() -> list[Path]:
    return _image_set("ic_handeye_circlegrid_10x10/images", "*.png")


@pytest.fixture(scope="module")
def charuco_set() -> list[Path]:
    return _image_set("ic_handeye_charuco_static_cam/images", "*.png")


# ------------------------------------------------------------------------------------- chessboard

def test_chessboard_found_wherever_opencv_finds_it_and_in_opencv_order(stereo_chessboard):
    spec = parse_pattern("chessboard:9x6:30")
    assert len(stereo_chessboard) == 26
    n_found = 0
    for path in stereo_chessboard:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        ok, corners = cv2.findChessboardCorners(gray, (9, 6))
        d = detect_file(path, spec)
        if not ok:
            continue
        assert d.n_points == 54, path.name
        # same order as OpenCV (another order would be tens of pixels off nearly everywhere)
        assert np.median(np.linalg.norm(d.image_points - corners.reshape(-1, 2), axis=1)) < 0.5, path.name
        n_found += 1
    assert n_found == 26


# Bouguet's Camera Calibration Toolbox on the same images (SOURCE.md, fifth calibration example)
BOUGUET_FX = {"left": 533.00371, "right": 536.98262}


def _calibrate(points: list[np.ndarray], spec) -> tuple[float, float]:
    _, xyz = spec.object_points()
    rms, K, *_ = cv2.calibrateCamera([xyz.astype(np.float32)] * len(points),
                                     [p.astype(np.float32) for p in points], (640, 480), None, None,
                                     flags=cv2.CALIB_FIX_ASPECT_RATIO)
    return rms, K[0, 0]


def test_chessboard_corners_calibrate_better_than_opencv_cornersubpix_11(stereo_chessboard):
    """Reprojection RMS halves against the usual cornerSubPix(11x11), and f agrees with Bouguet's."""
    spec = parse_pattern("chessboard:9x6:30")
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
    for side in ("left", "right"):
        ours, ref = [], []
        for path in stereo_chessboard:
            if not path.name.startswith(side):
                continue
            gray = load_image(path)
            ours.append(detect_file(path, spec).image_points)
            _, corners = cv2.findChessboardCorners(gray, (9, 6))
            ref.append(cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria).reshape(-1, 2))
        rms_ours, f_ours = _calibrate(ours, spec)
        rms_ref, _ = _calibrate(ref, spec)
        assert rms_ours < 0.2 and rms_ours < 0.5 * rms_ref, side
        assert abs(f_ours - BOUGUET_FX[side]) < 1.5, side


def test_chessboard_id0_is_next_to_a_black_corner_square(stereo_chessboard):
    """The colour rule that makes a 9x6 board's order unique holds on the real images."""
    spec = parse_pattern("chessboard:9x6:30")
    for path in stereo_chessboard:
        d = detect_file(path, spec)
        gray = load_image(path).astype(float)
        g = d.image_points.reshape(6, 9, 2)
        first = g[0:2, 0:2].reshape(-1, 2).mean(axis=0)     # inner square between ids 0, 1, 9, 10
        second = g[0:2, 1:3].reshape(-1, 2).mean(axis=0)    # its neighbour along the row
        u0, v0 = np.round(first).astype(int)
        u1, v1 = np.round(second).astype(int)
        assert gray[v0 - 2:v0 + 3, u0 - 2:u0 + 3].mean() < gray[v1 - 2:v1 + 3, u1 - 2:u1 + 3].mean(), path.name


# ------------------------------------------------------------------------------------- circle grid

def test_ros_industrial_circle_grid_all_found_with_big_dot_at_id0(circle_grid):
    spec = parse_pattern("circles:10x10:25.4")
    assert len(circle_grid) == 15
    signs = []
    for path in circle_grid:
        d = detect_file(path, spec)
        if path.name == "2.png":    # its big dot is cut by the image border: no unbiased centre, dropped
            assert d.n_points == 99 and 0 not in d.point_ids and d.dropped == 1, d.message
            assert "cut by the image border" in d.message and "id 0" in d.message
            continue
        assert d.n_points == 100 and d.dropped == 0, f"{path.name}: {d.message}"
        gray = load_image(path)
        # the big dot: more dark pixels around id 0 than around any other point
        spacing = np.median(np.linalg.norm(np.diff(d.image_points.reshape(10, 10, 2), axis=1), axis=2))
        r = int(round(0.4 * spacing))
        dark = []
        for u, v in np.round(d.image_points).astype(int):
            patch = gray[max(0, v - r):v + r + 1, max(0, u - r):u + r + 1]
            dark.append((patch < 0.5 * (int(patch.min()) + int(patch.max()))).sum())
        dark = np.array(dark)
        assert np.argmax(dark) == 0 and dark[0] > 2 * np.median(dark), path.name
        H = homography_dlt(d.object_points[:, :2], d.image_points)
        signs.append(np.sign(homography_jacobian_det(H, d.object_points[:, :2])))
        # the points form the lattice: a homography fits within lens distortion
        assert np.abs(apply_homography(H, d.object_points[:, :2]) - d.image_points).max() < 3.0
    assert np.all(np.concatenate(signs) == 1.0)     # one handedness everywhere: right-handed, z into the target


def test_circle_grid_points_are_opencvs_blobs_refined(circle_grid):
    spec = parse_pattern("circles:10x10:25.4")
    path = circle_grid[0]
    ok, centres = cv2.findCirclesGrid(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), (10, 10),
                                      flags=cv2.CALIB_CB_SYMMETRIC_GRID)
    assert ok
    d = detect_file(path, spec)
    raw = detect_file(path, spec, refine=False)
    centres = centres.reshape(-1, 2)
    for pts in (d.image_points, raw.image_points):
        nearest = np.linalg.norm(pts[:, None] - centres[None], axis=2).min(axis=1)
        assert nearest.max() < 0.5
    assert 0.01 < np.linalg.norm(d.image_points - raw.image_points, axis=1).mean() < 0.3


# ------------------------------------------------------------------------------------- ChArUco

# SOURCE.md: OpenCV's CharucoDetector finds [24,20,4,22,14,19,24,16,24,13,24,24,14,24,20,8] corners in upstream
# images 0..15; the stored subset is 0, 1, 3, 5, 6, 8, 10, 11, 13, 14.
SOURCE_COUNTS = {0: 24, 1: 20, 3: 22, 5: 19, 6: 24, 8: 24, 10: 24, 11: 24, 13: 24, 14: 20}


def test_charuco_counts_match_source_md_with_opencv_defaults(charuco_set):
    spec = parse_pattern("charuco:5x7:36.195:18.256:DICT_6X6_250")
    assert {int(p.stem) for p in charuco_set} == set(SOURCE_COUNTS)
    for path in charuco_set:
        d = detect_charuco(load_image(path), spec, refine_markers=False)
        assert d.n_points == SOURCE_COUNTS[int(path.stem)], path.name


def test_charuco_with_marker_refinement_finds_at_least_as_many_consistent_corners(charuco_set):
    spec = parse_pattern("charuco:5x7:36.195:18.256:DICT_6X6_250")
    total = 0
    for path in charuco_set:
        d = detect_file(path, spec)
        plain = detect_charuco(load_image(path), spec, refine_markers=False)
        assert d.n_points >= SOURCE_COUNTS[int(path.stem)], path.name
        assert d.image_size == (1600, 1200)
        assert len(np.unique(d.point_ids)) == d.n_points and d.point_ids.max() < 24
        # the corners found by OpenCV's defaults are unchanged
        common = np.isin(d.point_ids, plain.point_ids)
        np.testing.assert_allclose(d.image_points[common], plain.image_points, atol=1e-6)
        # every corner agrees with the homography of the others (lens distortion: ~1 px)
        H = homography_dlt(d.object_points[:, :2], d.image_points)
        assert np.abs(apply_homography(H, d.object_points[:, :2]) - d.image_points).max() < 2.5, path.name
        total += d.n_points
    assert total >= sum(SOURCE_COUNTS.values())
