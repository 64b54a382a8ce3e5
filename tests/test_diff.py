"""Model differencing and cross-validation (rigcal.analysis.diff), `rigcal diff` and `rigcal crossvalidate`."""

import dataclasses

import numpy as np
import pytest

from rigcal.analysis.crossvalidate import crossvalidate, split_dataset
from rigcal.analysis.diff import diff_models, model_difference
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.geometry import rotation_angle
from rigcal.report.figures import plot_difference
from rigcal.result import ModelSet
from rigcal.simulate import simulate_scene, write_scene

FAST = Stage1Options(terms=("radial3", "radial5"), reject=False)


def camera(**kw) -> CameraModel:
    cam = CameraModel(width=1280, height=960, fx=1400.0, fy=1406.0, cx=645.0, cy=482.0,
                      terms=("radial3", "radial5", "decentering2"), name="cam")
    cam.distortion = {"k1": -0.2, "k2": 0.1, "p1": 1e-3, "p2": -7e-4}
    return dataclasses.replace(cam, **kw) if kw else cam


# --------------------------------------------------------------------------------------------
# the construction
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("distance", [None, 400.0])
@pytest.mark.parametrize("fit", [True, False])
def test_a_model_against_itself_differs_by_nothing(distance, fit):
    a = camera()
    d = model_difference(a, a, distance, grid=(12, 9), fit_rotation=fit)
    assert d.q.shape == (9, 12, 2) and d.vectors.shape == (9, 12, 2) and d.norms.shape == (9, 12)
    assert d.rms < 1e-9 and d.max < 1e-9 and np.all(d.nine_norms < 1e-9)
    np.testing.assert_allclose(d.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(d.u[[0, -1]], [0, 1279])
    np.testing.assert_allclose(d.v[[0, -1]], [0, 959])


def test_a_principal_point_shift_is_mostly_a_rotation():
    """Shifting cx by 0.5 px moves every pixel by ~0.5 px in the same camera frame; a rotation of the
    frame about y by ~0.5 / fx absorbs nearly all of it (what is left grows towards the edges)."""
    a = camera()
    b = dataclasses.replace(a, cx=a.cx + 0.5)
    raw = model_difference(a, b, fit_rotation=False)
    np.testing.assert_allclose(raw.vectors[..., 0], 0.5, atol=1e-9)
    np.testing.assert_allclose(raw.vectors[..., 1], 0.0, atol=1e-9)
    fit = model_difference(a, b)
    assert fit.rms < 0.1 * raw.rms and fit.nine_norms[4] < 0.05
    angle = float(rotation_angle(fit.R))
    assert angle == pytest.approx(0.5 / a.fx, rel=0.3)
    assert abs(fit.R[0, 2]) > 0.9 * angle                              # about the y axis
    # rotation-only differences depend on directions only: the distance does not matter
    near = model_difference(a, b, 300.0)
    np.testing.assert_allclose(near.vectors, fit.vectors, atol=1e-9)


def test_predicted_covariance_is_the_linearisation_of_the_difference():
    """sigma_predicted comes from a linear map of dtheta_A, dtheta_B (the rotation fit included): with a
    rank-one covariance eps^2 e_i e_i^T, trace(C) must equal |diff|^2 of the model moved by eps e_i."""
    a = camera()
    P = len(a.params)
    for fit in (True, False):
        for side in ("a", "b"):
            for i in range(P):
                eps = 1e-4 * max(1.0, abs(a.params[i])) if i < 5 else 1e-5
                moved = a.with_params(a.params + eps * np.eye(P)[i])
                cov = np.zeros((P, P))
                cov[i, i] = eps ** 2
                zero = np.zeros((P, P))
                A, B = (moved, a) if side == "a" else (a, moved)
                d = model_difference(A, B, None, fit_rotation=fit, cov_a=cov if side == "a" else zero,
                                     cov_b=cov if side == "b" else zero)
                tr = np.trace(d.cov_predicted, axis1=1, axis2=2)
                np.testing.assert_allclose(tr, d.nine_norms ** 2, rtol=0.02, atol=1e-10 * eps ** 2,
                                           err_msg=f"{side} {a.param_names[i]} fit={fit}")
                if not fit:
                    np.testing.assert_allclose(d.sigma_predicted, d.sigma_combined, rtol=1e-9)


def test_models_of_different_sizes_are_refused():
    with pytest.raises(ValueError, match="image sizes"):
        model_difference(camera(), camera(width=640))


# --------------------------------------------------------------------------------------------
# acceptance c): independent calibrations of one camera agree within their uncertainty
# --------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_independent_calibrations_differ_within_their_predicted_uncertainty():
    """40 pairs of calibrations of the same true camera from independent station sets (20 stations,
    0.3 px).  Statistics, per point: to first order the difference vector is Gaussian with covariance
    C (sigma_predicted = sqrt(trace C / 2)); without the rotation fit C is the sum of the two models'
    camera-frame covariances (sigma_predicted == sigma_combined).  |d| <= 2 sigma then holds with
    probability 1 - exp(-2) = 86.5 % for isotropic C (Rayleigh) down to P(chi2_1 <= 2) = 84.3 % for
    a degenerate C, so "every point within 2 sigma" must fail for some pairs and "90 % within" would
    be a biased test.  The nine points of a pair are strongly correlated (one draw of the intrinsics
    errors moves all of them; the fraction per pair has a std of about 0.3), so over 40 pairs the
    overall fraction has a standard error of about 0.05: it must lie in [0.70, 0.97], and the mean
    Mahalanobis distance d^T C^-1 d (chi2 with 2 dof, mean 2, per-pair std about 1.9, so about 0.3
    over 40 pairs) in [1.1, 3.0].

    The issue's criterion, the difference with the fitted rotation (the default of `rigcal diff`)
    against 2 x sqrt(sigma_A^2 + sigma_B^2) of the camera-frame std: that sigma also counts the part
    of the error the rotation removes (mostly the principal point), so it is conservative (here 3x
    the difference's own sigma): essentially no point exceeds it (none of 1800 in a 200-pair trial,
    largest ratio 1.9), and we require 95 %."""
    _, truth = simulate_scene(n_stations=2, seed=1)
    cam = truth.cameras[0]
    rows = {True: [], False: []}
    for k in range(40):
        cals = [calibrate_stage1(simulate_scene(n_stations=20, cameras=[cam], seed=1000 + 2 * k + j)[0], FAST)
                for j in (0, 1)]
        for fit in (True, False):
            d = model_difference(cals[0].cameras[0], cals[1].cameras[0], 500.0, fit_rotation=fit,
                                 cov_a=cals[0].camera_covariance(0), cov_b=cals[1].camera_covariance(0))
            m2 = np.einsum("ki,kij,kj->k", d.nine_vectors, np.linalg.inv(d.cov_predicted), d.nine_vectors)
            rows[fit].append((d.nine_norms / d.sigma_predicted, d.nine_norms / d.sigma_combined, m2))
    for fit in (True, False):
        r_pred, r_comb, m2 = (np.array([r[i] for r in rows[fit]]) for i in range(3))
        within_pred, within_comb, mean_m2 = np.mean(r_pred <= 2), np.mean(r_comb <= 2), float(m2.mean())
        print(f"\nfit_rotation={fit}: within 2 sigma_diff {within_pred:.3f}, within 2 sigma_comb {within_comb:.3f}, "
              f"mean Mahalanobis {mean_m2:.2f} (expected 2), largest |d|/sigma_comb {r_comb.max():.2f}")
        assert 0.70 <= within_pred <= 0.97
        assert 1.1 <= mean_m2 <= 3.0
        if fit:
            assert within_comb >= 0.95
        else:
            np.testing.assert_allclose(r_pred, r_comb, rtol=1e-9)


def test_crossvalidate_calibrates_two_halves_and_diffs_them():
    ds, truth = simulate_scene(n_stations=16, n_cameras=2, seed=8)
    even, odd = split_dataset(ds)
    assert [s.name for s in even.stations] == [s.name for s in ds.stations[0::2]]
    assert [s.name for s in odd.stations] == [s.name for s in ds.stations[1::2]]
    cal_a, cal_b, d = crossvalidate(ds, FAST)
    assert len(cal_a.station_names) == 8 and len(cal_b.station_names) == 8
    assert d.names == ("even", "odd") and d.sigma_predicted is not None
    assert np.all(d.nine_norms < 4 * d.sigma_predicted)
    d1 = diff_models(ModelSet.from_calibration(cal_a), ModelSet.from_calibration(cal_b), "right")
    assert d1.names == ("right", "right") and d1.rms < 2.0


def test_plot_writes_a_png(tmp_path):
    a = camera()
    d = model_difference(a, dataclasses.replace(a, distortion=dict(a.distortion, k2=0.101)))
    out = plot_difference(d, tmp_path / "map.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(FileExistsError):
        plot_difference(d, out)


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def two_results(tmp_path_factory):
    """Two calibrations of the same stereo rig from independent station sets, and the first's .pts folder."""
    root = tmp_path_factory.mktemp("diff")
    ds0, truth = simulate_scene(n_stations=12, n_cameras=2, seed=5)
    ds1, _ = simulate_scene(n_stations=12, cameras=truth.cameras, seed=6)
    paths = []
    for k, ds in enumerate((ds0, ds1)):
        p = root / f"cal{k}.json"
        calibrate_stage1(ds, FAST).save_json(p)
        paths.append(p)
    write_scene(root / "pts", ds0, truth)
    return paths[0], paths[1], root / "pts"


def test_cli_diff_prints_the_summary_and_writes_the_plot(cli, two_results, tmp_path):
    a, b, _ = two_results
    r = cli("diff", a, b, "--camera", "right", "--plot", tmp_path / "d.png")
    assert r.exit_code == 0, r.output
    for word in ("RMS difference", "fitted rotation", "σ comb =", "σ diff =", "rotation fit included", "wrote"):
        assert word in r.output
    assert (tmp_path / "d.png").read_bytes()[:4] == b"\x89PNG"
    r = cli("diff", a, b, "--plot", tmp_path / "d.png")
    assert r.exit_code == 2 and "exists" in r.output
    r = cli("diff", a, b, "--camera", "left", "--camera-b", "1", "--no-fit-rotation", "--distance", "800")
    assert r.exit_code == 0 and "no rotation fitted" in r.output and "distance 800" in r.output


def test_cli_diff_errors(cli, two_results, tmp_path):
    a, b, _ = two_results
    r = cli("diff", a, b, "--camera", "centre")
    assert r.exit_code == 2 and "no camera 'centre'" in r.output
    r = cli("diff", a, b, "--camera-b", "7")
    assert r.exit_code == 2 and "--camera-b" in r.output
    r = cli("diff", a, tmp_path / "nothing.json")
    assert r.exit_code == 2 and "no such file" in r.output
    r = cli("diff", a, b, "--grid", "twenty")
    assert r.exit_code == 2 and "--grid" in r.output


def test_cli_diff_without_covariances_prints_no_sigma(cli, two_results, monkeypatch):
    a, b, _ = two_results
    import rigcal.cli.analysis as analysis
    from rigcal.result import Calibration

    def bare(path):
        cal = Calibration.load_json(path)
        return ModelSet(list(cal.cameras), list(cal.camera_names), list(cal.T_cam_cam0), source=str(path))
    monkeypatch.setattr(analysis, "load_model_set", bare)
    r = cli("diff", a, b)
    assert r.exit_code == 0, r.output
    assert "no predicted sigma" in r.output and "σ comb" not in r.output


def test_cli_crossvalidate(cli, two_results):
    _, _, pts = two_results
    r = cli("crossvalidate", pts, "--no-reject", "--distance", "600")
    assert r.exit_code == 0, r.output
    assert "even half 6" in r.output and "odd half 6" in r.output
    assert "camera left" in r.output and "camera right" in r.output and r.output.count("RMS difference") == 2
    r = cli("crossvalidate", pts, "--distortion", "radial9")
    assert r.exit_code == 2 and "radial9" in r.output


def test_diff_and_report_take_the_image_size_a_model_file_lacks(tmp_path):
    # OpenCV's stereo_calib sample writes no image size: the commands that read models take --image-size
    from typer.testing import CliRunner

    from rigcal.cli.app import app
    text = ("%YAML:1.0\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            "   data: [ {f}, 0., 320., 0., 500., 240., 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n"
            "   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.1, 0.01, 0., 0., 0. ]\n")
    (tmp_path / "a.yml").write_text(text.format(f="500."))
    (tmp_path / "b.yml").write_text(text.format(f="501."))
    runner = CliRunner()
    r = runner.invoke(app, ["diff", str(tmp_path / "a.yml"), str(tmp_path / "b.yml")])
    assert r.exit_code == 2 and "--image-size WxH" in r.output, r.output
    r = runner.invoke(app, ["diff", str(tmp_path / "a.yml"), str(tmp_path / "b.yml"), "--image-size", "640x480"])
    assert r.exit_code == 0 and "RMS difference" in r.output, r.output
    r = runner.invoke(app, ["report", str(tmp_path / "a.yml"), "--image-size", "640x480", "--out",
                            str(tmp_path / "a.html")])
    assert r.exit_code == 0 and (tmp_path / "a.html").exists(), r.output
