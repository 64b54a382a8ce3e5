"""Export to OpenCV / mrcal / Kalibr / ROS and import back: checked by the reading tools themselves.

* OpenCV: the written YAML/JSON is read by ``cv2.FileStorage``; ``cv2.projectPoints`` and
  ``cv2.undistortPoints`` with it agree with rigcal's model to 1e-6 px over the image.
* mrcal (Debian's python3-mrcal for /usr/bin/python3, not in the venv): ``mrcal.cameramodel`` reads
  the file and ``mrcal.project`` agrees to 1e-6 px; skipped where mrcal cannot be imported.
* ROS: ``camera_calibration_parsers.readCalibration`` (Debian's python3-camera-calibration-parsers)
  reads the camera_info file; skipped where not installed.
* Round trips, refusals and approximations, the OpenCV samples' key styles, malformed files, the CLI.
"""

from __future__ import annotations

import json
import subprocess
import textwrap
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigcal.analysis.refit import projection_error
from rigcal.camera import DISTORTION_PARAMS, CameraModel
from rigcal.errors import FormatError
from rigcal.geometry import transform_from_rt
from rigcal.io.exporters import ApproximationWarning, export_model, render_export
from rigcal.io.importers import load_models
from rigcal.io.mrcal_model import read_cameramodels
from rigcal.result import ModelSet
from rigcal.simulate import default_camera

SYSTEM_PYTHON = "/usr/bin/python3"
DATA = Path(__file__).resolve().parents[1] / "src" / "rigcal" / "data" / "opencv_left_right" / "reference"


# --------------------------------------------------------------------------------------------
# models
# --------------------------------------------------------------------------------------------

def radial_decentering(name="left", skew=0.0):
    """k1 k2 k3 p1 p2 of realistic size (rigcal.simulate's default camera)."""
    return default_camera(np.random.default_rng(11), terms=("radial3", "radial5", "radial7", "decentering2"),
                          skew=skew, name=name)


def thin_prism(name="right"):
    return default_camera(np.random.default_rng(12), terms=("radial3", "radial5", "decentering2", "thinprism2",
                                                            "thinprism4"), name=name)


def with_p3(name="left"):
    return default_camera(np.random.default_rng(13), terms=("radial3", "radial5", "decentering2", "decentering4"),
                          name=name)


T_RIGHT_LEFT = transform_from_rt([0.012, -0.031, 0.004, -119.7, 1.3, 2.2])


def rig(c0=None, c1=None) -> ModelSet:
    c0 = c0 or radial_decentering("left")
    c1 = c1 or thin_prism("right")
    return ModelSet([c0, c1], [c0.name, c1.name], [np.eye(4), T_RIGHT_LEFT])


def single(cam) -> ModelSet:
    return ModelSet([cam], [cam.name], [np.eye(4)])


def grid(cam, n=41):
    u, v = np.meshgrid(np.linspace(0, cam.width - 1, n), np.linspace(0, cam.height - 1, int(n * 0.75)))
    return np.stack([u.ravel(), v.ravel()], -1)


def full_params(cam: CameraModel) -> np.ndarray:
    """fx fy cx cy skew and all ten coefficients (0 where a term is off): comparable across term sets."""
    return np.array([cam.fx, cam.fy, cam.cx, cam.cy, cam.skew] + [cam.distortion.get(p, 0.0)
                                                                  for p in DISTORTION_PARAMS])


def assert_same_model(a: CameraModel, b: CameraModel, tol=1e-12):
    assert (a.width, a.height) == (b.width, b.height)
    np.testing.assert_allclose(full_params(a), full_params(b), rtol=tol, atol=tol)


def read_fs(path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    return fs


def cv_undistort(uv, K, D):
    """cv2.undistortPoints iterated to convergence, output in pixels of K (OpenCV 4: undistortPointsIter)."""
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    src = uv.reshape(-1, 1, 2).astype(np.float64)
    if hasattr(cv2, "undistortPointsIter"):
        out = cv2.undistortPointsIter(src, K, D, None, K, crit)
    else:
        out = cv2.undistortPoints(src, K, D, None, None, K, crit)
    return out.reshape(-1, 2)


# --------------------------------------------------------------------------------------------
# acceptance a): OpenCV reads the file and projects / undistorts as rigcal does
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [radial_decentering, thin_prism], ids=["radial+decentering", "thin-prism"])
@pytest.mark.parametrize("fmt,suffix", [("opencv", ".yml"), ("opencv-json", ".json")])
def test_opencv_file_read_by_filestorage_projects_and_undistorts_like_rigcal(make, fmt, suffix, tmp_path):
    cam = make()
    path = export_model(single(cam), fmt, tmp_path / f"cam{suffix}")
    fs = read_fs(path)
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients").mat()
    assert (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())) == (1280, 960)
    assert fs.getNode("camera_name").string() == cam.name
    assert D.shape == ((1, 12) if "thinprism2" in cam.terms else (1, 5))
    np.testing.assert_array_equal(K, cam.K)            # shortest repr re-reads to the same doubles
    uv = grid(cam)
    rays = cam.unproject(uv) * np.linspace(0.5, 3.0, len(uv))[:, None]
    cv_uv = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, D)[0].reshape(-1, 2)
    err_project = np.abs(cv_uv - cam.project(rays)).max()
    assert err_project < 1e-6
    err_undistort = np.abs(cv_undistort(uv, K, D) - cam.undistort_points(uv)).max()
    assert err_undistort < 1e-6
    print(f"{fmt} {make.__name__}: projectPoints {err_project:.2e} px, undistortPoints {err_undistort:.2e} px")


@pytest.mark.parametrize("fmt,suffix", [("opencv", ".yaml"), ("opencv-json", ".json")])
def test_opencv_rig_file_holds_every_camera_and_stereo_R_T(fmt, suffix, tmp_path):
    ms = rig()
    path = export_model(ms, fmt, tmp_path / f"rig{suffix}")
    fs = read_fs(path)
    assert int(fs.getNode("camera_count").real()) == 2
    R = fs.getNode("R_1").mat()
    T = fs.getNode("T_1").mat()
    assert T.shape == (3, 1)
    np.testing.assert_allclose(R, T_RIGHT_LEFT[:3, :3], atol=1e-15)
    np.testing.assert_allclose(T.ravel(), T_RIGHT_LEFT[:3, 3], atol=1e-13)
    # OpenCV's stereo convention: points of camera 0 projected into camera 1 with rvec(R), T
    p0 = np.random.default_rng(3).uniform([-300, -200, 800], [300, 200, 2000], (50, 3))
    K1 = fs.getNode("camera_matrix_1").mat()
    D1 = fs.getNode("distortion_coefficients_1").mat()
    cv_uv = cv2.projectPoints(p0, cv2.Rodrigues(R)[0], T, K1, D1)[0].reshape(-1, 2)
    ours = ms.cameras[1].project(p0 @ T_RIGHT_LEFT[:3, :3].T + T_RIGHT_LEFT[:3, 3])
    assert np.abs(cv_uv - ours).max() < 1e-6
    assert fs.getNode("camera_name_0").string() == "left" and fs.getNode("camera_name_1").string() == "right"


def test_opencv_ignores_skew_so_skew_is_refused(tmp_path):
    """The fact behind the refusal: cv2.projectPoints drops K[0,1]."""
    K = np.array([[1000.0, 5.0, 640.0], [0, 1000.0, 480.0], [0, 0, 1]])
    uv = cv2.projectPoints(np.array([[0.1, 0.2, 1.0]]), np.zeros(3), np.zeros(3), K, np.zeros(5))[0].ravel()
    assert uv[0] == pytest.approx(740.0)            # not 741: the skew 5 * 0.2 is ignored
    with pytest.raises(ValueError, match=r"skew 0.3 px: OpenCV's projectPoints and undistortPoints ignore K\[0,1\]"):
        export_model(single(radial_decentering(skew=0.3)), "opencv", tmp_path / "s.yml")


# --------------------------------------------------------------------------------------------
# mrcal, by mrcal itself
# --------------------------------------------------------------------------------------------

def _system_python_has(module: str) -> bool:
    try:
        return subprocess.run([SYSTEM_PYTHON, "-c", f"import {module}"], capture_output=True,
                              timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


needs_mrcal = pytest.mark.skipif(not _system_python_has("mrcal"),
                                 reason="mrcal is not importable by /usr/bin/python3 (Debian package python3-mrcal)")

MRCAL_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import mrcal
    m = mrcal.cameramodel(sys.argv[1])
    p_ref = np.array(json.loads(sys.argv[2]))
    lens, intr = m.intrinsics()
    p_cam = mrcal.transform_point_rt(m.extrinsics_rt_fromref(), p_ref)
    print(json.dumps({"lensmodel": lens, "uv": mrcal.project(p_cam, lens, intr).tolist(),
                      "imagersize": m.imagersize().tolist(), "rt": m.extrinsics_rt_fromref().tolist()}))
""")


def mrcal_project(path, p_ref):
    r = subprocess.run([SYSTEM_PYTHON, "-c", MRCAL_SCRIPT, str(path), json.dumps(np.asarray(p_ref).tolist())],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@needs_mrcal
@pytest.mark.parametrize("which,lensmodel", [(0, "LENSMODEL_OPENCV5"), (1, "LENSMODEL_OPENCV12")])
def test_mrcal_reads_the_model_and_projects_like_rigcal(which, lensmodel, tmp_path):
    ms = rig()
    cam = ms.cameras[which]
    path = export_model(ms, "mrcal", tmp_path / f"{cam.name}.cameramodel", camera=cam.name)
    # points of the reference frame (cam0) seen over the whole image of this camera
    T = ms.T_cam_cam0[which]
    p_cam = cam.unproject(grid(cam)) * np.linspace(500, 3000, len(grid(cam)))[:, None]
    p_ref = (p_cam - T[:3, 3]) @ T[:3, :3]
    got = mrcal_project(path, p_ref)
    assert got["lensmodel"] == lensmodel and got["imagersize"] == [1280, 960]
    err = np.abs(np.array(got["uv"]) - cam.project(p_cam)).max()
    assert err < 1e-6
    print(f"mrcal {lensmodel}: project {err:.2e} px")


def test_mrcal_lens_model_is_the_smallest_that_holds_the_terms(tmp_path):
    for terms, model in [((), "LENSMODEL_PINHOLE"), (("radial3", "radial5"), "LENSMODEL_OPENCV4"),
                         (("radial3", "decentering2"), "LENSMODEL_OPENCV4"),
                         (("radial3", "radial5", "radial7"), "LENSMODEL_OPENCV5"),
                         (("radial3", "thinprism2"), "LENSMODEL_OPENCV12")]:
        cam = default_camera(np.random.default_rng(0), terms=terms)
        text = render_export(single(cam), "mrcal").text
        assert f"'lensmodel':  '{model}'" in text


def test_mrcal_rig_as_one_file_per_camera_round_trips(tmp_path):
    ms = rig()
    paths = [export_model(ms, "mrcal", tmp_path / f"{n}.cameramodel", camera=n) for n in ms.camera_names]
    back = read_cameramodels(paths)
    for a, b in zip(back.cameras, ms.cameras):
        assert_same_model(a, b)
    np.testing.assert_allclose(back.T_cam_cam0[1], T_RIGHT_LEFT, atol=1e-12)


# --------------------------------------------------------------------------------------------
# ROS, by camera_calibration_parsers itself
# --------------------------------------------------------------------------------------------

ROS_SCRIPT = textwrap.dedent("""
    import json, sys
    import camera_calibration_parsers as ccp
    name, info = ccp.readCalibration(sys.argv[1])
    print(json.dumps({"name": name, "K": list(info.K), "D": list(info.D), "model": info.distortion_model,
                      "P": list(info.P), "R": list(info.R), "size": [info.width, info.height]}))
""")


@pytest.mark.skipif(not _system_python_has("camera_calibration_parsers"),
                    reason="ROS camera_calibration_parsers is not importable by /usr/bin/python3 "
                           "(Debian package python3-camera-calibration-parsers)")
def test_ros_camera_calibration_parsers_reads_the_file(tmp_path):
    cam = radial_decentering()
    path = export_model(single(cam), "ros", tmp_path / "left.yaml")
    r = subprocess.run([SYSTEM_PYTHON, "-c", ROS_SCRIPT, str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["name"] == "left" and got["model"] == "plumb_bob" and got["size"] == [1280, 960]
    np.testing.assert_array_equal(np.reshape(got["K"], (3, 3)), cam.K)
    d = cam.distortion
    np.testing.assert_array_equal(got["D"], [d["k1"], d["k2"], d["p1"], d["p2"], d["k3"]])
    np.testing.assert_array_equal(got["R"], np.eye(3).ravel())
    np.testing.assert_array_equal(np.reshape(got["P"], (3, 4)), np.hstack([cam.K, np.zeros((3, 1))]))


# --------------------------------------------------------------------------------------------
# round trips
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("fmt,suffix", [("opencv", ".yml"), ("opencv-json", ".json")])
def test_opencv_rig_round_trip(fmt, suffix, tmp_path):
    ms = rig()
    back = load_models(export_model(ms, fmt, tmp_path / f"rig{suffix}"))
    assert back.format == "opencv" and back.camera_names == ["left", "right"]
    for a, b in zip(back.cameras, ms.cameras):
        assert_same_model(a, b)
        assert a.terms == b.terms
    np.testing.assert_allclose(back.T_cam_cam0[1], T_RIGHT_LEFT, rtol=0, atol=1e-12)


def test_kalibr_rig_round_trip(tmp_path):
    c0 = default_camera(np.random.default_rng(5), terms=("radial3", "radial5", "decentering2"), name="left")
    c1 = default_camera(np.random.default_rng(6), terms=("radial3", "radial5", "decentering2"), name="right")
    c2 = default_camera(np.random.default_rng(7), terms=("radial3", "radial5"), name="upper")
    T2 = transform_from_rt([-0.02, 0.05, 0.01, 10.0, -150.0, 4.0])
    ms = ModelSet([c0, c1, c2], ["left", "right", "upper"], [np.eye(4), T_RIGHT_LEFT, T2])
    path = export_model(ms, "kalibr", tmp_path / "camchain.yaml", length_unit="m")
    import yaml

    raw = yaml.safe_load(path.read_text())
    T_c2_c1 = np.array(raw["cam2"]["T_cn_cnm1"])
    np.testing.assert_allclose(T_c2_c1 @ T_RIGHT_LEFT, T2, atol=1e-12)   # maps cam1 points into cam2
    assert raw["cam1"]["distortion_model"] == "radtan" and raw["cam0"]["resolution"] == [1280, 960]
    back = load_models(path)
    assert back.format == "kalibr" and back.camera_names == ["cam0", "cam1", "cam2"]
    for a, b in zip(back.cameras, ms.cameras):
        assert_same_model(a, b)
    for a, b in zip(back.T_cam_cam0, ms.T_cam_cam0):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


@pytest.mark.parametrize("fmt", ["mrcal", "ros"])
def test_one_camera_formats_round_trip(fmt, tmp_path):
    cam = radial_decentering()
    back = load_models(export_model(single(cam), fmt, tmp_path / ("m.cameramodel" if fmt == "mrcal" else "m.yaml")))
    assert back.format == fmt and len(back.cameras) == 1
    assert_same_model(back.cameras[0], cam)


def test_one_camera_formats_write_the_first_camera_and_say_so(tmp_path):
    notes = []
    export_model(rig(), "ros", tmp_path / "r.yaml", note=notes.append)
    assert "one camera per file" in notes[0] and "'left'" in notes[0] and "choose another" in notes[0]
    assert "--" not in notes[0]                     # the library names no flag; the CLI adds --camera
    assert load_models(tmp_path / "r.yaml").camera_names == ["left"]
    export_model(rig(c1=radial_decentering("right")), "ros", tmp_path / "r2.yaml", camera="right")
    assert load_models(tmp_path / "r2.yaml").camera_names == ["right"]


def test_translation_scale_converts_units(tmp_path):
    path = export_model(rig(c1=radial_decentering("right")), "kalibr", tmp_path / "c.yaml", approximate=True,
                        translation_scale=0.001, warn=lambda m: None)
    back = load_models(path)
    np.testing.assert_allclose(back.T_cam_cam0[1][:3, 3], T_RIGHT_LEFT[:3, 3] * 0.001, atol=1e-15)


# --------------------------------------------------------------------------------------------
# refusals and approximations
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("fmt,make,expect", [
    ("opencv", with_p3, r"decentering4 \(p3 = [-0-9.e]+\) has no OpenCV equivalent"),
    ("mrcal", with_p3, r"decentering4 \(p3 = [-0-9.e]+\) has no mrcal equivalent"),
    ("ros", with_p3, r"decentering4 \(p3 = .*\) has no ROS camera_info \(plumb_bob\) equivalent"),
    ("kalibr", with_p3, r"decentering4 \(p3 = .*\) has no Kalibr \(pinhole-radtan\) equivalent"),
    ("kalibr", radial_decentering, r"radial7 \(k3 = .*\) has no Kalibr"),
    ("kalibr", thin_prism, r"thinprism2 \(s1 = .*, s3 = .*\) has no Kalibr .*thinprism4 \(s2 = .*, s4 = .*\)"),
    ("ros", thin_prism, r"thinprism2 .* has no ROS camera_info"),
    ("mrcal", lambda: radial_decentering(skew=0.3), r"skew 0.3 px: mrcal's intrinsics are fx, fy, cx, cy"),
    ("kalibr", lambda: default_camera(np.random.default_rng(1), skew=0.3), r"skew 0.3 px: Kalibr's pinhole"),
    ("ros", lambda: radial_decentering(skew=0.3), r"skew 0.3 px: ROS's image_geometry and OpenCV ignore K\[0,1\]"),
])
def test_inexpressible_models_are_refused_with_what_and_approximated_on_request(fmt, make, expect, tmp_path):
    cam = make()
    out = tmp_path / "out.txt"
    with pytest.raises(ValueError, match=expect) as e:
        export_model(single(cam), fmt, out)
    assert "approximate=True" in str(e.value) and "--" not in str(e.value) and "\n" not in str(e.value)
    assert e.value.option == "approximate"          # the CLI turns it into the --approximate hint
    assert not out.exists()
    messages = []
    export_model(single(cam), fmt, out, approximate=True, warn=messages.append)
    assert len(messages) == 1 and "max error" in messages[0]
    reported = float(messages[0].split("max error ")[1].split(" px")[0])
    back = load_models(out).cameras[0]
    actual, _ = projection_error(cam, back)
    assert actual == pytest.approx(reported, rel=6e-3, abs=1e-9)   # the warning tells the truth
    assert actual < 1.0                                            # and the refit is close


def test_refit_beats_dropping_and_approximations_warn_by_default(tmp_path):
    cam = radial_decentering()
    with pytest.warns(ApproximationWarning, match=r"max error .* px.*dropping the terms without a refit: max"):
        export_model(single(cam), "kalibr", tmp_path / "k.yaml", approximate=True)
    ex = render_export(single(cam), "kalibr", approximate=True)
    a = ex.approximations[0]
    assert a.max_error < 0.2 * a.max_error_dropped
    assert set(a.refitted) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"}
    # the message gives the fitted values, which are the written model's
    assert all(f"{k} = " in a.message() for k in a.refitted)
    written = load_models(tmp_path / "k.yaml").cameras[0]
    for k in a.refitted:
        assert a.values[k] == pytest.approx(written.params[written.param_names.index(k)], rel=1e-12, abs=1e-15)


def test_a_refit_that_does_not_help_says_so():
    from rigcal.io.exporters import Approximation

    a = Approximation("left", "kalibr", ["k3 (k3 = 0.01) has no Kalibr equivalent"], (), 0.4, 0.1, 0.4)
    assert "did not improve on dropping the terms" in a.message() and "max error 0.4 px" in a.message()


def test_skew_only_refit_keeps_the_camera_terms_and_costs_about_skew_times_y(tmp_path):
    cam = default_camera(np.random.default_rng(2), terms=("radial3", "radial5"), skew=0.3)
    ex = render_export(single(cam), "opencv", approximate=True)
    a = ex.approximations[0]
    assert set(a.refitted) == {"fx", "fy", "cx", "cy", "k1", "k2"}
    y_max = np.abs(cam.normalised_from_pixels(grid(cam))[:, 1]).max()
    assert 0.3 * y_max * 0.3 < a.max_error <= a.max_error_dropped <= 0.3 * y_max * 1.01
    assert "skew 0.3 px" in a.message()


def test_zero_coefficients_of_inexpressible_terms_are_no_loss(tmp_path):
    cam = with_p3()
    cam.distortion["p3"] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = load_models(export_model(single(cam), "opencv", tmp_path / "o.yml")).cameras[0]
    assert_same_model(back, cam)


def test_unknown_format_and_camera_are_value_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown format 'matlab'; the formats are opencv, opencv-json, mrcal"):
        export_model(rig(), "matlab", tmp_path / "x")
    with pytest.raises(ValueError, match="no camera 'middle'; the cameras are left, right"):
        export_model(rig(), "opencv", tmp_path / "x", camera="middle")
    (tmp_path / "exists.yml").write_text("keep")
    with pytest.raises(FileExistsError):
        export_model(rig(), "opencv", tmp_path / "exists.yml")
    assert (tmp_path / "exists.yml").read_text() == "keep"


# --------------------------------------------------------------------------------------------
# importing OpenCV's sample files (both key styles) and the other formats' files
# --------------------------------------------------------------------------------------------

STEREO_INTRINSICS = """\
%YAML:1.0
M1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 5.3480326845051309e+02, 0., 3.3568643204394891e+02, 0.,
       5.3480326845051309e+02, 2.4066183054066337e+02, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 2.9589439552724328e-01, -1.0354662043042675e+00, 0., 0., 0. ]
M2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 5.3480326845051309e+02, 0., 3.3455744527912015e+02, 0.,
       5.3480326845051309e+02, 2.4205324573376600e+02, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -1.6916358306948096e-01, -1.1214173641213163e-01, 0., 0., 0. ]
"""

STEREO_EXTRINSICS = """\
%YAML:1.0
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.9975845371004044e-01, 5.2938494283307069e-03,
       -2.1330949820826878e-02, -4.9128856224858469e-03,
       9.9982900822837358e-01, 1.7831974581694999e-02,
       2.1421738783223637e-02, -1.7722785458418426e-02,
       9.9961340000689046e-01 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -3.3385592402281312e+00, 4.8752483458271627e-02,
       -1.0571660148009640e-01 ]
R1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
"""

CALIBRATION_SAMPLE = """\
%YAML:1.0
---
calibration_time: "Thu 01 Jan 2026 10:00:00 CET"
nframes: 13
image_width: 640
image_height: 480
board_width: 9
board_height: 6
square_size: 2.5000000372529030e-02
aspectRatio: 1.
flags: 2
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 5.3591573396163199e+02, 0., 3.4228315473308373e+02, 0.,
       5.3591573396163199e+02, 2.3557082909788173e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -2.6637260909660682e-01, -3.8588898922304653e-02,
       1.7831947042852964e-03, -2.8122100441115472e-04,
       2.3839153080878486e-01 ]
avg_reprojection_error: 3.9259098975581364e-01
per_view_reprojection_errors: !!opencv-matrix
   rows: 2
   cols: 1
   dt: f
   data: [ 1.92965463e-01, 1.18204820e+00 ]
"""


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_import_calibration_sample_style(tmp_path):
    ms = load_models(write(tmp_path, "out_camera_data.yml", CALIBRATION_SAMPLE))
    cam = ms.cameras[0]
    assert ms.format == "opencv" and (cam.width, cam.height) == (640, 480)
    assert (cam.fx, cam.cx, cam.cy) == (535.91573396163199, 342.28315473308373, 235.57082909788173)
    assert cam.terms == ("radial3", "radial5", "radial7", "decentering2")
    assert cam.distortion["k3"] == 0.23839153080878486 and cam.distortion["p2"] == -0.00028122100441115472
    # the bundled file OpenCV's calibration sample wrote reads the same way
    ref = load_models(DATA / "left_intrinsics.yml").cameras[0]
    assert_same_model(ref, cam, tol=0)


def test_import_stereo_sample_style(tmp_path):
    intr = write(tmp_path, "intrinsics.yml", STEREO_INTRINSICS)
    extr = write(tmp_path, "extrinsics.yml", STEREO_EXTRINSICS)
    with pytest.raises(FormatError, match=r"intrinsics.yml: the file has no image size .*image_size"):
        load_models(intr)
    with pytest.raises(FormatError, match="without R and T: pass the stereo_calib sample's extrinsics.yml"):
        load_models(intr, image_size=(640, 480))
    ms = load_models(intr, image_size=(640, 480), extrinsics=extr)
    assert ms.camera_names == ["left", "right"]
    left, right = ms.cameras
    assert left.terms == ("radial3", "radial5") and left.distortion == {"k1": 0.29589439552724328,
                                                                        "k2": -1.0354662043042675}
    assert right.cx == 334.55744527912015 and (right.width, right.height) == (640, 480)
    np.testing.assert_allclose(ms.T_cam_cam0[1][:3, 3], [-3.3385592402281312, 0.048752483458271627,
                                                         -0.10571660148009640])
    # R and T in the same file work too; the bundled sample file needs the extrinsics
    both = write(tmp_path, "both.yml", STEREO_INTRINSICS + "\n".join(STEREO_EXTRINSICS.splitlines()[1:]) + "\n")
    np.testing.assert_array_equal(load_models(both, image_size=(640, 480)).T_cam_cam0[1], ms.T_cam_cam0[1])
    assert len(load_models(DATA / "intrinsics.yml", image_size=(640, 480), extrinsics=extr).cameras) == 2


def test_import_K_D_style_and_opencv5_header(tmp_path):
    text = ("%YAML 1.2\n---\nimage_width: 800\nimage_height: 600\nK: !!opencv-matrix\n   rows: 3\n   cols: 3\n"
            "   dt: d\n   data: [ 700., 0., 400., 0., 701., 300., 0., 0., 1. ]\n"
            "D: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n   data: [ -0.1, 1e-2, 0., 2.0e-4 ]\n")
    cam = load_models(write(tmp_path, "kd.yml", text)).cameras[0]
    assert cam.terms == ("radial3", "radial5", "decentering2")
    assert (cam.fx, cam.fy, cam.distortion["k2"], cam.distortion["p2"]) == (700.0, 701.0, 0.01, 2e-4)


@pytest.mark.parametrize("suffix", [".yml", ".json"])
def test_import_files_written_by_cv2_filestorage(suffix, tmp_path):
    cam = thin_prism()
    path = tmp_path / f"cv{suffix}"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", cam.width)
    fs.write("image_height", cam.height)
    fs.write("camera_matrix", cam.K)
    d = cam.distortion
    fs.write("distortion_coefficients", np.array([[d["k1"], d["k2"], d["p1"], d["p2"], 0.0, 0.0, 0.0, 0.0,
                                                   d["s1"], d["s2"], d["s3"], d["s4"], 0.0, 0.0]]))
    fs.release()
    assert_same_model(load_models(path).cameras[0], cam)


def test_import_ros_message_style(tmp_path):
    text = ("height: 480\nwidth: 640\ndistortion_model: plumb_bob\nD: [-0.2, 0.05, 0.001, -0.002, 0.0]\n"
            "K: [500.0, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0]\n"
            "R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n")
    ms = load_models(write(tmp_path, "info.yaml", text))
    assert ms.format == "ros" and ms.cameras[0].terms == ("radial3", "radial5", "decentering2")


@pytest.mark.parametrize("name,text,expect", [
    ("bad.yml", "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                "   data: [ 1., 0., 2., 0., 1., 2., 0., 0. ]\nimage_width: 4\nimage_height: 4\n",
     r"bad.yml:3: camera_matrix: 8 data values for a 3x3 matrix"),
    ("syntax.yml", "%YAML:1.0\n---\nimage_width: 4\n  image_height: [1, 2\n", r"syntax.yml:4: not valid YAML"),
    ("dup.yml", "%YAML:1.0\n---\nimage_width: 4\nimage_width: 5\n", r"dup.yml:4: key 'image_width' appears twice"),
    ("rational.yml", "%YAML:1.0\n---\nimage_width: 4\nimage_height: 4\ncamera_matrix: !!opencv-matrix\n"
                     "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 2., 0., 1., 2., 0., 0., 1. ]\n"
                     "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 14\n   dt: d\n"
                     "   data: [ 0., 0., 0., 0., 0., 0.5, 0., 0., 0., 0., 0., 0., 0.1, 0. ]\n",
     r"rational.yml:10: distortion_coefficients: the tilted-sensor model \(tauX 0.1, .*\) has no rigcal equivalent"),
    ("nan.json", '{ "image_width": 4, "image_height": 4, "camera_matrix": { "type_id": "opencv-matrix", "rows": 3,'
                 ' "cols": 3, "dt": "d", "data": [ 1, 0, 2, 0, 1, 2, 0, 0, NaN ] } }',
     r"nan.json: camera_matrix.data\[8\]: NaN is not a finite number"),
    ("spline.cameramodel", "{ 'lensmodel': 'LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=30_Ny=18_fov_x_deg=100',\n"
                           "  'intrinsics': [1, 2], 'extrinsics': [0, 0, 0, 0, 0, 0], 'imagersize': [4, 4] }\n",
     r"spline.cameramodel:2: LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=30_Ny=18_fov_x_deg=100 has 1084 intrinsics "
     r"\(fx, fy, cx, cy \+ 2 x 30 x 18 control points\), found 2"),
    ("spline2.cameramodel", "{ 'lensmodel': 'LENSMODEL_SPLINED_STEREOGRAPHIC_order=2_Nx=4_Ny=3_fov_x_deg=100',\n"
                            "  'intrinsics': [1, 2], 'extrinsics': [0, 0, 0, 0, 0, 0], 'imagersize': [4, 4] }\n",
     r"spline2.cameramodel:1: .* rigcal's splined model is cubic \(order=3\), this one has order 2"),
    ("short.cameramodel", "# comment\n{ 'lensmodel': 'LENSMODEL_OPENCV4',\n  'intrinsics': [1, 2, 3],\n"
                          "  'extrinsics': [0, 0, 0, 0, 0, 0], 'imagersize': [4, 4] }\n",
     r"short.cameramodel:3: LENSMODEL_OPENCV4 has 8 intrinsics .* found 3"),
    ("syntax.cameramodel", "{ 'lensmodel': 'LENSMODEL_OPENCV4',\n  'intrinsics': [1, 2,, 3],\n}\n",
     r"syntax.cameramodel:2: not a mrcal camera model"),
    ("code.cameramodel", "{ 'lensmodel': __import__('os').getcwd() }\n", r"code.cameramodel:1: not a mrcal camera model: only literals"),
    ("omni.yaml", "cam0:\n  camera_model: omni\n  intrinsics: [1, 2, 3, 4]\n  distortion_model: radtan\n"
                  "  distortion_coeffs: [0, 0, 0, 0]\n  resolution: [4, 4]\n",
     r"omni.yaml:3: cam0: omni intrinsics are \[xi, fu, fv, pu, pv\], found 4 values"),
    ("ds.yaml", "cam0:\n  camera_model: ds\n  intrinsics: [1, 2, 3, 4, 5, 6]\n  distortion_model: none\n"
                "  distortion_coeffs: []\n  resolution: [4, 4]\n",
     r"ds.yaml:2: cam0: camera model 'ds' has no rigcal equivalent"),
    ("equi.yaml", "cam0:\n  camera_model: pinhole\n  intrinsics: [1, 2, 3, 4]\n  distortion_model: equidistant\n"
                  "  distortion_coeffs: [0, 0, 0, 0, 0]\n  resolution: [4, 4]\n",
     r"equi.yaml:5: cam0: equidistant has 4 coefficients \[k1, k2, k3, k4\], found 5"),
    ("fov.yaml", "cam0:\n  camera_model: pinhole\n  intrinsics: [1, 2, 3, 4]\n  distortion_model: fov\n"
                 "  distortion_coeffs: [0.1]\n  resolution: [4, 4]\n",
     r"fov.yaml:4: cam0: distortion model 'fov' has no rigcal equivalent"),
    ("chain.yaml", "cam0:\n  camera_model: pinhole\n  intrinsics: [1, 2, 3, 4]\n  distortion_model: radtan\n"
                   "  distortion_coeffs: [0, 0, 0, 0]\n  resolution: [4, 4]\ncam1:\n  camera_model: pinhole\n"
                   "  intrinsics: [1, 2, 3, 4]\n  distortion_model: radtan\n  distortion_coeffs: [0, 0, 0, 0]\n"
                   "  resolution: [4, 4]\n  T_cn_cnm1:\n  - [2, 0, 0, 0]\n  - [0, 1, 0, 0]\n  - [0, 0, 1, 0]\n"
                   "  - [0, 0, 0, 1]\n",
     r"chain.yaml:13: cam1: T_cn_cnm1: not a proper rotation matrix"),
    ("fisheye.yaml", "image_width: 4\nimage_height: 4\ncamera_name: c\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                     "  data: [1, 0, 2, 0, 1, 2, 0, 0, 1]\ndistortion_model: fov\n"
                     "distortion_coefficients:\n  rows: 1\n  cols: 1\n  data: [0.1]\n",
     r"fisheye.yaml:8: distortion model 'fov' has no rigcal equivalent"),
    ("equidistant.yaml", "image_width: 4\nimage_height: 4\ncamera_name: c\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                         "  data: [1, 0, 2, 0, 1, 2, 0, 0, 1]\ndistortion_model: equidistant\n"
                         "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n",
     r"equidistant.yaml:9: equidistant has 4 coefficients, found 5"),
    ("other.yaml", "a: 1\nb: [2, 3]\n", r"other.yaml: not a camera model file rigcal knows"),
    ("empty.yml", "  \n", r"empty.yml: the file is empty"),
    ("cal.json", '{"format": "rigcal.calibration", "version": 1}', r"cal.json: not a readable rigcal calibration"),
])
def test_malformed_files_give_one_line_with_file_and_line(name, text, expect, tmp_path):
    with pytest.raises(FormatError, match=expect) as e:
        load_models(write(tmp_path, name, text))
    assert "\n" not in str(e.value)


def test_missing_file(tmp_path):
    with pytest.raises(FormatError, match="no such file"):
        load_models(tmp_path / "nothing.yml")


# --------------------------------------------------------------------------------------------
# the CLI
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
    from rigcal.simulate import simulate_scene

    ds, _ = simulate_scene(n_stations=8, n_cameras=2, pixel_sigma=0.2, seed=3)
    cal = calibrate_stage1(ds, Stage1Options(reject=False))
    return cal.save_json(tmp_path_factory.mktemp("cal") / "cal.json")


@pytest.mark.parametrize("fmt,name", [("opencv", "o.yml"), ("opencv-json", "o.json"), ("mrcal", "m.cameramodel"),
                                      ("kalibr", "camchain.yaml"), ("ros", "left.yaml")])
def test_cli_exports_a_saved_calibration_in_every_format(cli, calibration, fmt, name, tmp_path):
    from rigcal.result import Calibration

    # a library calibration records no length unit: Kalibr (metres) needs it said
    unit = ["--length-unit", "mm"] if fmt == "kalibr" else []
    r = cli("export", calibration, "--format", fmt, "--out", tmp_path / name, *unit)
    assert r.exit_code == 0, r.output
    assert f"wrote {tmp_path / name}" in r.stdout
    cal = Calibration.load_json(calibration)
    back = load_models(tmp_path / name)
    for a, b in zip(back.cameras, cal.cameras):
        assert_same_model(a, b)
    if fmt in ("mrcal", "ros"):
        assert "one camera per file" in r.stdout
    else:
        assert len(back.cameras) == 2
        scale = 1e-3 if fmt == "kalibr" else 1.0
        np.testing.assert_allclose(back.T_cam_cam0[1][:3, :3], cal.T_cam_cam0[1][:3, :3], atol=1e-12)
        np.testing.assert_allclose(back.T_cam_cam0[1][:3, 3], scale * cal.T_cam_cam0[1][:3, 3], atol=1e-12)
    if fmt == "kalibr":
        assert "cam_overlaps: [1]" in (tmp_path / name).read_text()


@pytest.fixture(scope="module")
def calibration_p3(tmp_path_factory):
    """A saved one-camera calibration that estimated p3 (decentering4)."""
    from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
    from rigcal.simulate import simulate_scene

    terms = ("radial3", "radial5", "decentering2", "decentering4")
    ds, _ = simulate_scene(n_stations=8, terms=terms, pixel_sigma=0.2, seed=5)
    cal = calibrate_stage1(ds, Stage1Options(terms=terms, reject=False))
    return cal.save_json(tmp_path_factory.mktemp("cal") / "p3.json")


def test_cli_camera_option(cli, calibration, tmp_path):
    r = cli("export", calibration, "--format", "ros", "--out", tmp_path / "r.yaml", "--camera", "right")
    assert r.exit_code == 0 and "one camera per file" not in r.stdout
    assert load_models(tmp_path / "r.yaml").camera_names == ["right"]
    r = cli("export", calibration, "--format", "opencv", "--out", tmp_path / "one.yml", "--camera", "1")
    assert r.exit_code == 0
    assert read_fs(tmp_path / "one.yml").getNode("camera_name").string() == "right"


def test_cli_refuses_p3_and_approximates_on_request(cli, calibration_p3, tmp_path):
    out = tmp_path / "a.yml"
    r = cli("export", calibration_p3, "--format", "opencv", "--out", out)
    assert r.exit_code == 2 and "decentering4 (p3 = " in r.stderr and "has no OpenCV equivalent" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()
    # the command line names its flag, not the library's keyword
    assert "--approximate refits" in r.stderr and "approximate=True" not in r.stderr
    r = cli("export", calibration_p3, "--format", "opencv", "--out", out, "--approximate")
    assert r.exit_code == 0, r.output
    assert "warning:" in r.stderr and "max error" in r.stderr and out.exists()


@pytest.mark.parametrize("args,expect", [
    (["--format", "matlab"], "unknown format 'matlab'; the formats are opencv, opencv-json, mrcal, kalibr, ros"),
    (["--format", "opencv", "--camera", "middle"], "no camera 'middle'; the cameras are left, right"),
])
def test_cli_bad_options_exit_2_with_one_line(cli, calibration, args, expect, tmp_path):
    r = cli("export", calibration, "--out", tmp_path / "x.yml", *args)
    assert r.exit_code == 2
    assert expect in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.yml").exists()


def test_cli_refuses_to_overwrite(cli, calibration, tmp_path):
    out = tmp_path / "o.yml"
    out.write_text("precious")
    r = cli("export", calibration, "--format", "opencv", "--out", out)
    assert r.exit_code == 2 and "exists (use --overwrite to replace it)" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and out.read_text() == "precious"
    r = cli("export", calibration, "--format", "opencv", "--out", out, "--overwrite")
    assert r.exit_code == 0 and out.read_text().startswith("%YAML:1.0")


def test_cli_unreadable_input_exits_2(cli, tmp_path):
    bad = write(tmp_path, "bad.yml", "%YAML:1.0\n---\nimage_width: [1\n")
    r = cli("export", bad, "--format", "opencv", "--out", tmp_path / "o.yml")
    assert r.exit_code == 2 and "bad.yml:" in r.stderr and len(r.stderr.strip().splitlines()) == 1
