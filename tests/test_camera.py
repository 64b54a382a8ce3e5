"""Camera model: every distortion term, analytic Jacobians against central differences, inverses."""

import re

import numpy as np
import pytest

from rigcal.camera import (
    DISTORTION_TERMS,
    CameraModel,
    check_terms,
    distort,
    dx_distort,
    grid_shape,
    params_of_terms,
    pixel_grid,
    undistort,
)
from rigcal.errors import InputError

ALL_TERMS = tuple(DISTORTION_TERMS)
TRUE_COEFFS = {"k1": -0.21, "k2": 0.09, "k3": -0.02, "p1": 1.1e-3, "p2": -0.8e-3, "p3": 0.12,
               "s1": 0.9e-3, "s2": -1.2e-3, "s3": 1.3e-3, "s4": 0.7e-3}
RNG = np.random.default_rng(3)

TERM_SETS = [(t,) if t != "decentering4" else ("decentering2", "decentering4") for t in ALL_TERMS] + [ALL_TERMS]


def camera(terms, skew=0.7):
    return CameraModel(1280, 960, 1400.0, 1407.0, 641.3, 478.9, skew=skew, terms=terms,
                       distortion={p: TRUE_COEFFS[p] for p in params_of_terms(terms)})


def points(n=300):
    xy = RNG.uniform(-0.45, 0.45, (n, 2))
    z = RNG.uniform(300, 1500, n)
    return np.c_[xy * z[:, None], z]


def rel_err(fd, an):
    return np.abs(fd - an).max() / max(np.abs(an).max(), 1e-300)


@pytest.mark.parametrize("terms", TERM_SETS, ids=["+".join(t) for t in TERM_SETS])
def test_projection_jacobians_match_central_differences(terms):
    cam = camera(terms)
    p = points()
    uv, J_p, J_theta = cam.dx_project(p)
    for k in range(3):
        h = 1e-4 * np.abs(p[:, k]).mean()
        dp = np.zeros(3)
        dp[k] = h
        fd = (cam.project(p + dp) - cam.project(p - dp)) / (2 * h)
        assert rel_err(fd, J_p[..., k]) < 1e-6, f"d uv / d p[{k}]"
    theta = cam.params
    for j, name in enumerate(cam.param_names):
        h = 1e-4 * max(abs(theta[j]), 1e-3)
        tp, tm = theta.copy(), theta.copy()
        tp[j] += h
        tm[j] -= h
        fd = (cam.with_params(tp).project(p) - cam.with_params(tm).project(p)) / (2 * h)
        assert rel_err(fd, J_theta[..., j]) < 1e-6, f"d uv / d {name}"


def test_distortion_jacobian_wrt_normalised_point():
    xy = RNG.uniform(-0.5, 0.5, (200, 2))
    _, J_xy, J_c = dx_distort(xy, TRUE_COEFFS)
    h = 1e-6
    for k in range(2):
        d = np.zeros(2)
        d[k] = h
        fd = (distort(xy + d, TRUE_COEFFS) - distort(xy - d, TRUE_COEFFS)) / (2 * h)
        assert rel_err(fd, J_xy[..., k]) < 1e-6
    assert J_c.shape == (200, 2, 10)


def test_model_matches_the_documented_formula_term_by_term():
    x, y = 0.3, -0.2
    r2 = x * x + y * y
    c = TRUE_COEFFS
    radial = c["k1"] * r2 + c["k2"] * r2 ** 2 + c["k3"] * r2 ** 3
    dec = np.array([2 * c["p1"] * x * y + c["p2"] * (r2 + 2 * x * x), c["p1"] * (r2 + 2 * y * y) + 2 * c["p2"] * x * y])
    prism = np.array([c["s1"] * r2 + c["s2"] * r2 ** 2, c["s3"] * r2 + c["s4"] * r2 ** 2])
    expected = np.array([x, y]) * (1 + radial) + dec * (1 + c["p3"] * r2) + prism
    np.testing.assert_allclose(distort([x, y], c), expected, rtol=1e-14)


def test_pixel_convention_and_skew():
    cam = CameraModel(640, 480, 500.0, 510.0, 319.5, 239.5, skew=2.0, terms=())
    np.testing.assert_allclose(cam.project([0, 0, 1.0]), [319.5, 239.5])
    # u = fx x + skew y + cx, v = fy y + cy
    np.testing.assert_allclose(cam.project([0.1, 0.2, 1.0]), [500 * 0.1 + 2 * 0.2 + 319.5, 510 * 0.2 + 239.5])
    assert np.all(np.isnan(cam.project([0, 0, -1.0])))


@pytest.mark.parametrize("terms", TERM_SETS, ids=["+".join(t) for t in TERM_SETS])
def test_unproject_inverts_project(terms):
    cam = camera(terms)
    p = points()
    uv = cam.project(p)
    rays = cam.unproject(uv)
    np.testing.assert_allclose(rays[:, :2], p[:, :2] / p[:, 2:], atol=1e-11)
    np.testing.assert_allclose(cam.project(rays), uv, atol=1e-7)


def test_undistort_points_and_image_agree():
    cam = camera(("radial3", "radial5"), skew=0.0)
    img = np.zeros((960, 1280), np.uint8)
    uv = np.array([[200.0, 150.0], [1000.0, 800.0]])
    for u, v in uv:
        img[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3] = 255
    und = cam.undistort_image(img)
    target = cam.undistort_points(uv)
    for (u, v) in target:
        win = und[int(round(v)) - 6:int(round(v)) + 7, int(round(u)) - 6:int(round(u)) + 7].astype(float)
        yy, xx = np.mgrid[-6:7, -6:7]
        cu = (win * xx).sum() / win.sum() + round(u)
        cv = (win * yy).sum() / win.sum() + round(v)
        assert abs(cu - u) < 1.0 and abs(cv - v) < 1.0


def test_bad_terms_and_coefficients_are_refused():
    with pytest.raises(ValueError, match="unknown distortion term"):
        check_terms(["radial9"])
    with pytest.raises(ValueError, match="decentering2"):
        check_terms(["decentering4"])
    with pytest.raises(ValueError, match="not enabled"):
        CameraModel(640, 480, 500, 500, 320, 240, terms=("radial3",), distortion={"k2": 0.1})


def test_dict_round_trip_is_exact():
    cam = camera(ALL_TERMS)
    back = CameraModel.from_dict(cam.to_dict())
    assert back == cam
    np.testing.assert_array_equal(back.params, cam.params)


def test_undistort_refuses_solutions_beyond_the_fold():
    """Strong barrel distortion with k2 > 0: r_d(r) = r - 0.5 r^3 + 0.1 r^5 peaks at r = 1 (r_d = 0.6).

    A distorted radius above 0.6 is only reached again on the far branch (r > sqrt 2), a spurious
    solution: undistort must say so (NaN, not converged) instead of returning it.
    """
    from rigcal.camera import radial_fold_radius, undistort

    coeffs = {"k1": -0.5, "k2": 0.1}
    assert abs(radial_fold_radius(coeffs) - 1.0) < 1e-12
    assert radial_fold_radius({"k1": 0.1}) == float("inf")
    xy, ok = undistort(np.array([[0.3, 0.0], [0.7, 0.0], [0.0, 0.65]]), coeffs)
    assert ok.tolist() == [True, False, False] and np.isnan(xy[1:]).all()
    r = xy[0, 0]
    assert abs(r - 0.5 * r ** 3 + 0.1 * r ** 5 - 0.3) < 1e-12


# --------------------------------------------------------------------------------------------
# shape checks at the boundary
# --------------------------------------------------------------------------------------------

CAM = camera(ALL_TERMS)
CAMERA_REFUSALS = [
    (CAM.project, (np.zeros((5, 2)),), "project: points must have shape (..., 3), got (5, 2)"),
    (CAM.project, (np.zeros(4),), "project: points must have shape (..., 3), got (4,)"),
    (CAM.dx_project, (np.zeros((5, 2)),), "dx_project: points must have shape (..., 3), got (5, 2)"),
    (CAM.unproject, (np.zeros((5, 3)),), "unproject: pixels must have shape (..., 2), got (5, 3)"),
    (CAM.normalised_from_pixels, (np.zeros(3),), "normalised_from_pixels: pixels must have shape (..., 2), got (3,)"),
    (CAM.undistort_points, (np.zeros((2, 3)),), "undistort_points: pixels must have shape (..., 2), got (2, 3)"),
    (CAM.undistort_image, (np.zeros(10, np.uint8),),
     "undistort_image: image must have shape (h, w) or (h, w, channels), got (10,)"),
    (distort, (np.zeros((4, 3)), TRUE_COEFFS), "distort: xy must have shape (..., 2), got (4, 3)"),
    (dx_distort, (np.zeros(3), TRUE_COEFFS), "dx_distort: xy must have shape (..., 2), got (3,)"),
    (undistort, (np.zeros((4, 1)), TRUE_COEFFS), "undistort: xy_d must have shape (..., 2), got (4, 1)"),
    (CAM.project, ([["a", "b", "c"]],), "project: points must be an array of numbers with shape (..., 3)"),
    (pixel_grid, ((640, 480), (1, 5)), "the grid needs at least 2 x 2 points, got 1x5"),
    (pixel_grid, ((640, 480), (4, 3), "corners"), "extent must be one of centres, edges, got 'corners'"),
]


@pytest.mark.parametrize("func, args, message", CAMERA_REFUSALS,
                         ids=[f"{getattr(f, '__name__', f)}-{i}" for i, (f, _, _) in enumerate(CAMERA_REFUSALS)])
def test_camera_functions_refuse_wrong_shapes_and_say_what_they_got(func, args, message):
    with pytest.raises(InputError, match=re.escape(message)) as info:
        func(*args)
    assert isinstance(info.value, ValueError)


def test_projection_keeps_batch_shapes():
    p = points(24).reshape(2, 3, 4, 3)
    uv, J_p, J_theta = CAM.dx_project(p)
    assert uv.shape == (2, 3, 4, 2) and J_p.shape == (2, 3, 4, 2, 3) and J_theta.shape == (2, 3, 4, 2, 15)
    np.testing.assert_allclose(CAM.project(p[0, 1, 2]), uv[0, 1, 2], rtol=0, atol=1e-12)
    assert CAM.unproject(uv).shape == (2, 3, 4, 3)


# --------------------------------------------------------------------------------------------
# the one image-grid helper
# --------------------------------------------------------------------------------------------

def test_pixel_grid_spans_pixel_centres_or_edges_row_by_row():
    u, v, uv = pixel_grid((1280, 960), (16, 12))
    np.testing.assert_array_equal(u, np.linspace(0.0, 1279.0, 16))
    np.testing.assert_array_equal(v, np.linspace(0.0, 959.0, 12))
    assert uv.shape == (12, 16, 2)
    np.testing.assert_array_equal(uv[..., 0], np.broadcast_to(u, (12, 16)))
    np.testing.assert_array_equal(uv[..., 1], np.broadcast_to(v[:, None], (12, 16)))
    assert uv[0, 0].tolist() == [0.0, 0.0] and uv[-1, -1].tolist() == [1279.0, 959.0]
    # the flattened grid runs along u first (the order of the old refit / uncertainty grids)
    assert uv.reshape(-1, 2)[1].tolist() == [u[1], 0.0]
    ue, ve, _ = pixel_grid((1280, 960), (25, 19), extent="edges")
    np.testing.assert_array_equal(ue, np.linspace(-0.5, 1279.5, 25))
    np.testing.assert_array_equal(ve, np.linspace(-0.5, 959.5, 19))


def test_grid_shape_puts_n_long_along_the_longer_side():
    assert grid_shape((1280, 960), 65) == (65, 49)
    assert grid_shape((960, 1280), 65) == (49, 65)
    assert grid_shape((1000, 10), 65) == (65, 2)        # never fewer than 2
    assert grid_shape((500, 500), 9) == (9, 9)
