"""Issue 16: the Monte Carlo engine, first-order propagation, spheres, the projector and their commands."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

from rigcal.cli.app import app
from rigcal.errors import DegenerateDataError, InputError
from rigcal.measure.spheres import fit_sphere, fit_sphere_bar
from rigcal.montecarlo.engine import CHUNK_TRIALS, run_chunk, run_montecarlo
from rigcal.montecarlo.pipelines import QUANTITIES
from rigcal.montecarlo.scenario import parse_scenario, read_scenario
from rigcal.montecarlo.stats import anderson_darling


# ------------------------------------------------------------------ statistics
def test_anderson_darling_matches_scipy_and_tells_normal_from_not():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, 2000)
    a, p = anderson_darling(x)
    n = x.size
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                      # scipy >= 1.17 asks for a p-value method
        a2 = stats.anderson(x).statistic                     # unmodified A^2, the same estimated mean and std
    assert a == pytest.approx(a2 * (1 + 0.75 / n + 2.25 / n ** 2), rel=1e-9)
    assert p > 0.01
    for y in (rng.uniform(0, 1, 2000), rng.exponential(1.0, 2000)):
        assert anderson_darling(y)[1] < 1e-4
    ps = [anderson_darling(rng.normal(size=200))[1] for _ in range(200)]
    assert 0.02 < np.mean(np.array(ps) < 0.05) < 0.09          # a level-5 % test rejects about 5 %


# ------------------------------------------------------------------ scenarios
@pytest.mark.parametrize("doc, words", [
    ({"pipelines": ["dlc-dlc", "bouguet-dlc"]}, "unknown pipeline 'bouguet-dlc'"),
    ({"pipelines": ["dlc-dlc", "zhang-dlc"], "perturb": {"dx": 0.05}}, "[perturb] dx: no selected pipeline has"),
    ({"pipelines": {"zhang-dlc": {"perturb": {"dx": 0.05}}}}, "zhang-dlc has no input 'dx'"),
    ({"pipelines": ["dlc-dlc"], "trials": 1}, "trials must be a whole number >= 2"),
    ({"pipelines": ["tsai-dlc"], "perturb": {"dx": 5}}, "relative error in [0, 1)"),
    ({"pipelines": ["tsai-dlc"], "scene": {"focal": 3}}, "[scene] unknown key 'focal'"),
    ({"pipelines": ["tsai-dlc"], "trails": 3}, "unknown key 'trails'"),
])
def test_bad_scenarios_are_refused_with_the_reason(doc, words):
    with pytest.raises(InputError) as e:
        parse_scenario(doc)
    assert words in str(e.value)


def test_a_global_perturbation_goes_to_the_pipelines_that_take_it():
    sc = parse_scenario({"pipelines": ["dlc-dlc", "tsai-dlc", "zhang-dlc"], "perturb": {"dx": 0.05, "Cu": 0.05}})
    assert sc.perturb == {"dlc-dlc": {}, "tsai-dlc": {"dx": 0.05, "Cu": 0.05}, "zhang-dlc": {}}
    sc = parse_scenario({"pipelines": {"zhang-dlc": {"perturb": {"k1": 0.05}}, "dlc-dlc": {}}})
    assert sc.pipelines == ["zhang-dlc", "dlc-dlc"] and sc.perturb["zhang-dlc"] == {"k1": 0.05}


def test_bad_scenario_files_are_one_line_errors(tmp_path):
    runner = CliRunner()
    for text, words in [('pipelines = ["nope"]\n', "unknown pipeline"),
                        ('pipelines = ["zhang-dlc"]\n[perturb]\nCu = 0.05\n', "no selected pipeline has this input"),
                        ("trials = [\n", "not a TOML file")]:
        (tmp_path / "s.toml").write_text(text)
        r = runner.invoke(app, ["montecarlo", str(tmp_path / "s.toml"), "--trials", "5"])
        assert r.exit_code == 2 and words in r.output and len(r.output.strip().splitlines()) == 1, r.output
    (tmp_path / "s.toml").write_text('pipelines = ["dlc-dlc"]\n')
    r = runner.invoke(app, ["montecarlo", str(tmp_path / "s.toml"), "--trials", "1"])
    assert r.exit_code == 2 and "--trials must be at least 2" in r.output


# ------------------------------------------------------------------ the engine
def test_a_trial_does_not_depend_on_its_chunk():
    sc = parse_scenario({"pipelines": ["dlc-dlc"], "perturb": {}, "pixel_sigma": 0.2, "seed": 3})
    d = sc.to_dict()
    a = run_chunk((d, "dlc-dlc", 0, 12))
    b = np.concatenate([run_chunk((d, "dlc-dlc", 0, 5)), run_chunk((d, "dlc-dlc", 5, 12))])
    assert np.array_equal(a, b) and np.all(np.isfinite(a))
    other = run_chunk((dict(d, seed=4), "dlc-dlc", 0, 12))
    assert not np.array_equal(a, other)


def test_the_command_writes_the_contracted_json_and_report(tmp_path):
    (tmp_path / "s.toml").write_text('trials = 40\nseed = 2\npipelines = ["tsai-dlc"]\n'
                                     'pixel_sigma = 0.2\n[perturb]\ndx = 0.05\n')
    r = CliRunner().invoke(app, ["montecarlo", str(tmp_path / "s.toml"), "--trials", "30", "--workers", "1",
                                 "--out", str(tmp_path / "mc.json"), "--report", str(tmp_path / "mc.html")])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "mc.json").read_text())
    assert doc["trials"] == 30 and doc["seed"] == 2 and set(doc["pipelines"]) == {"tsai-dlc"}
    assert doc["pipelines"]["tsai-dlc"]["perturb"] == {"dx": 0.05}
    q = doc["pipelines"]["tsai-dlc"]["quantities"]
    assert set(QUANTITIES) <= set(q)
    for v in q.values():
        assert {"mean", "std", "ad_statistic", "ad_p", "first_order_std"} <= set(v)
        assert v["std"] > 0 and 0 <= v["ad_p"] <= 1 and v["first_order_std"] > 0
    html = (tmp_path / "mc.html").read_text()
    assert html.count("<img") == 2 and "convergence" in html


# ------------------------------------------------------------------ a user's own calibration
@pytest.fixture(scope="module")
def rig_calibration(tmp_path_factory):
    """A 2-camera rig calibrated from a simulated scene with a few outliers (dropped by rejection)."""
    from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
    from rigcal.simulate import simulate_scene
    ds, _ = simulate_scene(n_stations=12, n_cameras=2, pixel_sigma=0.3, outlier_fraction=0.01, seed=5)
    cal = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5")))
    assert cal.dropped
    path = tmp_path_factory.mktemp("own") / "cal.json"
    cal.save_json(path)
    return path


def test_a_calibrations_own_monte_carlo_matches_its_covariance(rig_calibration, tmp_path):
    (tmp_path / "s.toml").write_text(f'trials = 200\nseed = 4\n[pipelines.calibration]\nfile = "{rig_calibration}"\n')
    res = run_montecarlo(read_scenario(tmp_path / "s.toml"), progress=False)
    doc = res.to_json()["pipelines"]["calibration"]
    q = doc["quantities"]
    assert list(q)[:2] == ["left.fx", "left.fy"] and "right.Tz" in q and "right.Rz" in q and "left.Tx" not in q
    assert doc["failed_trials"] == 0 and doc["pixel_sigma"] == pytest.approx(0.3, rel=0.1)
    n = res.trials
    for name, v in q.items():
        # the std of a std over n normal samples is std / sqrt(2 n): 5 % here; 4 sigma
        assert abs(v["std"] / v["first_order_std"] - 1) < 4 / np.sqrt(2 * n), (name, v)
        assert abs(v["mean"]) < 4 * v["first_order_std"] / np.sqrt(n), (name, v)
        assert abs(v["nominal"]) < 1e-6 * v["first_order_std"]        # no noise: the calibration itself
    # a chosen noise scales every std
    (tmp_path / "t.toml").write_text(f'trials = 20\n[pipelines.calibration]\nfile = "{rig_calibration}"\n'
                                     'pixel_sigma = 0.6\n')
    fo = run_montecarlo(read_scenario(tmp_path / "t.toml"), progress=False).first_order["calibration"]
    ratio = fo / np.array([v["first_order_std"] for v in q.values()])
    assert np.allclose(ratio, 0.6 / doc["pixel_sigma"])


def test_a_calibrations_board_warp_is_a_quantity_of_its_monte_carlo(tmp_path):
    from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
    from rigcal.camera import CameraModel
    from rigcal.montecarlo.own_calibration import build_trials
    from rigcal.simulate.wide import simulate_wide_scene
    cam = CameraModel(1280, 960, 1100.0, 1101.0, 640.5, 479.0, 0.0, ("radial3",), {"k1": -0.15})
    ds, _ = simulate_wide_scene(cam, n_stations=12, grid=(11, 8), pitch=50.0, pixel_sigma=0.2, seed=3,
                                max_angle_deg=28, warp=(1.0, 0.6))
    cal = calibrate_stage1(ds, Stage1Options(terms=("radial3",), reject=False, board_warp="paraboloid"))
    ct = build_trials(cal)
    assert ct.names[-2:] == ("board.warp1", "board.warp2")
    assert np.all(ct.trial(None) == 0)                        # no noise: the calibration itself
    rng = np.random.default_rng(1)
    e = np.array([ct.trial(rng.normal(0, ct.sigma, ct.predicted.shape)) for _ in range(60)])
    ratio = e.std(axis=0, ddof=1) / ct.first_order_std(ct.sigma)
    assert np.all(np.abs(ratio - 1) < 4 / np.sqrt(2 * len(e))), dict(zip(ct.names, ratio.round(3)))
    # the board's last column among the dropped points: the trials keep the calibration's warp extent
    X = cal.observations.object_points[:, 0]
    cal.inlier = cal.inlier & (X < X.max())
    assert np.all(build_trials(cal).trial(None) == 0)


def test_a_calibrations_trials_do_not_depend_on_their_chunk(rig_calibration):
    sc = parse_scenario({"trials": 6, "pipelines": {"calibration": {"file": str(rig_calibration)}}})
    d = sc.to_dict()
    a = run_chunk((d, "calibration", 0, 6))
    b = np.concatenate([run_chunk((d, "calibration", 0, 2)), run_chunk((d, "calibration", 2, 6))])
    assert np.array_equal(a, b) and np.all(np.isfinite(a))


def test_a_failed_calibration_trial_is_one_failed_trial_not_its_chunk(rig_calibration, monkeypatch):
    import rigcal.montecarlo.own_calibration as own
    from rigcal.calib.stage1 import CalibrationError
    real, calls = own.calibrate_stage1, []

    def sometimes(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise CalibrationError("singular normal matrix")
        return real(*a, **k)

    monkeypatch.setattr(own, "calibrate_stage1", sometimes)
    sc = parse_scenario({"trials": 4, "pipelines": {"calibration": {"file": str(rig_calibration)}}})
    out = run_chunk((sc.to_dict(), "calibration", 0, 4))
    assert np.isnan(out[1]).all() and np.isfinite(out[[0, 2, 3]]).all()


@pytest.mark.parametrize("text, words", [
    ('pipelines = ["calibration"]\n', "needs its result file"),
    ('[pipelines.calibration]\nfile = "nope.json"\n', "does not exist"),
    ('[pipelines.calibration]\nfile = "{cal}"\nperturb = {{ k1 = 0.05 }}\n', "unknown key 'perturb'"),
    ('[pipelines.calibration]\nfile = "{cal}"\npixel_sigma = -1\n', "pixel_sigma must be a number > 0"),
])
def test_bad_calibration_pipelines_are_refused(rig_calibration, tmp_path, text, words):
    (tmp_path / "s.toml").write_text(text.format(cal=rig_calibration))
    r = CliRunner().invoke(app, ["montecarlo", str(tmp_path / "s.toml"), "--trials", "3"])
    assert r.exit_code == 2 and words in r.output and len(r.output.strip().splitlines()) == 1, r.output


def test_a_file_that_is_no_calibration_is_a_one_line_error(tmp_path):
    (tmp_path / "x.json").write_text("[1, 2]\n")
    (tmp_path / "s.toml").write_text('[pipelines.calibration]\nfile = "x.json"\n')
    r = CliRunner().invoke(app, ["montecarlo", str(tmp_path / "s.toml"), "--trials", "3"])
    assert r.exit_code == 2 and "x.json" in r.output and len(r.output.strip().splitlines()) == 1, r.output


def test_the_seeds_findings_tsai_largest_zhang_smallest():
    """Acceptance b) in small: Tsai-DLC's measurement errors over 10x the others', Zhang-DLC's the smallest
    in RMS (its mean is not biased by the distortion DLT ignores)."""
    sc = parse_scenario({"pipelines": ["dlc-dlc", "tsai-dlc", "zhang-dlc"], "pixel_sigma": 0.2,
                         "perturb": {"dx": 0.05, "dy": 0.05, "Cu": 0.05, "Cv": 0.05}})
    res = run_montecarlo(sc, trials=60, workers=1, progress=False, with_first_order=False)
    meas = [QUANTITIES.index(q) for q in ("Xc", "Yc", "Xp", "Yp", "Xcp", "Ycp")]
    rms = {p: np.sqrt(np.mean(res.samples[p][:, meas] ** 2, axis=0)) for p in sc.pipelines}
    assert np.all(rms["tsai-dlc"] > 10 * rms["dlc-dlc"]) and np.all(rms["tsai-dlc"] > 10 * rms["zhang-dlc"])
    assert np.sum(rms["zhang-dlc"]) < np.sum(rms["dlc-dlc"])


@pytest.mark.slow
def test_first_order_agrees_with_monte_carlo_at_small_perturbations():
    """Acceptance c): within 10 % at 0.05 px, +-0.5 % (1000 trials: a std's sampling error is 2.2 %)."""
    sc = parse_scenario({"pipelines": ["dlc-dlc", "tsai-dlc"], "pixel_sigma": 0.05,
                         "perturb": {"dx": 0.005, "dy": 0.005, "Cu": 0.005, "Cv": 0.005}})
    res = run_montecarlo(sc, trials=1000, workers=1, progress=False)
    for p in sc.pipelines:
        ratio = res.samples[p].std(axis=0, ddof=1) / res.first_order[p]
        assert np.all(np.abs(ratio - 1) < 0.10), (p, dict(zip(QUANTITIES, ratio.round(3))))


@pytest.mark.slow
def test_two_workers_give_the_in_process_result():
    """Acceptance a), identity: the same seed, 1 worker and a local cluster of 2."""
    sc = parse_scenario({"pipelines": ["dlc-dlc", "zhang-dlc"], "pixel_sigma": 0.2, "seed": 11})
    one = run_montecarlo(sc, trials=4 * CHUNK_TRIALS, workers=1, progress=False, with_first_order=False)
    two = run_montecarlo(sc, trials=4 * CHUNK_TRIALS, workers=2, progress=False, with_first_order=False)
    assert two.batch.mode == "local-cluster"
    for p in sc.pipelines:
        assert np.array_equal(one.samples[p], two.samples[p], equal_nan=True)


# ------------------------------------------------------------------ spheres
def _sphere_points(rng, c, r, n, noise):
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.asarray(c) + r * u + rng.normal(0, noise, (n, 3))


def test_a_25_mm_sphere_to_a_micrometre():
    """Acceptance d): 1000 points with 5 um noise: the diameter within 1 um, the form error reported; a
    sphere bar's length within 1 um."""
    rng = np.random.default_rng(1)
    errors = []
    for _ in range(20):
        f = fit_sphere(_sphere_points(rng, [10.0, -5.0, 700.0], 12.5, 1000, 0.005))
        errors.append(f.diameter - 25.0)
        assert abs(f.diameter - 25.0) < 1e-3
        assert 0.02 < f.form_error < 0.05 and abs(f.rms - 0.005) < 0.001
        assert abs(f.diameter - 25.0) < 4 * f.diameter_std
    bar = fit_sphere_bar(_sphere_points(rng, [0, 0, 700], 12.5, 1000, 0.005),
                         _sphere_points(rng, [199.9943, 0, 700], 12.5, 1000, 0.005))
    assert abs(bar.length - 199.9943) < 1e-3 and bar.length_std < 5e-4


def test_degenerate_sphere_data_are_refused():
    rng = np.random.default_rng(2)
    flat = np.column_stack([rng.normal(size=(50, 2)), np.zeros(50)])
    with pytest.raises(DegenerateDataError, match="coplanar"):
        fit_sphere(flat)
    with pytest.raises(DegenerateDataError, match="at least 5 points"):
        fit_sphere(flat[:4] + [0, 0, 1])


def test_the_spheres_command(tmp_path):
    rng = np.random.default_rng(3)
    P = np.concatenate([_sphere_points(rng, [0, 0, 700], 12.5, 800, 0.005),
                        _sphere_points(rng, [200, 0, 700], 12.5, 800, 0.005)])
    (tmp_path / "p.csv").write_text("X,Y,Z\n" + "\n".join(f"{x!r},{y!r},{z!r}" for x, y, z in P.tolist()) + "\n")
    r = CliRunner().invoke(app, ["measure", "spheres", str(tmp_path / "p.csv"), "--bar"])
    assert r.exit_code == 0 and "sphere-bar length" in r.output, r.output
    length = float(r.output.split("centres):")[1].split()[0])
    assert abs(length - 200.0) < 2e-3
    (tmp_path / "bad.csv").write_text("X,Y,Z\n1,2,x\n")
    r = CliRunner().invoke(app, ["measure", "spheres", str(tmp_path / "bad.csv")])
    assert r.exit_code == 2 and "bad.csv:2: Z" in r.output


# ------------------------------------------------------------------ the projector
def test_a_simulated_scanner_is_calibrated_and_measures_its_sphere_bar(tmp_path):
    runner = CliRunner()
    out = tmp_path / "scan"
    r = runner.invoke(app, ["simulate", str(out), "--projector", "--stations", "8"])
    assert r.exit_code == 0, r.output
    assert (out / "scenario.toml").exists() and parse_scenario(
        __import__("tomllib").loads((out / "scenario.toml").read_text())).pipelines == ["dlc-dlc", "tsai-dlc",
                                                                                        "zhang-dlc"]
    assert runner.invoke(app, ["calibrate", str(out / "camera"), "--out", str(out / "cam.json")]).exit_code == 0
    truth = json.loads((out / "projector_truth.json").read_text())
    for method in ("ml", "dlt"):
        r = runner.invoke(app, ["projector", "calibrate", str(out / "cam.json"), str(out / "correspondences.csv"),
                                "--method", method, "--out", str(out / f"{method}.json")])
        assert r.exit_code == 0, r.output
    from rigcal.result import Calibration
    rig = Calibration.load_json(out / "ml.json")
    assert rig.camera_names[1] == "projector"
    std = rig.camera_std(1)
    assert abs(rig.cameras[1].fx - truth["projector"]["fx"]) < 5 * std["fx"]
    T = np.array(truth["T_proj_cam0"])
    assert np.linalg.norm(np.asarray(rig.T_cam_cam0[1])[:3, 3] - T[:3, 3]) < 1.0
    dlt = json.loads((out / "dlt.json").read_text())
    assert abs(dlt["projector"]["fx"] - truth["projector"]["fx"]) < 10.0
    r = runner.invoke(app, ["triangulate", str(out / "ml.json"), str(out / "sphere_bar.csv"), "--out",
                            str(out / "bar.csv")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["measure", "spheres", str(out / "bar.csv"), "--bar"])
    assert r.exit_code == 0, r.output
    length = float(r.output.split("centres):")[1].split()[0])
    assert abs(length - truth["sphere_bar"]["length"]) < 0.1
    (out / "bad.csv").write_text("pose,cam_u,cam_v,proj_u,proj_v\nnowhere,1,2,3,4\nnowhere,1,2,3,4\n")
    r = runner.invoke(app, ["projector", "calibrate", str(out / "cam.json"), str(out / "bad.csv"), "--out",
                            str(out / "x.json")])
    assert r.exit_code == 2 and "pose 'nowhere' is not a station" in r.output
    (out / "bad.csv").write_text("pose,cam_u,cam_v,proj_u\nshot0,1,2,3\n")
    r = runner.invoke(app, ["projector", "calibrate", str(out / "cam.json"), str(out / "bad.csv"), "--out",
                            str(out / "x.json")])
    assert r.exit_code == 2 and "header must name the columns" in r.output


def test_workers_and_a_scheduler_are_refused_together(tmp_path):
    (tmp_path / "s.toml").write_text('pipelines = ["dlc-dlc"]\n')
    r = CliRunner().invoke(app, ["montecarlo", str(tmp_path / "s.toml"), "--trials", "3", "--workers", "2",
                                 "--scheduler", "tcp://127.0.0.1:1"])
    assert r.exit_code == 2 and "--workers and --scheduler exclude each other" in r.output


def test_a_calibrations_own_options_are_rebuilt_as_they_were(rig_calibration):
    from rigcal.montecarlo.own_calibration import options_of
    from rigcal.result import Calibration
    cal = Calibration.load_json(rig_calibration)
    assert options_of(cal).terms == ("radial3", "radial5") and options_of(cal).reject is False
    assert options_of(cal).camera_terms == {"left": ("radial3", "radial5"), "right": ("radial3", "radial5")}
    # a result written before settings held camera_terms: the terms of the default model's cameras
    cal.settings.pop("camera_terms")
    cal.settings.update(terms=[], model="left=callab", camera_models={"right": "kb4"})
    o = options_of(cal)                                      # a pinhole stays a pinhole
    assert o.terms == () and o.model_for("left") == "callab" and o.model_for("right") == "kb4"
