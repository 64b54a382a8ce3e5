"""Bouguet-toolbox .m export (rigcal.io.bouguet): text checks everywhere, execution in Octave if present."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from rigcal.analysis.refit import projection_error
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.errors import FormatError
from rigcal.geometry import rotvec_from_matrix, transform_from_rt, transform_points
from rigcal.io import format_bouguet_m, write_bouguet_m
from rigcal.io.bouguet import parse_bouguet_m, read_bouguet_m, read_bouguet_mat
from rigcal.io.importers import detect_format, load_models
from rigcal.pipeline.jobs import OutputPaths, write_outputs
from rigcal.simulate import simulate_scene

OCTAVE = shutil.which("octave-cli") or shutil.which("octave")
needs_octave = pytest.mark.skipif(OCTAVE is None,
                                  reason="octave not installed; apt-get install octave to run this check")

TARGET = np.array([[x, y, 0.0] for x in (-60.0, 0.0, 45.0) for y in (-30.0, 10.0, 50.0)])


def _camera(name: str, **dist) -> CameraModel:
    terms = {"k1": "radial3", "k2": "radial5", "k3": "radial7", "p1": "decentering2", "p2": "decentering2",
             "p3": "decentering4", "s1": "thinprism2", "s3": "thinprism2", "s2": "thinprism4",
             "s4": "thinprism4"}
    return CameraModel(width=720, height=576, fx=582.967047, fy=637.142179, cx=351.518722, cy=270.907065,
                       skew=1.085273, terms=tuple({terms[k] for k in dist}), distortion=dist, name=name)


LEFT = _camera("left", k1=-0.380399, k2=0.144080, k3=-0.0123, p1=1.2e-3, p2=-4.5e-4)
RIGHT = CameraModel(width=640, height=480, fx=581.217191, fy=635.306281, cx=361.527961, cy=265.353278,
                    skew=1.590155, terms=("radial3", "radial5"), distortion={"k1": -0.374112, "k2": 0.139243},
                    name="right")
POSES = [transform_from_rt([0.1, -0.2, 0.05, 10.0, -20.0, 600.0]),
         transform_from_rt([-0.3, 0.25, 2.9, -15.0, 5.0, 750.0]),
         transform_from_rt([0.0, 0.0, 0.0, 0.0, 0.0, 500.0])]
T10 = transform_from_rt([0.01, -0.37, 0.02, -112.0, 1.7, -31.0])


def parse_m(text: str) -> dict[str, np.ndarray]:
    """The assignments ``name = [ a b ; c d ];`` of a written script, as 2-D arrays."""
    out = {}
    for line in text.splitlines():
        m = re.fullmatch(r"(\w+) = (.*);", line)
        if m and not m.group(2).startswith("{"):       # cell arrays (station_names) are not numbers
            rows = m.group(2).strip("[] ").split(";")
            out[m.group(1)] = np.array([[float(t) for t in r.split()] for r in rows if r.split()] or [[]])
    return out


def run_octave(script: Path, names: list[str], extra: str = "") -> dict[str, np.ndarray]:
    """Run ``script`` in Octave and read back variables (column-major flattened) at full precision."""
    prints = "".join(f"fprintf('{n}'); fprintf(' %.17g', {n}(:)); fprintf('\\n');" for n in names)
    code = f"run('{script}'); {extra} {prints}"
    res = subprocess.run([OCTAVE, "--no-gui", "--norc", "--quiet", "--eval", code], capture_output=True,
                         text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stderr
    values = {}
    for line in res.stdout.splitlines():
        name, *nums = line.split()
        values[name] = np.array([float(v) for v in nums])
    assert sorted(values) == sorted(names), res.stdout
    return values


# ------------------------------------------------------------------------------------------
# text checks (no Octave needed)
# ------------------------------------------------------------------------------------------

def test_single_camera_variables():
    text = format_bouguet_m([LEFT], [POSES[0], None, POSES[2]])
    v = parse_m(text)
    np.testing.assert_array_equal(v["fc"].ravel(), [LEFT.fx, LEFT.fy])
    np.testing.assert_array_equal(v["cc"].ravel(), [LEFT.cx, LEFT.cy])
    assert v["alpha_c"].item() == LEFT.skew / LEFT.fx
    np.testing.assert_array_equal(v["kc"].ravel(), [-0.380399, 0.144080, 1.2e-3, -4.5e-4, -0.0123])
    assert v["kc"].shape == (5, 1) and v["fc"].shape == (2, 1)
    assert (v["nx"].item(), v["ny"].item(), v["n_ima"].item()) == (720, 576, 3)
    np.testing.assert_array_equal(v["active_images"], [[1, 0, 1]])
    np.testing.assert_array_equal(v["KK"], LEFT.K)
    np.testing.assert_allclose(v["omc_1"].ravel(), rotvec_from_matrix(POSES[0][:3, :3]), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(v["Tc_3"].ravel(), [0, 0, 500])
    np.testing.assert_array_equal(v["Rc_1"], POSES[0][:3, :3])
    assert np.isnan(v["omc_2"]).all() and np.isnan(v["Tc_2"]).all() and np.isnan(v["Rc_2"]).all()
    assert "WARNING" not in text and "Not representable" not in text


def test_terms_outside_the_toolbox_are_listed_and_flagged():
    cam = _camera("wide", k1=-0.3, p1=1e-3, p2=0.0, p3=0.2, s1=1e-4, s3=0.0)
    text = format_bouguet_m([cam], [POSES[0]])
    assert "% WARNING: camera wide uses p3, s1" in text
    assert "Not representable in kc, left out: p3 = 0.2, s1 = 0.0001, s3 = 0.0" in text
    zero = _camera("zero", k1=-0.3, s1=0.0, s3=0.0)
    text = format_bouguet_m([zero], [])
    assert "WARNING" not in text and "left out: s1 = 0.0, s3 = 0.0" in text
    assert parse_m(text)["n_ima"].item() == 0


def test_stereo_variables():
    poses = [[POSES[0], T10 @ POSES[0]], [None, T10 @ POSES[1]], [POSES[2], None]]
    text = format_bouguet_m([LEFT, RIGHT], poses, T10)
    v = parse_m(text)
    np.testing.assert_array_equal(v["R"], T10[:3, :3])
    np.testing.assert_array_equal(v["T"].ravel(), T10[:3, 3])
    np.testing.assert_allclose(v["om"].ravel(), rotvec_from_matrix(T10[:3, :3]), atol=1e-15)
    np.testing.assert_array_equal(v["fc_right"].ravel(), [RIGHT.fx, RIGHT.fy])
    assert v["alpha_c_left"].item() == LEFT.skew / LEFT.fx
    np.testing.assert_array_equal(v["active_images_left"], [[1, 0, 1]])
    np.testing.assert_array_equal(v["active_images_right"], [[1, 1, 0]])
    np.testing.assert_array_equal(v["active_images"], [[1, 0, 0]])
    np.testing.assert_array_equal(v["Tc_right_2"].ravel(), (T10 @ POSES[1])[:3, 3])
    assert np.isnan(v["Tc_left_2"]).all() and np.isnan(v["omc_right_3"]).all()
    assert (v["nx_right"].item(), v["ny_right"].item()) == (640, 480)
    assert "fc =" not in text and "omc_1 =" not in text


def test_three_cameras_and_bad_input(tmp_path):
    text = format_bouguet_m([LEFT, RIGHT, LEFT], [[POSES[0], None, None]])
    assert "holds cameras 0 (left) and 1 (right) only" in text
    assert "pose of the right camera w.r.t. the left camera is not known" in text
    with pytest.raises(ValueError, match="2 poses for 3 cameras"):
        format_bouguet_m([LEFT, RIGHT, LEFT], [[POSES[0], None]])
    with pytest.raises(ValueError, match="one pose given for 2 cameras"):
        format_bouguet_m([LEFT, RIGHT], [POSES[0]])
    with pytest.raises(ValueError, match="single camera"):
        format_bouguet_m([LEFT], [POSES[0]], T10)
    with pytest.raises(ValueError, match="station 0, camera 0"):
        format_bouguet_m([LEFT], [2 * np.eye(4)])
    path = tmp_path / "c.m"
    path.write_text("keep")
    with pytest.raises(FileExistsError):
        write_bouguet_m(path, [LEFT], [POSES[0]])
    assert path.read_text() == "keep"
    write_bouguet_m(path, [LEFT], [POSES[0]], overwrite=True)
    assert "fc = " in path.read_text()


# ------------------------------------------------------------------------------------------
# execution in Octave
# ------------------------------------------------------------------------------------------

# Bouguet's model written out in Octave, projecting the target with image 1's pose
_PROJECT = ("X = [{X}]'; Xc = Rc_1 * X + Tc_1 * ones(1, columns(X)); xn = Xc(1:2,:) ./ Xc([3 3],:);"
            "r2 = sum(xn.^2, 1); rad = 1 + kc(1)*r2 + kc(2)*r2.^2 + kc(5)*r2.^3;"
            "dx = [2*kc(3)*xn(1,:).*xn(2,:) + kc(4)*(r2 + 2*xn(1,:).^2);"
            "      kc(3)*(r2 + 2*xn(2,:).^2) + 2*kc(4)*xn(1,:).*xn(2,:)];"
            "xd = xn .* [rad; rad] + dx;"
            "uv = [fc(1)*(xd(1,:) + alpha_c*xd(2,:)) + cc(1); fc(2)*xd(2,:) + cc(2)];"
            "th = norm(omc_1); k = omc_1 / th; K = [0 -k(3) k(2); k(3) 0 -k(1); -k(2) k(1) 0];"
            "rod_err = max(max(abs(eye(3) + sin(th)*K + (1-cos(th))*K*K - Rc_1)));")


def test_station_names_are_written_as_a_cell_array_and_in_the_image_comments():
    text = format_bouguet_m([LEFT], [POSES[0], None, POSES[2]], station_names=["left01", "it's 2", "a  b"])
    assert "station_names = {'left01', 'it''s 2', 'a b'};" in text.splitlines()
    assert "%-- Image #2 (station it's 2):" in text and "%-- Image #3 (station a b):" in text
    stereo = format_bouguet_m([LEFT, RIGHT], [[POSES[0], T10 @ POSES[0]]], T10, station_names=["07"])
    assert "station_names = {'07'};" in stereo and "%-- Image #1 (station 07):" in stereo
    with pytest.raises(ValueError, match="2 station names for 3 stations"):
        format_bouguet_m([LEFT], [POSES[0], None, POSES[2]], station_names=["a", "b"])


@needs_octave
def test_single_camera_runs_in_octave(tmp_path):
    path = write_bouguet_m(tmp_path / "Calib_Results.m", [LEFT], [POSES[0], None, POSES[2]],
                           station_names=["left01", "left02", "it's 3"])
    X = "; ".join(" ".join(map(repr, p)) for p in TARGET.tolist())
    names = "n_names = numel(station_names); name3 = double(station_names{3});"
    v = run_octave(path, ["fc", "cc", "alpha_c", "kc", "nx", "ny", "n_ima", "omc_1", "Tc_1", "omc_2",
                          "active_images", "uv", "rod_err", "n_names", "name3"], _PROJECT.format(X=X) + names)
    assert v["n_names"][0] == 3 and "".join(map(chr, v["name3"].astype(int))) == "it's 3"
    np.testing.assert_array_equal(v["fc"], [LEFT.fx, LEFT.fy])
    np.testing.assert_array_equal(v["cc"], [LEFT.cx, LEFT.cy])
    assert v["alpha_c"][0] == LEFT.skew / LEFT.fx
    np.testing.assert_array_equal(v["kc"], [-0.380399, 0.144080, 1.2e-3, -4.5e-4, -0.0123])
    np.testing.assert_array_equal(np.concatenate([v["nx"], v["ny"], v["n_ima"]]), [720, 576, 3])
    np.testing.assert_array_equal(v["Tc_1"], POSES[0][:3, 3])
    np.testing.assert_allclose(v["omc_1"], rotvec_from_matrix(POSES[0][:3, :3]), atol=1e-15)
    assert np.isnan(v["omc_2"]).all()
    np.testing.assert_array_equal(v["active_images"], [1, 0, 1])
    assert v["rod_err"][0] < 1e-14                      # omc_1 is the rotation vector of Rc_1
    # the toolbox's projection of the written parameters is rigcal's projection
    uv = LEFT.project(transform_points(POSES[0], TARGET))
    np.testing.assert_allclose(v["uv"].reshape(-1, 2), uv, rtol=0, atol=1e-9)


@needs_octave
def test_stereo_runs_in_octave(tmp_path):
    poses = [[POSES[0], T10 @ POSES[0]], [None, T10 @ POSES[1]]]
    path = write_bouguet_m(tmp_path / "Calib_Results_stereo.m", [LEFT, RIGHT], poses, T10)
    X = "; ".join(" ".join(map(repr, p)) for p in TARGET.tolist())
    extra = (f"X = [{X}]'; Xr = R * (Rc_left_1 * X + Tc_left_1 * ones(1, columns(X))) + T * ones(1, columns(X));"
             "Xr_direct = Rc_right_1 * X + Tc_right_1 * ones(1, columns(X));")
    v = run_octave(path, ["om", "T", "R", "fc_left", "fc_right", "kc_left", "kc_right", "alpha_c_right",
                          "omc_left_2", "Tc_right_2", "active_images", "Xr", "Xr_direct"], extra)
    np.testing.assert_array_equal(v["R"], T10[:3, :3].ravel(order="F"))
    np.testing.assert_array_equal(v["T"], T10[:3, 3])
    np.testing.assert_allclose(v["om"], rotvec_from_matrix(T10[:3, :3]), atol=1e-15)
    np.testing.assert_array_equal(v["fc_right"], [RIGHT.fx, RIGHT.fy])
    np.testing.assert_array_equal(v["kc_right"], [-0.374112, 0.139243, 0, 0, 0])
    assert v["alpha_c_right"][0] == RIGHT.skew / RIGHT.fx
    assert np.isnan(v["omc_left_2"]).all()
    np.testing.assert_array_equal(v["Tc_right_2"], (T10 @ POSES[1])[:3, 3])
    np.testing.assert_array_equal(v["active_images"], [1, 0])
    # X_right = R * X_left + T agrees with the right camera's own pose of the target
    np.testing.assert_allclose(v["Xr"], v["Xr_direct"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(v["Xr"].reshape(-1, 3), transform_points(T10 @ POSES[0], TARGET), atol=1e-9)


# ------------------------------------------------------------------------------------------
# uncertainties and points (fc_error ..., x_i, X_i) and reading back (.m and .mat)
# ------------------------------------------------------------------------------------------

STD_L = {"fx": 0.4, "fy": 0.43, "cx": 0.8, "cy": 0.75, "skew": 0.01, "k1": 3e-3, "k2": 1e-2, "k3": 2e-2,
         "p1": 1e-4, "p2": 2e-4}
STD_R = {"fx": 0.5, "fy": 0.52, "cx": 0.9, "cy": 0.7, "skew": 0.0, "k1": 4e-3, "k2": 2e-2}
RIG_STD = np.array([1e-4, 2e-4, 3e-4, 0.05, 0.06, 0.07])


def _obs(T, cam, keep=slice(None)):
    return TARGET[keep], cam.project(transform_points(T, TARGET))[keep]


def _stereo_inputs():
    poses = [[POSES[0], T10 @ POSES[0]], [None, T10 @ POSES[1]], [POSES[2], None]]
    obs = [[_obs(POSES[0], LEFT), _obs(T10 @ POSES[0], RIGHT, slice(0, 7))], [None, _obs(T10 @ POSES[1], RIGHT)],
           [_obs(POSES[2], LEFT), None]]
    return poses, obs


def _same_model(a: CameraModel, b: CameraModel, tol: float = 1e-9) -> float:
    assert (a.width, a.height) == (b.width, b.height)
    err = max(projection_error(a, b)[0], projection_error(b, a)[0])
    assert err <= tol, err
    return err


def test_error_fields_and_image_points_are_written():
    poses = [POSES[0], None, POSES[2]]
    obs = [[_obs(POSES[0], LEFT)], [None], [_obs(POSES[2], LEFT, slice(2, 9))]]
    text = format_bouguet_m([LEFT], poses, stds=[STD_L], observations=obs)
    assert "about 3 times the standard deviation" in text
    v = {k: a for k, (a, _) in parse_bouguet_m("c.m", text).items()}
    np.testing.assert_allclose(v["fc_error"].ravel(), [1.2, 1.29], rtol=1e-15)
    np.testing.assert_allclose(v["cc_error"].ravel(), [2.4, 2.25], rtol=1e-15)
    np.testing.assert_allclose(v["kc_error"].ravel(), 3 * np.array([3e-3, 1e-2, 1e-4, 2e-4, 2e-2]), rtol=1e-15)
    alpha_std = np.hypot(0.01 / LEFT.fx, LEFT.skew * 0.4 / LEFT.fx ** 2)
    np.testing.assert_allclose(v["alpha_c_error"].item(), 3 * alpha_std, rtol=1e-15)
    assert v["x_1"].shape == (2, 9) and v["X_1"].shape == (3, 9) and v["x_3"].shape == (2, 7)
    np.testing.assert_array_equal(v["x_1"], obs[0][0][1].T)
    np.testing.assert_array_equal(v["X_3"], TARGET[2:9].T)
    assert np.isnan(v["x_2"]).all() and v["x_2"].shape == (2, 1) and v["X_2"].shape == (3, 1)
    # without the new arguments the file is as before
    assert "_error" not in format_bouguet_m([LEFT], poses) and "x_1" not in format_bouguet_m([LEFT], poses)
    with pytest.raises(ValueError, match="observations for 2 stations"):
        format_bouguet_m([LEFT], poses, observations=obs[:2])
    with pytest.raises(ValueError, match="not a finite number"):
        format_bouguet_m([LEFT], poses, stds=[{"fx": float("nan")}])
    with pytest.raises(ValueError, match="single camera"):
        format_bouguet_m([LEFT], poses, rig_std=RIG_STD)


def test_stereo_error_fields():
    poses, obs = _stereo_inputs()
    text = format_bouguet_m([LEFT, RIGHT], poses, T10, stds=[STD_L, STD_R], rig_std=RIG_STD, observations=obs)
    v = {k: a for k, (a, _) in parse_bouguet_m("s.m", text).items()}
    np.testing.assert_allclose(v["fc_left_error"].ravel(), [1.2, 1.29], rtol=1e-15)
    np.testing.assert_allclose(v["fc_right_error"].ravel(), [1.5, 1.56], rtol=1e-15)
    np.testing.assert_allclose(v["kc_right_error"].ravel(), [0.012, 0.06, 0, 0, 0], rtol=1e-15)
    # skew fixed (std 0): alpha_c = skew / fx still varies with fx
    assert v["alpha_c_right_error"].item() == pytest.approx(3 * RIGHT.skew * 0.5 / RIGHT.fx ** 2, rel=1e-14)
    np.testing.assert_allclose(v["om_error"].ravel(), 3 * RIG_STD[:3], rtol=1e-15)
    np.testing.assert_allclose(v["T_error"].ravel(), 3 * RIG_STD[3:], rtol=1e-15)
    assert v["x_right_1"].shape == (2, 7) and v["X_left_1"].shape == (3, 9)
    assert np.isnan(v["x_left_2"]).all() and np.isnan(v["X_right_3"]).all()
    np.testing.assert_array_equal(v["x_right_2"], obs[1][1][1].T)


def test_m_written_by_rigcal_reads_back_to_the_same_model(tmp_path):
    path = write_bouguet_m(tmp_path / "Calib_Results.m", [LEFT], [POSES[0], None, POSES[2]],
                           station_names=["a", "b", "c"], stds=[STD_L],
                           observations=[[_obs(POSES[0], LEFT)], [None], [_obs(POSES[2], LEFT)]])
    for models in (read_bouguet_m(path), load_models(path)):
        assert models.format == "bouguet" and models.camera_names == ["cam0"]
        cam = models.cameras[0]
        _same_model(LEFT, cam)
        assert (cam.fx, cam.fy, cam.cx, cam.cy) == (LEFT.fx, LEFT.fy, LEFT.cx, LEFT.cy)
        assert cam.distortion == LEFT.distortion and abs(cam.skew - LEFT.skew) < 1e-12
        # diagonal covariance with std = error / 3 (the skew's std also carries fx's share in alpha_c)
        std = dict(zip(cam.param_names, np.sqrt(np.diag(models.covariances[0]))))
        for k in ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2"):
            assert std[k] == pytest.approx(STD_L[k], rel=1e-14)
        assert std["skew"] == pytest.approx(np.hypot(0.01, LEFT.skew * 0.4 / LEFT.fx), rel=1e-12)
    assert detect_format(path, path.read_text()) == "bouguet"
    # without the error fields: no covariance
    bare = write_bouguet_m(tmp_path / "bare.m", [RIGHT], [POSES[0]])
    models = read_bouguet_m(bare)
    assert models.covariances == [None]
    _same_model(RIGHT, models.cameras[0])
    assert models.cameras[0].terms == ("radial3", "radial5")


def test_stereo_m_reads_back_to_the_same_rig(tmp_path):
    poses, obs = _stereo_inputs()
    path = write_bouguet_m(tmp_path / "Calib_Results_stereo.m", [LEFT, RIGHT], poses, T10, stds=[STD_L, STD_R],
                           rig_std=RIG_STD, observations=obs)
    models = load_models(path)
    assert models.camera_names == ["left", "right"]
    _same_model(LEFT, models.cameras[0])
    _same_model(RIGHT, models.cameras[1])
    np.testing.assert_array_equal(models.T_cam_cam0[1], T10)          # R is written exactly
    assert models.covariances[1] is not None


def test_toolbox_style_m_is_read(tmp_path):
    """The layout of the toolbox's own Calib_Results.m: tabs and trailing comments, strings, rows on
    several lines and ``...`` continuations, kc(5) = 0, no KK."""
    text = """% Intrinsic and Extrinsic Camera Parameters
%
% This script file can be directly executed under Matlab to recover the camera intrinsic and extrinsic parameters.

%-- Focal length:
fc = [ 657.303254 ; 657.744638 ];

%-- Principal point:
cc = [ 302.717664 ; ...
       242.334904 ];

%-- Skew coefficient:
alpha_c = 0.000000;

%-- Distortion coefficients:
kc = [ -0.256087 ; 0.135377 ; -0.000198 ; 0.000039 ; 0.000000 ];

%-- Focal length uncertainty:
fc_error = [ 0.403995 ; 0.433480 ];
cc_error = [ 0.816279 ; 0.752094 ];
alpha_c_error = 0.000000;
kc_error = [ 0.003132 ; 0.012337 ; 0.000174 ; 0.000168 ; 0.000000 ];

%-- Image size:
nx = 640;
ny = 480;
calib_name = 'Image'; format_image = 'tif';   % strings; two statements on a line

n_ima = 20;\t\t\t\t\t\t% Number of calibration images
est_dist = [ 1 ; 1 ; 1 ; 1 ; 0 ];\t% Estimation indicator of the distortion coefficients

%-- Image #1:
omc_1 = [ 1.654 ; 1.653 ; -0.6; ];
Tc_1  = [ -211.26 ; -117.85 ; 839.16 ];
x_1 = [ 1 2 3
        4 5 6 ];
"""
    p = tmp_path / "Calib_Results.m"
    p.write_text(text)
    models = load_models(p)
    cam = models.cameras[0]
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.skew) == (657.303254, 657.744638, 302.717664, 242.334904, 0.0)
    assert cam.terms == ("radial3", "radial5", "decentering2") and cam.image_size == (640, 480)
    assert cam.distortion == {"k1": -0.256087, "k2": 0.135377, "p1": -0.000198, "p2": 0.000039}
    assert np.sqrt(models.covariances[0][0, 0]) == pytest.approx(0.403995 / 3)
    v = {k: a for k, (a, _) in parse_bouguet_m(p).items()}
    assert v["x_1"].shape == (2, 3) and v["omc_1"].shape == (3, 1) and v["n_ima"].item() == 20
    assert "calib_name" not in v
    # the same file named .txt is still recognised by its content
    q = tmp_path / "results.txt"
    q.write_text(text)
    assert load_models(q).cameras[0].fx == 657.303254


def test_bad_bouguet_files(tmp_path):
    p = tmp_path / "bad.m"
    p.write_text("% nothing useful\nkc = [ 0 ; 0 ; 0 ; 0 ; 0 ];\n")
    with pytest.raises(FormatError, match="no variable fc"):
        load_models(p)
    p.write_text("fc = [ 500 ; 500 ];\ncc = [ 1 2 3 ];\nnx = 640;\nny = 480;\n")
    with pytest.raises(FormatError, match=r"bad\.m:2: cc must hold 2 numbers"):
        load_models(p)
    p.write_text("fc = [ 500 ; NaN ];\ncc = [ 1 ; 2 ];\nnx = 640;\nny = 480;\n")
    with pytest.raises(FormatError, match=r":1: fc has a non-finite value"):
        load_models(p)
    p.write_text("fc_left = [ 500 ; 500 ];\ncc_left = [ 1 ; 2 ];\nfc_right = [ 500 ; 500 ];\n"
                 "cc_right = [ 1 ; 2 ];\nnx = 640;\nny = 480;\n")
    with pytest.raises(FormatError, match="without T"):
        load_models(p)
    m = tmp_path / "bad.mat"
    m.write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(FormatError, match=r"bad\.mat: not a readable Matlab \.mat file"):
        load_models(m)


def _toolbox_mat(cam: CameraModel, suffix: str = "") -> dict:
    d = cam.distortion
    return {f"fc{suffix}": np.array([[cam.fx], [cam.fy]]), f"cc{suffix}": np.array([[cam.cx], [cam.cy]]),
            f"alpha_c{suffix}": cam.skew / cam.fx,
            f"kc{suffix}": np.array([[d.get(k, 0.0)] for k in ("k1", "k2", "p1", "p2", "k3")]),
            f"KK{suffix}": cam.K, f"fc{suffix}_error": np.array([[1.2], [1.29]]),
            f"cc{suffix}_error": np.array([[2.4], [2.25]]), f"alpha_c{suffix}_error": 0.0,
            f"kc{suffix}_error": np.array([[0.009], [0.03], [3e-4], [6e-4], [0.06]])}


def test_mat_round_trip(tmp_path):
    """A Calib_Results.mat in the toolbox's variable names (scipy.io.savemat), read by rigcal."""
    mat = {**_toolbox_mat(LEFT), "nx": 720.0, "ny": 576.0, "n_ima": 2.0, "calib_name": "Image",
           "active_images": np.array([[1, 1]]), "omc_1": np.array([[0.1], [-0.2], [0.05]]),
           "x_1": np.zeros((2, 9)), "X_1": TARGET.T}
    path = tmp_path / "Calib_Results.mat"
    scipy.io.savemat(path, mat)
    for models in (read_bouguet_mat(path), load_models(path)):
        _same_model(LEFT, models.cameras[0])
        assert models.format == "bouguet"
        assert np.sqrt(models.covariances[0][0, 0]) == pytest.approx(0.4)
    stereo = {**_toolbox_mat(LEFT, "_left"), **_toolbox_mat(RIGHT, "_right"), "nx": 720.0, "ny": 576.0,
              "om": rotvec_from_matrix(T10[:3, :3]).reshape(3, 1), "T": T10[:3, 3].reshape(3, 1),
              "R": T10[:3, :3], "om_error": 3 * RIG_STD[:3].reshape(3, 1)}
    spath = tmp_path / "Calib_Results_stereo.mat"
    scipy.io.savemat(spath, stereo)
    models = load_models(spath)
    assert models.camera_names == ["left", "right"]
    _same_model(LEFT, models.cameras[0])
    right = models.cameras[1]
    assert right.image_size == (720, 576)          # the toolbox's stereo file has one nx, ny
    np.testing.assert_allclose(right.params, RIGHT.params, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(models.T_cam_cam0[1], T10)
    del stereo["R"]                                # from om alone
    scipy.io.savemat(spath, stereo)
    np.testing.assert_allclose(load_models(spath).T_cam_cam0[1], T10, atol=1e-14)


@pytest.mark.slow
def test_write_outputs_writes_the_uncertainties_and_points_of_a_calibration(tmp_path, cli):
    ds, _ = simulate_scene(n_stations=6, n_cameras=2, seed=3)
    cal = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5"), reject=False))
    m = tmp_path / "Calib_Results_stereo.m"
    write_outputs(cal, OutputPaths(json=tmp_path / "cal.json", matlab=m))
    text = m.read_text()
    v = {k: a for k, (a, _) in parse_bouguet_m(m).items()}
    for c, side in enumerate(("left", "right")):
        std = cal.camera_std(c)
        np.testing.assert_allclose(v[f"fc_{side}_error"].ravel(), [3 * std["fx"], 3 * std["fy"]], rtol=1e-15)
        np.testing.assert_allclose(v[f"kc_{side}_error"].ravel()[:2], [3 * std["k1"], 3 * std["k2"]], rtol=1e-15)
    np.testing.assert_allclose(v["T_error"].ravel(), 3 * cal.rig_std(1)[3:], rtol=1e-15)
    o = cal.observations
    sel = (o.station == 0) & (o.camera == 1) & cal.inlier
    np.testing.assert_array_equal(v["x_right_1"], o.image_points[sel].T)
    np.testing.assert_array_equal(v["X_right_1"], o.object_points[sel].T)
    assert "about 3 times the standard deviation" in text
    if OCTAVE is not None:                          # the whole file, with every station's points, runs
        got = run_octave(m, ["fc_right_error", "x_right_1"])
        np.testing.assert_array_equal(got["x_right_1"], o.image_points[sel].ravel())
        np.testing.assert_array_equal(got["fc_right_error"], v["fc_right_error"].ravel())
    models = load_models(m)
    for c in range(2):
        _same_model(cal.cameras[c], models.cameras[c])
    np.testing.assert_allclose(models.T_cam_cam0[1], cal.T_cam_cam0[1], atol=1e-12)
    # rigcal diff and rigcal export take the .m as a model source
    r = cli("diff", m, tmp_path / "cal.json", "--camera", "right")
    assert r.exit_code == 0, r.output
    r = cli("export", m, "--format", "opencv", "--out", tmp_path / "rig.yml")
    assert r.exit_code == 0, r.output
    back = load_models(tmp_path / "rig.yml")
    for c in range(2):
        _same_model(cal.cameras[c], back.cameras[c], tol=1e-6)


@needs_octave
def test_error_fields_and_points_run_in_octave(tmp_path):
    poses = [POSES[0], None, POSES[2]]
    obs = [[_obs(POSES[0], LEFT)], [None], [_obs(POSES[2], LEFT, slice(2, 9))]]
    path = write_bouguet_m(tmp_path / "Calib_Results.m", [LEFT], poses, stds=[STD_L], observations=obs)
    # Bouguet's model projects X_1 with image 1's pose onto x_1
    proj = _PROJECT.replace("X = [{X}]';", "X = X_1;") + "res = max(max(abs(uv - x_1)));"
    v = run_octave(path, ["fc_error", "cc_error", "alpha_c_error", "kc_error", "x_1", "X_3", "x_2", "res"], proj)
    np.testing.assert_allclose(v["fc_error"], [1.2, 1.29], rtol=1e-15)
    np.testing.assert_allclose(v["kc_error"], 3 * np.array([3e-3, 1e-2, 1e-4, 2e-4, 2e-2]), rtol=1e-15)
    np.testing.assert_array_equal(v["x_1"], obs[0][0][1].ravel())          # column-major 2xN
    np.testing.assert_array_equal(v["X_3"], TARGET[2:9].ravel())
    assert np.isnan(v["x_2"]).all() and v["x_2"].size == 2
    assert v["res"][0] < 1e-9


@needs_octave
def test_stereo_error_fields_run_in_octave(tmp_path):
    poses, obs = _stereo_inputs()
    path = write_bouguet_m(tmp_path / "Calib_Results_stereo.m", [LEFT, RIGHT], poses, T10, stds=[STD_L, STD_R],
                           rig_std=RIG_STD, observations=obs)
    v = run_octave(path, ["om_error", "T_error", "fc_right_error", "kc_left_error", "x_right_1", "X_left_3"])
    np.testing.assert_allclose(v["om_error"], 3 * RIG_STD[:3], rtol=1e-15)
    np.testing.assert_allclose(v["T_error"], 3 * RIG_STD[3:], rtol=1e-15)
    np.testing.assert_array_equal(v["x_right_1"], obs[0][1][1].ravel())
    np.testing.assert_array_equal(v["X_left_3"], TARGET.ravel())
