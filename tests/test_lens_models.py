"""The lens-model family (issue 17): every model's analytic Jacobians against central differences, its
unprojection inverting its projection (beyond 90 degrees for the wide ones), exact JSON round trips,
the formulas of the models' references, and bad input refused."""

import numpy as np
import pytest

from rigcal.camera import LENS_MODELS, CameraModel, lens_model
from rigcal.errors import InputError

RNG = np.random.default_rng(17)

#: per model: the camera (focal length, coefficients) and the largest angle off axis it is tested to
MODELS = {
    "callab": (1400.0, {"k1": -0.21, "k2": 0.09}, 30.0),
    "rational": (1400.0, {"k1": -0.31, "k2": 0.12, "k3": -0.01, "k4": 0.05, "k5": 0.02, "k6": -0.004,
                          "p1": 1.1e-3, "p2": -0.8e-3, "s1": 9e-4, "s2": -1.2e-3, "s3": 1.3e-3, "s4": 7e-4}, 35.0),
    "kb4": (400.0, {"k1": -0.02, "k2": 0.004, "k3": -0.001, "k4": 0.0002}, 95.0),
    "omni": (450.0, {"xi": 1.3, "k1": -0.08, "k2": 0.01, "p1": 6e-4, "p2": -4e-4}, 95.0),
    # the spline's coefficients are drawn in make_camera; its 8 x 8 knots over 200 degrees reach 95 along x
    # and about 72 degrees along y: tested to 70
    "splined": (300.0, {}, 70.0),
}
SPLINE_MODEL = "splined:8x8:200"
ALL_TERMS = {"rational": tuple(lens_model("rational").terms_table)}


def make_camera(model: str, skew: float = 0.7) -> CameraModel:
    f, coeffs, _ = MODELS[model]
    if model == "splined":
        lens = lens_model(SPLINE_MODEL)
        c = np.random.default_rng(8).normal(0.0, 0.01, len(lens.params_order))
        return CameraModel(1280, 960, f, f * 1.005, 641.3, 478.9, 0.0, None, dict(zip(lens.params_order, c)),
                           model=SPLINE_MODEL)
    lens = lens_model(model)
    terms = ALL_TERMS.get(model, lens.default_terms if model != "callab" else ("radial3", "radial5"))
    return CameraModel(1280, 960, f, f * 1.005, 641.3, 478.9, skew=skew, terms=terms,
                       distortion={p: coeffs.get(p, 0.0) for p in lens.params_of_terms(terms)}, model=model)


def directions(max_deg: float, n: int = 400) -> np.ndarray:
    """Points at distances 0.3..3 in directions up to ``max_deg`` off the optical axis (and one on it)."""
    theta = np.radians(RNG.uniform(0.0, max_deg, n))
    theta[0] = 0.0
    phi = RNG.uniform(-np.pi, np.pi, n)
    d = np.c_[np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
    return d * RNG.uniform(0.3, 3.0, n)[:, None]


def rel_err(fd, an):
    return np.abs(fd - an).max() / max(np.abs(an).max(), 1e-300)


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("skew", [0.0, 0.7])
def test_projection_jacobians_match_central_differences(model, skew):
    cam = make_camera(model, skew)
    p = directions(MODELS[model][2])
    uv, J_p, J_theta = cam.dx_project(p)
    assert np.isfinite(uv).all()
    for k in range(3):
        h = 1e-6
        dp = np.zeros(3)
        dp[k] = h
        fd = (cam.project(p + dp) - cam.project(p - dp)) / (2 * h)
        assert rel_err(fd, J_p[..., k]) < 1e-6, f"d uv / d p[{k}]"
    theta = cam.params
    for j, name in enumerate(cam.param_names):
        # the spline is linear in its coefficients: a large step costs no accuracy, a small one rounds
        h = 1e-3 if model == "splined" and j >= 5 else 1e-5 * max(abs(theta[j]), 1.0 if j < 5 else 1e-2)
        tp, tm = theta.copy(), theta.copy()
        tp[j] += h
        tm[j] -= h
        fd = (cam.with_params(tp).project(p) - cam.with_params(tm).project(p)) / (2 * h)
        assert rel_err(fd, J_theta[..., j]) < 1e-6, f"d uv / d {name}"


@pytest.mark.parametrize("model", list(MODELS))
def test_unproject_inverts_project_over_the_field_of_view(model):
    cam = make_camera(model)
    p = directions(MODELS[model][2])
    uv = cam.project(p)
    rays = cam.unproject(uv, normalize=True)
    np.testing.assert_allclose(rays, p / np.linalg.norm(p, axis=1, keepdims=True), atol=1e-10)
    np.testing.assert_allclose(cam.project(rays), uv, atol=1e-7)
    z1 = cam.unproject(uv)                          # z = 1 rays: NaN exactly where the direction is behind
    front = p[:, 2] > 0
    np.testing.assert_allclose(z1[front], p[front] / p[front, 2:], atol=1e-9)
    assert np.isnan(z1[~front]).all()


@pytest.mark.parametrize("model", list(MODELS))
def test_dict_round_trip_is_exact(model):
    cam = make_camera(model)
    back = CameraModel.from_dict(cam.to_dict())
    assert back == cam and back.model == model
    p = directions(MODELS[model][2])
    np.testing.assert_array_equal(back.project(p), cam.project(p))


def test_kb4_is_the_kannala_brandt_formula_and_opencv_fisheye():
    """theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8); cv2.fisheye.projectPoints gives the same
    pixels below 90 degrees (alpha = skew / fx)."""
    cv2 = pytest.importorskip("cv2")
    cam = make_camera("kb4")
    p = directions(85.0)
    X, Y, Z = p.T
    theta = np.arctan2(np.hypot(X, Y), Z)
    k = [cam.distortion[f"k{i}"] for i in range(1, 5)]
    td = theta * (1 + k[0] * theta ** 2 + k[1] * theta ** 4 + k[2] * theta ** 6 + k[3] * theta ** 8)
    rho = np.maximum(np.hypot(X, Y), 1e-300)
    xd, yd = np.where(rho > 1e-12, td * X / rho, X / Z), np.where(rho > 1e-12, td * Y / rho, Y / Z)
    expected = np.c_[cam.fx * xd + cam.skew * yd + cam.cx, cam.fy * yd + cam.cy]
    np.testing.assert_allclose(cam.project(p), expected, atol=1e-9)
    K = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0, 0, 1.0]])
    ocv, _ = cv2.fisheye.projectPoints(p[:, None, :], np.zeros(3), np.zeros(3), K, np.array(k), alpha=cam.skew / cam.fx)
    np.testing.assert_allclose(ocv[:, 0, :], expected, atol=1e-6)


def test_rational_matches_opencv_project_points():
    cv2 = pytest.importorskip("cv2")
    cam = make_camera("rational", skew=0.0)
    p = directions(30.0)
    d = cam.distortion
    D = np.array([d[k] for k in ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4")])
    ocv, _ = cv2.projectPoints(p[:, None, :], np.zeros(3), np.zeros(3), cam.K, D)
    np.testing.assert_allclose(ocv[:, 0, :], cam.project(p), atol=1e-6)


def test_omni_is_the_unified_model():
    """m = (X, Y) / (Z + xi |p|), then radial-tangential distortion (Mei & Rives 2007)."""
    cam = make_camera("omni", skew=0.0)
    p = directions(95.0)
    d = cam.distortion
    n = np.linalg.norm(p, axis=1)
    mx, my = p[:, 0] / (p[:, 2] + d["xi"] * n), p[:, 1] / (p[:, 2] + d["xi"] * n)
    r2 = mx * mx + my * my
    rad = 1 + d["k1"] * r2 + d["k2"] * r2 * r2
    xd = mx * rad + 2 * d["p1"] * mx * my + d["p2"] * (r2 + 2 * mx * mx)
    yd = my * rad + d["p1"] * (r2 + 2 * my * my) + 2 * d["p2"] * mx * my
    np.testing.assert_allclose(cam.project(p), np.c_[cam.fx * xd + cam.cx, cam.fy * yd + cam.cy], atol=1e-9)


def test_the_family_has_one_interface():
    for name, lens in list(LENS_MODELS.items()) + [("splined", lens_model("splined"))]:
        assert lens.name == name and lens.title
        assert set(lens.params_of_terms(lens.default_terms)) <= set(lens.params_order)
        cam = CameraModel(640, 480, 300.0, 300.0, 319.5, 239.5, terms=None, model=name)
        assert cam.param_names[:5] == ("fx", "fy", "cx", "cy", "skew")
        assert len(cam.params) == len(cam.param_names)


def test_bad_models_terms_and_coefficients_are_refused():
    with pytest.raises(InputError, match="not one rigcal knows"):
        CameraModel(640, 480, 300.0, 300.0, 320.0, 240.0, model="fisheye")
    with pytest.raises(InputError, match="unknown distortion term.*kb4"):
        CameraModel(640, 480, 300.0, 300.0, 320.0, 240.0, model="kb4", terms=("radial3",))
    with pytest.raises(InputError, match="p1 are not coefficients of the kb4 model"):
        CameraModel(640, 480, 300.0, 300.0, 320.0, 240.0, model="kb4", distortion={"p1": 0.1})
    d = make_camera("omni").to_dict()
    d["distortion"]["xi"] = -1.5
    from rigcal.camera import check_camera
    with pytest.raises(InputError, match="xi must be > -1"):
        check_camera(CameraModel.from_dict(d))
    d = make_camera("omni").to_dict()
    d["terms"] = ["radial3"]
    with pytest.raises(InputError, match="needs the term mirror"):
        CameraModel.from_dict(d)
    d["model"] = "pinhole"
    with pytest.raises(InputError, match="model 'pinhole' is not a camera model"):
        CameraModel.from_dict(d)
    with pytest.raises(InputError, match="inverse model is fitted for the callab model only"):
        make_camera("kb4").fit_inverse_model()
