"""Corners at the limit of the image (issue 10, point 2 and acceptance a): the junction fit of
rigcal.detect.corner_fit, against the truth of rendered images and against OpenCV's recipes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from rigcal.detect import detect_pattern, parse_pattern
from rigcal.detect.corner_fit import _model, fit_x_corners
from rigcal.detect.render import pinhole_homography, render_board_views, render_target

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_detect import corner_errors  # noqa: E402

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
LENS = {"k1": -0.28, "k2": 0.1, "p1": 0.001, "p2": -0.0008}     # the barrel of OpenCV's stereo sample camera


def test_model_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    d = np.c_[rng.integers(-6, 7, 40), rng.integers(-6, 7, 40)].astype(float)
    centre = np.array([[100.0, 50.0]])
    theta = np.array([[100.3, 49.8, 0.2, 1.9, 1.1, 0.5, 0.3, 0.01, -0.02]])
    _, J = _model(theta, centre, d, True, np.float64)
    eps = 1e-6
    for k in range(theta.shape[1]):
        tp, tm = theta.copy(), theta.copy()
        tp[0, k] += eps
        tm[0, k] -= eps
        num = (_model(tp, centre, d, False, np.float64)[0] - _model(tm, centre, d, False, np.float64)[0]) / (2 * eps)
        np.testing.assert_allclose(J[0, k], num[0], atol=1e-7, rtol=1e-6)
    # the float32 evaluation the fit uses agrees with it
    f32, J32 = _model(theta, centre, d, True)
    np.testing.assert_allclose(J32[0], J[0], atol=2e-5)
    np.testing.assert_allclose(f32[0], _model(theta, centre, d, False, np.float64)[0][0], atol=1e-6)


@pytest.mark.parametrize("tilt", [(0.0, 0.0), (0.9, 0.4)], ids=["facing", "tilted 55 deg"])
def test_fit_finds_the_rendered_junction_from_a_pixel_away(tilt):
    """Noise-free, blurred, from a start 1 px off: the fitted corner is the true one to 0.02 px facing
    the camera, and to 0.05 px on a board tilted by 55 degrees (the model's point symmetry takes the
    non-perpendicular edges; what is left is the perspective's own asymmetry within the window)."""
    import cv2

    spec = parse_pattern("chessboard:6x5:10")
    R, _ = cv2.Rodrigues(np.array([tilt[0], tilt[1], 0.3]))
    t = np.array([0.0, 0.0, 120.0]) - R @ np.array([25.0, 20.0, 0.0])
    H = pinhole_homography(K, R, t)
    img = render_target(spec, H, (640, 480), blur=1.0, dtype=np.float32, supersample=8)
    _, xyz = spec.object_points()
    p = np.c_[xyz[:, :2], np.ones(len(xyz))] @ H.T
    truth = p[:, :2] / p[:, 2:3]
    start = truth + np.array([0.7, -0.7])
    got, rel, ok = fit_x_corners(img, start, np.full(len(truth), 8))
    assert ok.all() and np.median(rel) < 0.05     # erf x erf is exact for perpendicular edges only
    assert np.abs(got - truth).max() < (0.02 if tilt == (0.0, 0.0) else 0.05)


def test_fit_refuses_a_flat_patch_and_a_window_off_the_image():
    img = np.full((100, 100), 0.5)
    got, _, ok = fit_x_corners(img, np.array([[50.0, 50.0], [2.0, 50.0]]), np.array([8, 8]))
    assert not ok.any() and np.array_equal(got, [[50.0, 50.0], [2.0, 50.0]])


@pytest.mark.slow
@pytest.mark.parametrize("blur", [0.7, 1.5])
def test_rigcal_corners_beat_every_opencv_recipe_on_rendered_truth(blur):
    """Acceptance a): RMS error against the truth <= the best OpenCV recipe's, no corner beyond 0.5 px
    (the full figures: benchmarks/bench_detect.py --accuracy, BENCHMARKS.md)."""
    views = render_board_views(parse_pattern("chessboard:9x6:25"), (640, 480), K, LENS, 3, blur, 2.0, seed=7)
    errs = corner_errors(views, "chessboard:9x6:25")
    ours, n = errs.pop("rigcal detect_pattern")
    assert len(ours) == n                                   # every corner found, none dropped
    rms = np.sqrt(np.mean(ours ** 2))
    for name, (e, _) in errs.items():
        assert len(e) == 0 or rms <= np.sqrt(np.mean(e ** 2)), (name, rms, np.sqrt(np.mean(e ** 2)))
    assert ours.max() < 0.5
    # and the detection reports the points at the truth's ids
    d = detect_pattern(views[0][0], parse_pattern("chessboard:9x6:25"))
    assert np.abs(d.image_points - views[0][1][d.point_ids]).max() < 0.5
