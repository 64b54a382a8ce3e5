"""Issue 15: pan-tilt heads calibrated from a single unknown point (rigcal/pantilt, `rigcal pantilt ...`)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from rigcal.cli.app import app
from rigcal.errors import DegenerateDataError, FormatError
from rigcal.io.pantilt import OBS_COLUMNS, format_design, format_observations, read_design, read_observations
from rigcal.pantilt.calibrate import build_problem, calibrate_pantilt, identifiable_set
from rigcal.pantilt.model import ANGLES, DISTORTION, PARAMS, project
from rigcal.pantilt.plan import biclops_design, perturbed_truth, plan_configurations, simulate_observations
from rigcal.pantilt.studies import parameter_study, simulated_calibration, triangulation_study, two_point_comparison


@pytest.fixture(scope="module")
def design():
    return biclops_design()


def _theta(seed=0):
    d = dict(tx=111.0, ty=-60.0, tz=222.0, theta_x=0.06, theta_y=-0.08, theta_z=45.7, theta_1=88.1, alpha_1=90.3,
             a_1=-8.9, d_1=9.8, theta_2=-90.07, alpha_2=89.97, a_2=54.2, d_2=42.7, f=12.26, u0=322.4, v0=260.6,
             px=101.0, py=100.5, k1=0.05, k2=-0.01)
    return {k: np.radians(v) if k in ANGLES else v for k, v in d.items()}


def test_the_jacobians_match_finite_differences():
    th = _theta()
    rng = np.random.default_rng(0)
    n = 40
    robot = np.column_stack([rng.normal(0, 100, (n, 3)), rng.normal(0, 0.3, (n, 3))])
    pan, tilt = rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n)
    X = rng.normal(0, 300, (n, 3)) + [0, 0, 2000]
    names = PARAMS + DISTORTION
    uv, J, JX = project(th, robot, pan, tilt, X, names=names)
    ok = np.isfinite(uv).all(axis=1)
    assert ok.sum() >= 10
    for i, k in enumerate(names):
        h = 1e-6 * max(1.0, abs(th[k]))
        up, dn = dict(th), dict(th)
        up[k] += h
        dn[k] -= h
        fd = (project(up, robot, pan, tilt, X, False)[0] - project(dn, robot, pan, tilt, X, False)[0]) / (2 * h)
        scale = np.max(np.abs(fd[ok])) + 1e-9
        assert np.max(np.abs(fd[ok] - J[ok, :, i])) <= 1e-5 * scale, k
    for j in range(3):
        Xp, Xm = X.copy(), X.copy()
        Xp[:, j] += 1e-3
        Xm[:, j] -= 1e-3
        fd = (project(th, robot, pan, tilt, Xp, False)[0] - project(th, robot, pan, tilt, Xm, False)[0]) / 2e-3
        assert np.max(np.abs(fd[ok] - JX[ok, :, j])) <= 1e-6 * np.max(np.abs(fd[ok]))


def test_on_the_sensor_plane_a_pixel_is_px_times_x():
    """Eq. 6 at z = 0: u = px x, v = py y (frame 3 on the sensor); the centre (u0/px, v0/py, -f) maps all rays."""
    th = {k: 0.0 for k in PARAMS} | {"f": 12.0, "u0": 320.0, "v0": 240.0, "px": 100.0, "py": 98.0}
    for k in ("alpha_1", "alpha_2"):
        th[k] = 0.0
    zero = np.zeros(1)
    uv = project(th, np.zeros((1, 6)), zero, zero, np.array([[1.5, -0.7, 0.0]]), False)[0]
    assert np.allclose(uv, [[150.0, -68.6]])


def test_only_f_is_the_gauge(design):
    """At the design with a default plan, the Jacobian of all unknowns loses exactly one direction per
    camera (f with px, py); holding f leaves everything else determined."""
    plan = plan_configurations(design, n=60, seed=1)
    problem = build_problem(design, plan.observations)
    _, J = problem.residuals_and_jacobian(problem.x0)
    s = np.linalg.norm(J, axis=0)
    sv = np.linalg.svd(J / s, compute_uv=False)
    assert np.sum(sv < 1e-10 * sv[0]) == 2 and sv[-3] > 1e-4 * sv[0]
    free, extra = identifiable_set(J, problem.names, {"left.f", "right.f"})
    assert extra == [] and len(free) == len(problem.names) - 2
    assert 10 < plan.condition < 1e4


def test_a_simulated_calibration_recovers_the_truth(design):
    truth, X, cal = simulated_calibration(design, seed=5)
    assert cal.solver.converged
    assert cal.held == ["left.f", "right.f"]
    z = [(cal.cameras[c][k] - truth[c][k]) / cal.std[c][k] for c in cal.cameras for k in PARAMS if cal.std[c][k]]
    assert np.max(np.abs(z)) < 4.0
    assert np.linalg.norm(cal.points[""] - X) < 2.0
    assert 0.4 < cal.rms_px < 0.9                  # 0.5 px noise per coordinate: RMS of the norm ~0.7


@pytest.mark.slow
def test_parameters_are_within_their_reported_sigma_over_50_seeds(design):
    """Acceptance a): 50 runs, every identifiable parameter; the pooled RMS of error/std within 0.85..1.15,
    each parameter's within 0.6..1.4 (50 samples: its own sampling spread is 0.1), |z| > 3 in under 1 %
    of the values; the point within 2 mm."""
    ps = parameter_study(50, design)
    pooled = np.sqrt(np.mean(ps.z ** 2))
    per = np.sqrt(np.mean(ps.z ** 2, axis=0))
    assert 0.85 <= pooled <= 1.15, pooled
    assert np.all((per > 0.6) & (per < 1.4)), dict(zip(ps.names, per.round(2)))
    assert np.mean(np.abs(ps.z) > 3) < 0.01
    assert np.max(ps.point_error_mm) < 2.0


@pytest.mark.slow
def test_triangulation_std_is_honest_and_includes_the_calibration(design):
    """Acceptance b): new points 1 m away, 1 px noise, the std from the pixels and the calibration."""
    ts = triangulation_study(10, 100, design=design)
    zr = np.sqrt(np.mean(ts.z ** 2, axis=0))
    assert np.all((zr > 0.8) & (zr < 1.25)), zr
    er = np.sqrt(np.mean(ts.error ** 2, axis=0))
    et = np.sqrt(np.mean(ts.error_truth ** 2, axis=0))
    share = np.sqrt(np.maximum(np.mean(ts.std ** 2, axis=0) - np.mean(ts.std_pixels ** 2, axis=0), 0))
    assert np.all(share > 0.1)                                     # the calibration's part is there
    assert np.all(er <= 1.1 * np.hypot(et, share)), (er, et, share)


def test_two_unknown_points_give_the_same_head(design):
    """Acceptance c): calibrations from two different points agree within their combined std."""
    tp = two_point_comparison(0, design)
    assert np.max(np.abs(tp.z)) < 3.5 and np.sqrt(np.mean(tp.z ** 2)) < 1.3
    for k in range(2):
        assert np.linalg.norm(tp.points[k] - tp.true_points[k]) < 2.0


def _obs(design, seed=2, n=60):
    return simulate_observations(design, perturbed_truth(design, seed), design.point, n, 0.5, seed)


def test_degenerate_data_are_refused_with_the_reason(design):
    obs = _obs(design)
    still = copy.deepcopy(obs)
    still.pan[np.array(still.camera) == "left"] = 10.0
    with pytest.raises(DegenerateDataError, match="camera left: the pan never moved"):
        calibrate_pantilt(design, still)
    still = copy.deepcopy(obs)
    still.tilt[:] = -5.0
    with pytest.raises(DegenerateDataError, match="the tilt never moved"):
        calibrate_pantilt(design, still)
    one = copy.deepcopy(obs)
    keep = [i for i, c in enumerate(one.camera) if c == "left"]
    for attr in ("robot", "pan", "tilt", "uv"):
        setattr(one, attr, getattr(one, attr)[keep])
    for attr in ("config", "camera", "point"):
        setattr(one, attr, [getattr(one, attr)[i] for i in keep])
    with pytest.raises(DegenerateDataError, match="seen by camera left only"):
        calibrate_pantilt(design, one)


def test_fewer_residuals_than_unknowns_are_refused(design):
    obs = _obs(design, n=9)                         # 18 observations: 36 residuals for 39 unknowns
    with pytest.raises(DegenerateDataError, match="36 pixel residuals for 39 unknowns"):
        calibrate_pantilt(design, obs)


def _write(tmp_path, design, obs):
    (tmp_path / "design.toml").write_text(format_design(design))
    (tmp_path / "OBS.csv").write_text(format_observations(obs))


def test_the_files_round_trip(design, tmp_path):
    obs = _obs(design)
    _write(tmp_path, design, obs)
    d2 = read_design(tmp_path / "design.toml")
    assert d2.cameras["left"].params == design.cameras["left"].params and np.array_equal(d2.point, design.point)
    o2 = read_observations(tmp_path / "OBS.csv", list(d2.cameras))
    assert np.array_equal(o2.uv, obs.uv) and np.array_equal(o2.robot, obs.robot) and o2.camera == obs.camera


@pytest.mark.parametrize("edit, words", [
    (lambda t: t.replace("config,camera,x", "config,cam,x", 1), "the header must name the columns"),
    (lambda t: "\n".join(ln for i, ln in enumerate(t.splitlines()) if i != 1).replace(",left,", ",middle,", 1),
     "unknown camera 'middle'"),
    (lambda t: t.splitlines()[0] + "\n" + t.splitlines()[1].rsplit(",", 1)[0] + ",abc\n", "v: "),
])
def test_bad_observation_files_are_one_line_errors(design, tmp_path, edit, words):
    obs = _obs(design)
    _write(tmp_path, design, obs)
    (tmp_path / "OBS.csv").write_text(edit((tmp_path / "OBS.csv").read_text()))
    r = CliRunner().invoke(app, ["pantilt", "calibrate", str(tmp_path / "OBS.csv"), "--design",
                                 str(tmp_path / "design.toml")])
    assert r.exit_code == 2 and words in r.output and len(r.output.strip().splitlines()) == 1, r.output


def test_angles_in_radians_are_refused(design, tmp_path):
    obs = _obs(design)
    obs.pan, obs.tilt = np.radians(obs.pan), np.radians(obs.tilt)
    _write(tmp_path, design, obs)
    with pytest.raises(FormatError, match="look like radians"):
        read_observations(tmp_path / "OBS.csv", list(design.cameras))
    r = CliRunner().invoke(app, ["pantilt", "calibrate", str(tmp_path / "OBS.csv"), "--design",
                                 str(tmp_path / "design.toml")])
    assert r.exit_code == 2 and "radians" in r.output
    obs = _obs(design)
    obs.robot[:, 3:] = np.radians(obs.robot[:, 3:])               # the robot's angles in radians
    _write(tmp_path, design, obs)
    with pytest.raises(FormatError, match="yaw, pitch and roll .* look like radians"):
        read_observations(tmp_path / "OBS.csv", list(design.cameras))


def test_a_bad_design_is_a_one_line_error(design, tmp_path):
    obs = _obs(design)
    _write(tmp_path, design, obs)
    text = (tmp_path / "design.toml").read_text()
    for bad, words in [(text.replace("d_2 = ", "d2 = ", 1), "unknown key 'd2'"),
                       (text.replace("[point]", "[pt]"), "[point]"),
                       (text.replace("f = 12.0", "f = -1.0", 1), "f must be > 0")]:
        (tmp_path / "bad.toml").write_text(bad)
        r = CliRunner().invoke(app, ["pantilt", "calibrate", str(tmp_path / "OBS.csv"), "--design",
                                     str(tmp_path / "bad.toml")])
        assert r.exit_code == 2 and words in r.output and len(r.output.strip().splitlines()) == 1, r.output


def test_the_command_line_contract(tmp_path):
    """simulate -> plan -> calibrate (ptu.json, report) -> triangulate (points.csv)."""
    runner = CliRunner()
    out = tmp_path / "sim"
    r = runner.invoke(app, ["pantilt", "simulate", str(out), "--n", "60", "--noise-px", "0.5"])
    assert r.exit_code == 0, r.output
    assert {p.name for p in out.iterdir()} == {"design.toml", "OBS.csv", "truth.json"}
    assert (out / "OBS.csv").read_text().splitlines()[0] == ",".join(OBS_COLUMNS)
    r = runner.invoke(app, ["pantilt", "plan", "--design", str(out / "design.toml"), "--point", "500,-3200,1370",
                            "--n", "20", "--out", str(tmp_path / "plan.csv")])
    assert r.exit_code == 0 and "condition number" in r.output, r.output
    assert len((tmp_path / "plan.csv").read_text().splitlines()) == 1 + 2 * 20
    r = runner.invoke(app, ["pantilt", "calibrate", str(out / "OBS.csv"), "--design", str(out / "design.toml"),
                            "--out", str(tmp_path / "ptu.json"), "--report", str(tmp_path / "ptu.html")])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "ptu.json").read_text())
    assert set(doc["cameras"]) == {"left", "right"}
    assert set(doc["cameras"]["left"]["params"]) == set(PARAMS) == set(doc["cameras"]["left"]["std"])
    assert doc["cameras"]["left"]["std"]["f"] is None and doc["cameras"]["left"]["std"]["px"] > 0
    assert set(doc["point"]) == {"X", "Y", "Z", "std"} and len(doc["point"]["std"]) == 3
    assert "left.px" in doc["identifiable"] and "left.f" not in doc["identifiable"] and doc["rms_px"] > 0
    truth = json.loads((out / "truth.json").read_text())
    assert abs(doc["point"]["X"] - truth["point"]["X"]) < 2.0
    html = (tmp_path / "ptu.html").read_text()
    assert html.count("<img") == 2 and "projection error" in html
    r = runner.invoke(app, ["pantilt", "triangulate", str(tmp_path / "ptu.json"), str(out / "OBS.csv"),
                            "--out", str(tmp_path / "points.csv")])
    assert r.exit_code == 0, r.output
    rows = (tmp_path / "points.csv").read_text().splitlines()
    assert rows[0] == "config,X,Y,Z,std_X,std_Y,std_Z" and len(rows) == 61
    P = np.loadtxt(tmp_path / "points.csv", delimiter=",", skiprows=1)
    assert np.all(np.abs(P[:, 1] - truth["point"]["X"]) < 6 * P[:, 4] + 1.0)
    r = runner.invoke(app, ["pantilt", "simulate", str(out)])
    assert r.exit_code == 2 and "exists" in r.output


def test_several_points_and_radial_distortion(design):
    """Two unknown points (the point column), each found; k1, k2 estimated within their std."""
    d = copy.deepcopy(design)
    for cam in d.cameras.values():
        cam.distortion = True
        cam.params.update(k1=0.0, k2=0.0)
    truth = perturbed_truth(d, 3)
    for c in truth:
        truth[c].update(k1=-0.15, k2=0.05)
    a = simulate_observations(d, truth, d.point, 60, 0.5, 3)
    b = simulate_observations(d, truth, d.point + [150.0, 200.0, -50.0], 60, 0.5, 9)
    a.point, b.point = ["A"] * len(a.config), ["B"] * len(b.config)
    b.config = ["b" + c for c in b.config]
    for attr in ("config", "camera", "point"):
        setattr(a, attr, getattr(a, attr) + getattr(b, attr))
    for attr in ("robot", "pan", "tilt", "uv"):
        setattr(a, attr, np.concatenate([getattr(a, attr), getattr(b, attr)]))
    cal = calibrate_pantilt(d, a)
    assert cal.solver.converged and set(cal.points) == {"A", "B"}
    assert np.linalg.norm(cal.points["A"] - d.point) < 2.0
    assert np.linalg.norm(cal.points["B"] - (d.point + [150.0, 200.0, -50.0])) < 2.0
    for c in cal.cameras:
        for k in ("k1", "k2"):
            assert abs(cal.cameras[c][k] - truth[c][k]) < 4 * cal.std[c][k]


def test_the_laser_spot_is_detected_in_a_plans_images(design, tmp_path):
    """`rigcal pantilt detect PLAN IMAGES`: a rendered spot per camera and config -> OBS.csv rows with its
    sub-pixel centre; a missing image is reported, its row left out."""
    import cv2

    from rigcal.io.pantilt import PLAN_COLUMNS

    plan = plan_configurations(design, n=6, seed=3).observations
    (tmp_path / "design.toml").write_text(format_design(design))
    (tmp_path / "plan.csv").write_text(format_observations(plan, PLAN_COLUMNS))
    vv, uu = np.mgrid[0:480, 0:640].astype(float)
    for cfg, cam, (u, v) in zip(plan.config, plan.camera, plan.uv):
        (tmp_path / "img" / cam).mkdir(parents=True, exist_ok=True)
        img = 15 + 220 * np.exp(-((uu - u) ** 2 + (vv - v) ** 2) / (2 * 1.8 ** 2))
        cv2.imwrite(str(tmp_path / "img" / cam / f"{int(cfg):06d}.png"), np.clip(img, 0, 255).astype(np.uint8))
    (tmp_path / "img" / "right" / "000004.png").unlink()
    r = CliRunner().invoke(app, ["pantilt", "detect", str(tmp_path / "plan.csv"), str(tmp_path / "img"), "--design",
                                 str(tmp_path / "design.toml"), "--out", str(tmp_path / "OBS.csv")])
    assert r.exit_code == 0, r.output
    assert "config 4, camera right: no image" in r.output and "in 11 of 12 images" in r.output
    obs = read_observations(tmp_path / "OBS.csv", list(design.cameras))
    want = {(c, m): uv for c, m, uv in zip(plan.config, plan.camera, plan.uv)}
    err = [np.abs(uv - want[(c, m)]).max() for c, m, uv in zip(obs.config, obs.camera, obs.uv)]
    assert len(err) == 11 and max(err) < 0.1
