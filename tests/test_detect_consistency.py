"""Gross corners after refinement are dropped and reported (rigcal.detect.consistency; issue 10, point 3)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rigcal.detect import detect_pattern, draw_overlay, load_image, parse_pattern
from rigcal.detect.chessboard import find_chessboard_corners
from rigcal.detect.consistency import gross_corners, local_residuals, run_off
from rigcal.detect.image import as_gray, to_float, to_uint8
from rigcal.detect.render import pinhole_homography, render_target
from rigcal.detect.subpix import refine_corners
from rigcal.geometry import matrix_from_rotvec

DATA = Path(__file__).resolve().parents[1] / "src" / "rigcal" / "data" / "opencv_left_right"
IMAGES = sorted(DATA.glob("*.jpg"))
SPEC = parse_pattern("chessboard:9x6:1")


def move_corner(gray: np.ndarray, centre: np.ndarray, shift: tuple[float, float], sigma: float) -> np.ndarray:
    """The image with its content near ``centre`` moved by ``shift`` px (a smooth Gaussian bump of the
    displacement, width ``sigma``: the neighbouring corners stay where they are)."""
    h, w = gray.shape
    X, Y = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    g = np.exp(-((X - centre[0]) ** 2 + (Y - centre[1]) ** 2) / (2 * sigma ** 2))
    mx, my = (X - shift[0] * g).astype(np.float32), (Y - shift[1] * g).astype(np.float32)
    return cv2.remap(gray, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)


def _corrupted(name: str = "left01.jpg", cid: int = 22, angle_deg: float = 30.0):
    gray = as_gray(load_image(DATA / name))
    clean = detect_pattern(gray, SPEC)
    true = clean.image_points[cid]
    spacing = np.sort(np.linalg.norm(clean.image_points - true, axis=1))[1]
    a = np.deg2rad(angle_deg)
    bad = move_corner(gray, true, (6 * np.cos(a), 6 * np.sin(a)), 0.3 * spacing)
    return gray, bad, true, cid


def test_bundled_real_images_keep_every_corner():
    assert len(IMAGES) == 26
    for path in IMAGES:
        d = detect_pattern(load_image(path), SPEC)
        assert d.n_points == 54 and d.dropped == 0 and len(d.dropped_points) == 0, (path.name, d.message)
        assert "dropped" not in d.message


def test_corner_moved_by_6px_in_a_real_image_is_dropped_and_reported():
    _, bad, true, cid = _corrupted()
    # without the check the refined corner ends 4-13 px from the true corner (the case of issue 10)
    refined = refine_corners(to_float(bad), find_chessboard_corners(to_uint8(bad), 9, 6))
    assert 4.0 < np.linalg.norm(refined[cid] - true) < 13.0
    d = detect_pattern(bad, SPEC)
    assert d.dropped == 1 and d.n_points == 53
    assert cid not in d.point_ids
    assert 4.0 < np.linalg.norm(d.dropped_points[0] - true) < 13.0
    assert "1 corner dropped" in d.message
    # the overlay marks it with a red cross and says it in the caption
    img = draw_overlay(bad, d, SPEC, scale=1)
    x, y = np.round(d.dropped_points[0]).astype(int)
    patch = img[y - 3:y + 4, x - 3:x + 4].reshape(-1, 3).astype(int)
    assert np.any((patch[:, 2] > 200) & (patch[:, 0] < 60) & (patch[:, 1] < 60))


@pytest.mark.parametrize("name,cid", [("left05.jpg", 20), ("right02.jpg", 0), ("right12.jpg", 53),
                                      ("left12.jpg", 8), ("right05.jpg", 30)])
def test_moved_corner_dropped_anywhere_on_the_board(name, cid):
    _, bad, _true, cid = _corrupted(name, cid, angle_deg=37.0 * cid)
    d = detect_pattern(bad, SPEC)
    assert cid not in d.point_ids and d.dropped >= 1
    assert d.n_points >= 52                          # at most a neighbour goes with it


def test_dropped_corners_reach_the_job_report(tmp_path):
    from rigcal.pipeline.detection import detect_images
    from rigcal.report.detection import detection_lines

    _, bad, _, _ = _corrupted()
    cv2.imwrite(str(tmp_path / "a01.png"), bad)
    cv2.imwrite(str(tmp_path / "a02.png"), as_gray(load_image(DATA / "left02.jpg")))
    report = detect_images([tmp_path], "chessboard:9x6:25", progress=False, workers=1,
                           overlays_dir=tmp_path / "ov")
    by_name = {r.path.name: r for r in report.images}
    assert by_name["a01.png"].dropped == 1 and by_name["a01.png"].n_points == 53
    assert by_name["a02.png"].dropped == 0 and by_name["a02.png"].n_points == 54
    assert "1 point dropped in 1 image (refinement ran off, off the local grid, or a dot cut by the image border)" \
        in detection_lines(report)


@pytest.mark.slow
def test_rendered_boards_keep_every_corner():
    spec = parse_pattern("chessboard:9x6:30")
    _, xyz = spec.object_points()
    K = np.array([[700.0, 0, 319.5], [0, 700.0, 239.5], [0, 0, 1]])
    rng = np.random.default_rng(4)
    for k in range(6):
        axis = np.r_[rng.normal(size=2), 0.0]
        R = matrix_from_rotvec(axis / np.linalg.norm(axis) * np.deg2rad(rng.uniform(0, 50))) @ \
            matrix_from_rotvec([0, 0, rng.uniform(0, 2 * np.pi)])
        t = np.array([0, 0, rng.uniform(450, 800)]) - R @ xyz.mean(axis=0)
        img = render_target(spec, pinhole_homography(K, R, t), (640, 480), blur=rng.uniform(0.5, 1.5),
                            noise=0.01, seed=k)
        d = detect_pattern(img, spec)
        assert d.n_points == 54 and d.dropped == 0


def _distorted_grid(cols: int = 9, rows: int = 6, pitch: float = 30.0):
    """A board seen through a pinhole camera with strong barrel distortion (k1 = -0.3)."""
    r, c = np.divmod(np.arange(cols * rows), cols)
    xy = np.c_[c, r] * pitch
    K = np.array([[540.0, 0, 320], [0, 540.0, 240], [0, 0, 1]])
    R = matrix_from_rotvec([0.3, -0.2, 0.1])
    t = np.array([-120.0, -75.0, 450.0])
    p = (R @ np.c_[xy, np.zeros(len(xy))].T).T + t
    n = p[:, :2] / p[:, 2:]
    n = n * (1 - 0.3 * (n ** 2).sum(axis=1, keepdims=True))
    return xy, n @ K[:2, :2].T + K[:2, 2]


def test_local_homography_flags_one_gross_point_and_only_it():
    xy, uv = _distorted_grid()
    rng = np.random.default_rng(0)
    uv = uv + rng.normal(0, 0.1, uv.shape)
    assert np.nanmax(local_residuals(xy, uv, 30.0)) < 1.0
    assert not gross_corners(xy, None, uv, 30.0).any()
    for i in (0, 4, 22, 53):
        bad = uv.copy()
        bad[i] += [4.0, -2.0]                          # 4.5 px
        got = gross_corners(xy, None, bad, 30.0)
        assert np.flatnonzero(got).tolist() == [i]


def test_run_off_is_a_fraction_of_the_spacing():
    _xy, uv = _distorted_grid()
    moved = uv.copy()
    moved[:, 0] += 0.5                                  # normal refinement shifts
    moved[3] += [9.0, 0.0]                              # > 0.25 of the ~30 px spacing
    moved[7] = uv[7]                                    # unchanged: not a run-off
    assert np.flatnonzero(run_off(uv, moved)).tolist() == [3]


def test_partial_and_tiny_sets_are_not_tested():
    xy, uv = _distorted_grid()
    keep = np.array([0, 1, 9, 10])                      # too few neighbours for a homography
    assert not gross_corners(xy[keep], None, uv[keep] + [[5.0, 0], [0, 0], [0, 0], [0, 0]], 30.0).any()
    line = np.arange(9)                                 # one row: collinear neighbours
    assert np.all(np.isnan(local_residuals(xy[line], uv[line], 30.0)))
