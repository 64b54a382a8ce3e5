"""Chessboard detection on synthetic images with known corners (rigcal.detect.chessboard, subpix)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rigcal.data import opencv_left_right_path
from rigcal.detect import detect_pattern, parse_pattern, refine_points
from rigcal.detect.ellipse_bias import apply_homography
from rigcal.detect.render import pinhole_homography, render_target, similarity_homography
from rigcal.detect.subpix import corner_windows
from rigcal.geometry import matrix_from_rotvec

SPEC = parse_pattern("chessboard:9x6:30")
K = np.array([[700.0, 0, 319.5], [0, 700.0, 239.5], [0, 0, 1]])
SIZE = (640, 480)


def _pose_homography(rng: np.random.Generator, max_tilt_deg: float, distance: float = 600.0) -> np.ndarray:
    _, xyz = SPEC.object_points()
    axis = np.r_[rng.normal(size=2), 0.0]
    axis /= np.linalg.norm(axis)
    R = matrix_from_rotvec(axis * np.deg2rad(rng.uniform(0, max_tilt_deg))) @ \
        matrix_from_rotvec([0, 0, rng.uniform(0, 2 * np.pi)])
    t = np.array([0, 0, distance]) - R @ xyz.mean(axis=0)
    return pinhole_homography(K, R, t)


def _truth(H: np.ndarray, detection) -> np.ndarray:
    return apply_homography(H, detection.object_points[:, :2])


def test_subpixel_corners_match_rendered_truth_and_pixel_convention():
    """Anti-aliased renders: corners within 0.05 px on average, no half-pixel offset."""
    rng = np.random.default_rng(11)
    errors = []
    for k in range(4):
        H = _pose_homography(rng, 35.0)
        img = render_target(SPEC, H, SIZE, supersample=4, blur=0.8, noise=0.002, seed=k)
        d = detect_pattern(img, SPEC)
        assert d.found and d.n_points == 54 and d.message == ""
        np.testing.assert_array_equal(d.point_ids, np.arange(54))
        errors.append(d.image_points - _truth(H, d))
    e = np.concatenate(errors)
    dist = np.linalg.norm(e, axis=1)
    assert dist.mean() < 0.05
    assert dist.max() < 0.1
    # a pixel-convention error would show as a common offset of ~0.5 px
    assert np.all(np.abs(e.mean(axis=0)) < 0.01)


def test_refinement_improves_on_opencv_integer_quad_corners():
    rng = np.random.default_rng(5)
    H = _pose_homography(rng, 20.0)
    img = render_target(SPEC, H, SIZE, supersample=4, blur=0.8)
    raw = detect_pattern(img, SPEC, refine=False)
    fine = detect_pattern(img, SPEC)
    e_raw = np.linalg.norm(raw.image_points - _truth(H, raw), axis=1).mean()
    e_fine = np.linalg.norm(fine.image_points - _truth(H, fine), axis=1).mean()
    assert e_fine < 0.05 < e_raw


@pytest.mark.parametrize("angle", range(0, 360, 45))
def test_ids_follow_the_board_at_every_in_plane_rotation(angle):
    """A 9x6 board is unambiguous: id 0 is always the corner next to the black corner square."""
    H = similarity_homography(angle, 1.2, (320, 240), (120, 75))
    img = render_target(SPEC, H, SIZE, supersample=4, blur=0.7)
    d = detect_pattern(img, SPEC)
    assert d.found
    assert np.abs(d.image_points - _truth(H, d)).max() < 0.25   # a wrong id is >= 36 px off


def test_no_board_gives_zero_points_and_a_message():
    img = np.full((480, 640), 128, np.uint8)
    img[100:200, 100:300] = 30
    d = detect_pattern(img, SPEC)
    assert not d.found and d.n_points == 0
    assert d.image_points.shape == (0, 2) and d.object_points.shape == (0, 3) and d.point_ids.shape == (0,)
    assert "no 9x6 chessboard" in d.message
    assert d.image_size == (640, 480)


@pytest.mark.slow
def test_wrong_pattern_size_gives_zero_points():
    H = similarity_homography(10, 1.2, (320, 240), (120, 75))
    img = render_target(SPEC, H, SIZE, supersample=2, blur=0.7)
    d = detect_pattern(img, parse_pattern("chessboard:7x5:30"))
    assert not d.found and "7x5" in d.message
    for wrong in ("chessboard:8x6:30", "chessboard:10x6:30", "chessboard:9x7:30"):
        assert detect_pattern(img, parse_pattern(wrong)).n_points == 0
    # 6x9 is the same board turned by 90 degrees: a valid reading, right-handed like the 9x6 one
    d69 = detect_pattern(img, parse_pattern("chessboard:6x9:30"))
    assert d69.n_points == 54
    g = d69.image_points.reshape(9, 6, 2)
    x_dir, y_dir = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
    assert x_dir[0] * y_dir[1] - x_dir[1] * y_dir[0] > 0


def test_sixteen_bit_image_detects_like_eight_bit():
    H = _pose_homography(np.random.default_rng(3), 25.0)
    f = render_target(SPEC, H, SIZE, supersample=4, blur=0.8, dtype=np.float32)
    img12 = np.round(f * 4095).astype(np.uint16)      # a 12-bit camera in a 16-bit file
    img8 = np.round(f * 255).astype(np.uint8)
    d16, d8 = detect_pattern(img12, SPEC), detect_pattern(img8, SPEC)
    assert d16.found and d8.found
    assert np.abs(d16.image_points - _truth(H, d16)).max() < 0.1
    assert np.abs(d16.image_points - d8.image_points).max() < 0.05


def test_colour_input_and_string_spec():
    H = similarity_homography(0, 1.2, (320, 240), (120, 75))
    img = render_target(SPEC, H, SIZE, supersample=2, blur=0.7)
    bgr = np.dstack([img, img, img])
    d = detect_pattern(bgr, "chessboard:9x6:30")
    assert d.found and np.abs(d.image_points - _truth(H, d)).max() < 0.2


def test_window_is_0_3_of_the_corner_spacing_clipped():
    grid = np.stack(np.meshgrid(np.arange(5) * 10.0, np.arange(4) * 10.0), -1).reshape(-1, 2)
    assert np.all(corner_windows(grid) == 3)
    assert np.all(corner_windows(grid * 2) == 6)
    assert np.all(corner_windows(grid * 10) == 11)
    assert np.all(corner_windows(grid * 0.3) == 3)
    assert corner_windows(grid[:1]).tolist() == [11]


def test_refine_points_pulls_perturbed_corners_back():
    H = _pose_homography(np.random.default_rng(8), 20.0)
    img = render_target(SPEC, H, SIZE, supersample=4, blur=0.8)
    _, xyz = SPEC.object_points()
    truth = apply_homography(H, xyz[:, :2])
    start = truth + np.random.default_rng(0).uniform(-1.5, 1.5, truth.shape)
    got = refine_points(img, start, SPEC)
    assert got.shape == (54, 2) and got.dtype == np.float64
    assert np.linalg.norm(got - truth, axis=1).max() < 0.1
    got5 = refine_points(img, start, SPEC, window=5)
    assert np.linalg.norm(got5 - truth, axis=1).max() < 0.15
    assert refine_points(img, np.zeros((0, 2)), SPEC).shape == (0, 2)
    # a point outside the image is returned unchanged
    outside = refine_points(img, np.array([[-50.0, 10.0]]), SPEC)
    np.testing.assert_array_equal(outside, [[-50.0, 10.0]])


# ------------------------------------------------------------------------------------------------
# the findChessboardCornersSB fallback, the method reported, the order, the wrong-board refusal
# ------------------------------------------------------------------------------------------------

REAL = opencv_left_right_path()


def _no_margin_render(angle: float) -> tuple[np.ndarray, np.ndarray]:
    """A 9x6 board whose outer squares end at a dark surround (no white margin): the classic
    detector needs the margin, SB does not."""
    import cv2

    H = similarity_homography(angle, 1.2, (320, 240), (120, 75))
    f = render_target(SPEC, H, SIZE, supersample=2, dtype=np.float32)
    px = np.stack(np.meshgrid(np.arange(SIZE[0]), np.arange(SIZE[1])), -1).reshape(-1, 2).astype(float)
    b = apply_homography(np.linalg.inv(H), px).reshape(SIZE[1], SIZE[0], 2)
    f[(b[..., 0] < -30) | (b[..., 0] > 270) | (b[..., 1] < -30) | (b[..., 1] > 180)] = 0.12
    return np.round(cv2.GaussianBlur(f, (0, 0), 0.7) * 255).astype(np.uint8), H


@pytest.mark.parametrize("angle", [180, 270])
def test_sb_finds_the_board_the_classic_detector_misses(angle):
    from rigcal.detect.chessboard import find_chessboard_corners

    img, H = _no_margin_render(angle)
    assert find_chessboard_corners(img, 9, 6) is None
    d = detect_pattern(img, SPEC)
    assert d.method == "sb" and d.n_points == 54
    assert np.abs(d.image_points - _truth(H, d)).max() < 0.25     # the classic ids (a wrong id is >= 36 px off)


def test_method_is_classic_when_the_classic_detector_finds_the_board():
    H = similarity_homography(10, 1.2, (320, 240), (120, 75))
    assert detect_pattern(render_target(SPEC, H, SIZE, supersample=2, blur=0.7), SPEC).method == "classic"
    from rigcal.detect import detect_file
    assert detect_file(REAL / "left01.jpg", SPEC).method == "classic"
    assert detect_pattern(np.full((480, 640), 128, np.uint8), SPEC).method == ""


@pytest.mark.slow
def test_sb_points_come_in_the_classic_order_on_real_images():
    """SB's own order is the reverse of the classic's on these images; classic_order fixes it."""
    import cv2

    from rigcal.detect.chessboard import _smooth, classic_order, find_chessboard_corners, find_chessboard_corners_sb

    n_both = 0
    for path in sorted(REAL.glob("left*.jpg"))[:8]:
        g = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        c, sb = find_chessboard_corners(g, 9, 6), find_chessboard_corners_sb(g, 9, 6)
        if c is None or sb is None:
            continue
        n_both += 1
        ordered = classic_order(_smooth(g), sb, 9, 6)
        assert np.abs(ordered - c).max() < 5.0, path.name      # same ids (neighbours are >= 20 px apart)
    assert n_both >= 6


@pytest.mark.slow
@pytest.mark.parametrize("name", ["left02.jpg", "left07.jpg", "left12.jpg", "right05.jpg", "right09.jpg"])
def test_part_of_the_real_9x6_board_is_refused(name):
    """Both OpenCV detectors report success for a part of the 9x6 board (e.g. classic 8x6 in all
    but one of the sample images, SB 7x5 / 6x5 in several): rigcal refuses them (wrong ids)."""
    from rigcal.detect import detect_file

    for wrong in ("chessboard:8x6:30", "chessboard:7x5:30", "chessboard:6x5:30"):
        d = detect_file(REAL / name, wrong)
        assert d.n_points == 0, (name, wrong, d.method)
    assert detect_file(REAL / name, SPEC).n_points >= 50


def test_found_by_counts_the_methods():
    from types import SimpleNamespace

    from rigcal.pipeline.detection import ImageReport
    from rigcal.report.detection import found_by

    images = [ImageReport(Path(f"{i}.png"), "cam", str(i), 54 if i < 4 else 0, "", i < 4,
                          method="sb" if i == 2 else ("classic" if i < 4 else "")) for i in range(5)]
    assert found_by(SimpleNamespace(images=images)) == {"classic": 3, "sb": 1}
