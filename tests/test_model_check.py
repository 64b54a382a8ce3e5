"""The model check and the automatic choice of terms (issue 25): the score test against a refit, the
residual-structure and cross-validation tests, auto on lenses with known terms, no false alarm, the result
JSON, the console, compare-models, the start for strong lenses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rigcal.analysis.model_check import check_model
from rigcal.calib.halves import solve_halves
from rigcal.calib.init import InitialGuess, InitialisationError, initialise
from rigcal.calib.score_test import score_omitted_terms
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import InputError
from rigcal.geometry import matrix_from_rotvec
from rigcal.result import Calibration
from rigcal.simulate import simulate_scene, write_scene
from rigcal.simulate.scene import visible_mask
from rigcal.solve.chi2 import chi2_sf

RADIAL = {"k1": -0.25, "k2": 0.08}
DECENTERING = {**RADIAL, "p1": 0.0015, "p2": -0.001}


def lens_scene(distortion, terms, seed, n_stations=20, sigma=0.3):
    rng = np.random.default_rng(seed)
    cam = CameraModel(1280, 960, 1000 + rng.normal(0, 20), 1000.5, 640 + rng.normal(0, 10), 480 + rng.normal(0, 10),
                      terms=terms, distortion=distortion)
    ds, truth = simulate_scene(n_stations=n_stations, cameras=[cam], pixel_sigma=sigma, seed=seed)
    lens_scene.truth = truth
    return ds, cam


def test_chi2_survival_function_matches_scipy():
    from scipy.stats import chi2
    for k in (1, 2, 3, 7, 40, 201):
        for x in (0.01, 1.0, 5.0, 30.0, 300.0, 2000.0):
            assert chi2_sf(x, k) == pytest.approx(chi2.sf(x, k), rel=1e-9, abs=1e-300)
    with pytest.raises(ValueError):
        chi2_sf(1.0, 0)


def test_the_score_test_predicts_what_a_refit_with_the_term_gains_and_moves():
    ds, _ = lens_scene(DECENTERING, ("radial3", "radial5", "decentering2"), 3)
    opts = dict(reject=False)
    cal = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5"), **opts))
    with_term = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5", "decentering2"), **opts))
    s = next(x for x in score_omitted_terms(cal) if x.term == "decentering2")
    lr = 2 * (cal.solver.final_cost - with_term.solver.final_cost) / cal.covariance.sigma2
    assert s.dof == 2 and s.p < 1e-9
    assert s.chi2 == pytest.approx(lr, rel=0.15)            # the score and likelihood-ratio statistics agree
    for k in ("cx", "cy", "fx"):                            # one Gauss-Newton step: the refit's shift
        moved = getattr(with_term.cameras[0], k) - getattr(cal.cameras[0], k)
        assert s.shift[k] == pytest.approx(moved, abs=0.15 * abs(moved) + 0.3 * cal.camera_std(0)[k])
    assert s.coefficients["p1"] == pytest.approx(with_term.cameras[0].distortion["p1"], rel=0.2)


def test_in_a_rig_each_cameras_term_is_tested_with_the_other_cameras_terms_held():
    ds, _ = simulate_scene(n_stations=15, n_cameras=3, seed=2)          # every camera radial3, radial5
    cal = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5"), reject=False))
    scores = {(s.camera, s.term): s.chi2 for s in score_omitted_terms(cal)}
    for name in ("0", "1"):
        terms = {n: ("radial3", "radial5") for n in ds.camera_names}
        terms[name] = ("radial3", "radial5", "radial7")
        refit = calibrate_stage1(ds, Stage1Options(camera_terms=terms, reject=False))
        lr = 2 * (cal.solver.final_cost - refit.solver.final_cost) / cal.covariance.sigma2
        assert scores[(name, "radial7")] == pytest.approx(lr, abs=0.1 + 0.1 * lr)
    auto = calibrate_stage1(ds, Stage1Options(terms="auto"))
    assert [c.terms for c in auto.cameras] == [("radial3", "radial5")] * 3


def test_the_halves_linearised_agree_with_halves_solved_to_convergence():
    ds, _ = lens_scene(RADIAL, ("radial3", "radial5"), 4)
    cal = calibrate_stage1(ds, Stage1Options(reject=False))
    a, b = solve_halves(cal)
    from rigcal.calib.problem import inlier_dataset
    from rigcal.calib.term_choice import warm_guess
    data, stations, _ = inlier_dataset(cal)
    sub = Dataset([data.stations[i] for i in range(0, len(stations), 2)], list(data.camera_names))
    full = calibrate_stage1(sub, Stage1Options(reject=False), warm_guess(cal, stations=stations[0::2]))
    std = full.camera_std(0)
    for k in ("fx", "fy", "cx", "cy", "k1"):
        assert abs(getattr(a.cameras[0], k) if k != "k1" else a.cameras[0].distortion["k1"]) > 0
        got = a.cameras[0].params[a.cameras[0].param_names.index(k)]
        want = full.cameras[0].params[full.cameras[0].param_names.index(k)]
        assert abs(got - want) < 0.05 * std[k]
    assert a.stations == stations[0::2] and b.stations == stations[1::2]


def test_an_adequate_model_passes_and_a_missing_term_is_named_with_its_shift():
    ds, _ = lens_scene(DECENTERING, ("radial3", "radial5", "decentering2"), 5)
    good = check_model(calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5", "decentering2"))))
    assert good.adequate and good.warnings() == []
    cam = good.cameras[0]
    assert cam.cross_validation["p"] is not None and cam.residual_structure["p"] > 0.01 / cam.n_tests
    bad = check_model(calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5"))))
    assert not bad.adequate and bad.cameras[0].missing[0] == "decentering2"
    line = bad.warnings()[0]
    assert line.startswith("left: the model misses decentering2 (chi2 ") and "would move by" in line
    assert "calibrate with --distortion auto or add the term" in line


def test_residuals_structured_over_the_target_are_found():
    ds, _ = lens_scene(RADIAL, ("radial3", "radial5"), 6)
    # a detector bias of 0.4 px on every fifth point of the board, in every view (sigma 0.3 px)
    stations = []
    for st in ds.stations:
        v = st.views[0]
        uv = v.image_points.copy()
        uv[v.point_ids % 5 == 0] += [0.4, -0.3]
        stations.append(Station([View(v.object_points, uv, v.image_size, v.point_ids)], None, st.name))
    biased = Dataset(stations, ds.camera_names)
    mc = check_model(calibrate_stage1(biased, Stage1Options())).cameras[0]
    assert not mc.adequate and mc.residual_structure["p"] < 1e-9
    assert mc.residual_structure["worst"] == "target" and mc.residual_structure["target"]["bins_by"] == "point id"
    assert "structured over the target" in mc.warning()


def test_auto_chooses_the_terms_a_lens_needs_and_no_more():
    for dist, terms in ((RADIAL, ("radial3", "radial5")), (DECENTERING, ("radial3", "radial5", "decentering2")),
                        ({"k1": -0.35, "k2": 0.15, "k3": -0.06}, ("radial3", "radial5", "radial7"))):
        ds, _ = lens_scene(dist, terms, 11)
        cal = calibrate_stage1(ds, Stage1Options(terms="auto"))
        assert cal.cameras[0].terms == terms
        assert cal.settings["terms_chosen_by"] == "auto" and cal.settings["camera_terms"] == {"left": list(terms)}
        assert check_model(cal).adequate
    fixed = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5")))
    assert fixed.settings["terms_chosen_by"] == "user"
    with pytest.raises(InputError, match="'auto'"):
        Stage1Options(terms="best")


def test_a_fourth_order_thin_prism_is_added_once_cross_validation_confirms_it():
    dist = {**DECENTERING, "s2": 0.004, "s4": -0.003}
    ds, _ = lens_scene(dist, ("radial3", "radial5", "decentering2", "thinprism4"), 12)
    cal = calibrate_stage1(ds, Stage1Options(terms="auto"))
    assert cal.cameras[0].terms == ("radial3", "radial5", "decentering2", "thinprism4")
    step = next(s for s in cal.settings["term_choice"]["steps"] if s["term"] == "thinprism4")
    assert step["action"] == "added"


def test_the_result_json_holds_the_model_check_and_reads_it_back(tmp_path):
    ds, _ = lens_scene(RADIAL, ("radial3", "radial5"), 7)
    cal = calibrate_stage1(ds, Stage1Options(terms="auto"))
    cal.model_check = check_model(cal).to_dict()
    back = Calibration.load_json(cal.save_json(tmp_path / "r.json"))
    entry = back.model_check["left"]
    assert entry["adequate"] is True and {"omitted_terms", "residual_structure", "cross_validation"} <= set(entry)
    assert back.model_adequate(0) is True and back.settings["terms_chosen_by"] == "auto"
    d = json.loads((tmp_path / "r.json").read_text())
    d["model_check"] = {"left": {"adequate": "yes"}}
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match="model_check.left.adequate"):
        Calibration.load_json(tmp_path / "bad.json")


@pytest.mark.slow
def test_rigcal_calibrate_prints_the_chosen_terms_and_the_warning(tmp_path, rigcal_process):
    ds, cam = lens_scene(DECENTERING, ("radial3", "radial5", "decentering2"), 8)
    write_scene(tmp_path / "sim", ds, lens_scene.truth)
    r = rigcal_process("calibrate", tmp_path / "sim", "--out", tmp_path / "auto.json")
    assert r.returncode == 0, r.stderr
    assert "distortion terms chosen from the data (--distortion auto): left radial3,radial5,decentering2" in r.stdout
    assert "Model check left: adequate" in r.stdout
    assert json.loads((tmp_path / "auto.json").read_text())["model_check"]["left"]["adequate"] is True
    r = rigcal_process("calibrate", tmp_path / "sim", "--distortion", "radial3,radial5")
    assert r.returncode == 0, r.stderr
    warns = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: left: the model misses decentering2")]
    assert len(warns) == 1 and "± (model check failed)" in r.stdout
    r = rigcal_process("uncertainty", tmp_path / "auto.json", "--distance", "1000")
    assert r.returncode == 0 and "cross-validation (even vs odd stations" in r.stdout


# ------------------------------------------------------------------------------------------ statistics

@pytest.mark.slow
def test_no_false_alarm_beyond_the_level_on_data_of_the_fitted_model():
    warned, n = 0, 60
    for seed in range(n):
        ds, _ = lens_scene(RADIAL, ("radial3", "radial5"), 2000 + seed)
        warned += not check_model(calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5")))).adequate
    # the level is 5 %; 60 seeds: the count is binomial (mean <= 3), 9 or more has probability < 0.2 %
    assert warned <= 8, warned


@pytest.mark.slow
def test_auto_picks_decentering_whenever_it_is_needed_over_seeds():
    picked, extra, n = 0, 0, 20
    for seed in range(n):
        ds, _ = lens_scene(DECENTERING, ("radial3", "radial5", "decentering2"), 3000 + seed)
        terms = set(calibrate_stage1(ds, Stage1Options(terms="auto")).cameras[0].terms)
        picked += "decentering2" in terms
        extra += bool(terms - {"radial3", "radial5", "decentering2"})
    assert picked == n and extra <= 2


# ------------------------------------------------------------------------------------------ the start

def _strong_lens_views(cam, seed, n_views=40, fill=(0.15, 0.3), parallel=False):
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(11), np.arange(8))
    X = np.stack([gx.ravel() * 30.0, gy.ravel() * 30.0, np.zeros(gx.size)], 1)
    X -= X.mean(0)
    views, poses = [], []
    R0 = matrix_from_rotvec([0.3, 0.1, 0.0])
    while len(views) < n_views:
        Z = cam.fx * 300.0 / (rng.uniform(*fill) * cam.width)
        ray = cam.unproject(np.array([[rng.uniform(0.1, 0.9) * cam.width, rng.uniform(0.1, 0.9) * cam.height]]))[0]
        t, phi = np.deg2rad(rng.uniform(15, 38)), rng.uniform(0, 2 * np.pi)
        R = R0 @ matrix_from_rotvec([0, 0, rng.uniform(-.5, .5)]) if parallel else \
            matrix_from_rotvec(t * np.array([np.cos(phi), np.sin(phi), 0]))
        C = ray / ray[2] * Z
        m, uv = visible_mask(cam, X @ R.T + C)
        if m.sum() < len(X):
            continue
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, C
        poses.append(T)
        views.append(Station([View(X.copy(), uv + rng.normal(0, 0.2, uv.shape), cam.image_size, np.arange(len(X)))],
                             None, f"v{len(views)}"))
    return Dataset(views, ["cam0"]), poses


def test_a_strong_lens_of_small_boards_near_the_corners_calibrates_where_zhang_gives_no_focal_length():
    # k1 = -0.45 at a normalised corner radius of 0.95: Zhang's B is not positive definite here
    W, H = 1920, 1080
    f = 0.5 * np.hypot(W, H) / 0.95
    cam = CameraModel(W, H, f, f * 1.001, 962.0, 531.0, terms=("radial3", "radial5"),
                      distortion={"k1": -0.45, "k2": 0.02}, name="cam0")
    ds, poses = _strong_lens_views(cam, 0)
    opts = Stage1Options(reject=False)
    cal = calibrate_stage1(ds, opts)
    ref = calibrate_stage1(ds, opts, initial=InitialGuess([cam], [np.eye(4)], poses, [poses]))
    sd = ref.camera_std(0)
    for k in ("fx", "fy", "cx", "cy"):
        assert abs(getattr(cal.cameras[0], k) - getattr(ref.cameras[0], k)) < 0.05 * sd[k]
        assert abs(getattr(cal.cameras[0], k) - getattr(cam, k)) < 4 * sd[k]


def test_truly_parallel_views_are_told_so():
    # the target at one orientation (turned about its own normal only), anywhere in a mildly distorted image
    cam = CameraModel(1280, 960, 900.0, 900.0, 640.0, 480.0, terms=("radial3",), distortion={"k1": -0.01}, name="cam0")
    ds, _ = _strong_lens_views(cam, 1, n_views=8, fill=(0.3, 0.5), parallel=True)
    with pytest.raises(InitialisationError, match="all target planes are parallel"):
        initialise(ds, ("radial3",))
    tilted, _ = _strong_lens_views(cam, 1, n_views=8, fill=(0.3, 0.5))
    assert initialise(tilted, ("radial3",)).cameras[0].fx == pytest.approx(900.0, rel=0.05)
