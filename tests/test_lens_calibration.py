"""Stage 1 with the wide lens models (issue 17): KB4 on a 180-degree fisheye recovers the truth within
its reported std, agrees with cv2.fisheye.calibrate on the same points and (slow) sits at the Cramer-Rao
bound over seeds; the splined model fitted to KB4 data reproduces the truth's projection within the
pixel noise; the splined gauge constraint leaves out exactly the frame's rotation fields."""

import numpy as np
import pytest

from rigcal.analysis.crb import cramer_rao_covariance
from rigcal.analysis.diff import _fit_rotation
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import lens_model
from rigcal.simulate.wide import fisheye_camera, simulate_wide_scene

NAMES = ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"]
SIGMA = 0.3


def cv2_fisheye(dataset):
    """cv2.fisheye.calibrate on the same points, from the equidistant guess f = min(w, h) / pi (its own
    start fails for views beyond about 75 degrees): fx fy cx cy k1..k4."""
    cv2 = pytest.importorskip("cv2")
    obj = [v.views[0].object_points.reshape(1, -1, 3).astype(np.float64) for v in dataset.stations]
    img = [v.views[0].image_points.reshape(1, -1, 2).astype(np.float64) for v in dataset.stations]
    w, h = dataset.stations[0].views[0].image_size
    f0 = min(w, h) / np.pi
    K = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1.0]])
    flags = (cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
             | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    _, K, D, _, _ = cv2.fisheye.calibrate(obj, img, (w, h), K, np.zeros((4, 1)), flags=flags, criteria=crit)
    return np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], D.ravel()]


def kb4_fit(seed: int):
    truth = fisheye_camera()
    ds, tr = simulate_wide_scene(truth, n_stations=25, seed=seed, pixel_sigma=SIGMA)
    cal = calibrate_stage1(ds, Stage1Options(model="kb4", reject=False))
    est = dict(zip(cal.cameras[0].param_names, cal.cameras[0].params))
    tru = dict(zip(truth.param_names, truth.params))
    std = cal.camera_std(0)
    return ds, tr, cal, np.array([est[n] - tru[n] for n in NAMES]), np.array([std[n] for n in NAMES])


def test_kb4_on_a_180_degree_fisheye_recovers_the_truth_and_agrees_with_cv2_fisheye():
    ds, _, cal, err, std = kb4_fit(seed=4)
    assert cal.solver.converged
    # the residual is the noise: RMS of the norm sqrt(2) sigma, less the parameters' share
    assert 0.9 * np.sqrt(2) * SIGMA < cal.rms < 1.05 * np.sqrt(2) * SIGMA
    assert np.all(np.abs(err) < 4.0 * std), dict(zip(NAMES, err / std))
    est = np.array([dict(zip(cal.cameras[0].param_names, cal.cameras[0].params))[n] for n in NAMES])
    # the same maximum-likelihood estimate: cv2 differs by far less than the estimate's own std
    assert np.all(np.abs(est - cv2_fisheye(ds)) < 0.05 * std)


@pytest.mark.slow
def test_kb4_errors_over_seeds_are_at_the_cramer_rao_bound():
    err, crb = [], []
    for seed in range(30):
        ds, tr, _, e, _ = kb4_fit(seed=300 + seed)
        gnames, C = cramer_rao_covariance(ds, tr.cameras, tr.T_cam_cam0, tr.T_cam0_object, SIGMA)
        idx = [gnames.index(f"cam0.{n}") for n in NAMES]
        err.append(e)
        crb.append(np.sqrt(np.diag(C.global_cov)[idx]))
    ratio = np.sqrt(np.mean(np.square(err), axis=0)) / np.sqrt(np.mean(np.square(crb), axis=0))
    # 30 seeds: the RMS of 30 normal errors has a relative spread of about 1 / sqrt(60) = 0.13
    assert np.all((ratio > 0.6) & (ratio < 1.4)), dict(zip(NAMES, ratio))


def test_a_splined_model_fitted_to_kb4_data_reproduces_the_truth_within_the_noise():
    truth = fisheye_camera()
    ds, _ = simulate_wide_scene(truth, n_stations=40, seed=2001, pixel_sigma=SIGMA)
    cal = calibrate_stage1(ds, Stage1Options(model="splined:12x11:200", reject=False))
    assert cal.solver.converged and cal.solver.iterations < 40
    assert cal.rms < 1.05 * np.sqrt(2) * SIGMA
    cam = cal.cameras[0]
    q = ds.observations().image_points
    p = truth.unproject(q, normalize=True)
    R, _ = _fit_rotation(cam, p, q)                  # the frames differ by a rotation (the gauge)
    e = np.linalg.norm(cam.project(p @ R.T) - q, axis=1)
    # over the observed field the fitted projection is the truth's to within the pixel noise
    assert np.sqrt(np.mean(e ** 2)) < SIGMA and np.percentile(e, 99) < 3 * SIGMA


def test_the_splined_gauge_constraint_leaves_out_the_rotation_fields_in_the_datas_metric():
    lens = lens_model("splined:10x9:200")
    rng = np.random.default_rng(3)
    sx, sy = rng.uniform(-2.0, 2.0, 3000), rng.uniform(-1.5, 1.5, 3000)
    names = list(lens.params_order)
    for points in (None, (sx, sy)):
        B = lens.constrained_basis(names, points)
        assert B.shape == (len(names), len(names) - 3)
        assert np.allclose(B.T @ B, np.eye(B.shape[1]), atol=1e-10)
    # a small rotation of the frame about y moves the stereographic points by this field; its spline
    # coefficients (the field at the knots) have no component in the constrained moves' N-metric
    N = lens._knot_normal_matrix(sx, sy)
    k = np.arange(lens.nx * lens.ny)
    kx, ky = lens.kx[k % lens.nx], lens.ky[k // lens.nx]
    tilt = np.stack([1 + (kx ** 2 - ky ** 2) / 4, kx * ky / 2], axis=1)
    NB = np.einsum("kl,lcf->kcf", N, B.reshape(len(k), 2, -1))
    assert np.abs(np.einsum("kc,kcf->f", tilt, NB)).max() < 1e-8 * np.abs(NB).max() * np.abs(tilt).max()
    # and the spline with those coefficients is the field itself (cubic B-splines reproduce quadratics)
    coeffs = dict(zip(names, tilt.ravel()))
    Dx, Dy, *_ = lens._surface(sx, sy, coeffs, False)
    ok = np.isfinite(Dx)
    assert np.allclose(Dx[ok], 1 + (sx[ok] ** 2 - sy[ok] ** 2) / 4, atol=1e-12)
    assert np.allclose(Dy[ok], sx[ok] * sy[ok] / 2, atol=1e-12)


def test_a_splined_calibration_with_outlier_rejection_keeps_its_prior_and_covariance():
    # the rejection rounds update the normal equations point by point: the lens prior stays in them
    # once (taken out with the dropped points it would leave the unreached edges singular)
    ds, _ = simulate_wide_scene(fisheye_camera(), n_stations=30, seed=11, pixel_sigma=SIGMA)
    rng = np.random.default_rng(0)
    for st in ds.stations[::5]:
        v = st.views[0]
        k = rng.choice(len(v.image_points), 3, replace=False)
        v.image_points[k] += rng.choice([-1, 1], (3, 2)) * rng.uniform(15, 40, (3, 2))
    cal = calibrate_stage1(ds, Stage1Options(model="splined:12x11:200"))
    assert cal.solver.converged and len(cal.dropped) >= 15
    std = cal.camera_std(0)
    free = [n for n in cal.cameras[0].distortion if std[n] > 0]
    assert len(free) > 100 and np.all(np.isfinite([std[n] for n in free]))
    assert cal.rms < 1.1 * np.sqrt(2) * SIGMA


def test_a_splined_layout_that_does_not_reach_the_observed_field_is_refused_with_the_figures():
    # 8 x 5 knots over 200 degrees cover |s_y| <= 0.95 in stereographic y: a 180-degree fisheye's points
    # reach far beyond; the seed's rays are checked before the spline is fitted to them
    from rigcal.errors import InputError
    ds, _ = simulate_wide_scene(fisheye_camera(), n_stations=12, seed=3, pixel_sigma=SIGMA)
    with pytest.raises(InputError) as e:
        calibrate_stage1(ds, Stage1Options(model="splined:8x5:200", reject=False))
    text = str(e.value)
    assert "beyond the knots of the splined model splined:8x5:200" in text and "add rows of knots" in text


@pytest.mark.parametrize("spec, default, per_camera", [
    ("kb4", "kb4", {}), ("splined:8x8:180", "splined:8x8:180", {}),
    ("left=kb4,right=callab", "callab", {"left": "kb4", "right": "callab"}),
    ("omni, right=kb4", "omni", {"right": "kb4"}),
])
def test_a_model_option_names_one_model_or_one_per_camera(spec, default, per_camera):
    from rigcal.calib.stage1 import parse_model_spec
    assert parse_model_spec(spec) == (default, per_camera)


@pytest.mark.parametrize("spec, words", [
    ("left=kb5", "'kb5' is not one rigcal knows"), ("left=kb4,left=omni", "camera 'left' is given twice"),
    ("=kb4", "names no camera"), ("left=", "an empty entry"), ("left=kb4,callab,omni", "two models for the cameras"),
])
def test_bad_model_options_are_refused_with_the_reason(spec, words):
    from rigcal.calib.stage1 import parse_model_spec
    from rigcal.errors import InputError
    with pytest.raises(InputError, match=words):
        parse_model_spec(spec)


def test_each_camera_of_a_rig_takes_its_own_lens_model(tmp_path):
    from rigcal.errors import InputError
    from rigcal.result import Calibration
    from rigcal.simulate import simulate_scene
    ds, _ = simulate_scene(n_stations=15, n_cameras=2, pixel_sigma=0.3, seed=4)
    options = Stage1Options(model="left=kb4", terms=("radial3", "radial5"), reject=False)
    assert options.model_for("left") == "kb4" and options.terms_for("right") == ("radial3", "radial5")
    cal = calibrate_stage1(ds, options)
    assert [c.model for c in cal.cameras] == ["kb4", "callab"] and cal.solver.converged
    assert cal.cameras[0].param_names[-4:] == ("k1", "k2", "k3", "k4") and cal.cameras[1].terms == ("radial3", "radial5")
    assert cal.rms < 1.1 * np.sqrt(2) * 0.3
    back = Calibration.load_json(cal.save_json(tmp_path / "mixed.json"))
    assert [c.model for c in back.cameras] == ["kb4", "callab"]
    with pytest.raises(InputError, match="no such camera"):
        calibrate_stage1(ds, Stage1Options(model="middle=kb4"))


def test_a_splined_rig_whose_camera_names_hold_commas_and_equals_signs_is_seeded():
    from rigcal.dataset import Dataset
    ds, _ = simulate_wide_scene(fisheye_camera(), n_stations=12, seed=2, pixel_sigma=SIGMA)
    ds = Dataset(ds.stations, ["cam=1,a"])
    cal = calibrate_stage1(ds, Stage1Options(model="splined:12x11:200", reject=False))
    assert cal.cameras[0].model.startswith("splined") and cal.solver.converged
