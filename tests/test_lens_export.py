"""Exporters of the lens models beyond callab (issue 17, deliver 5, acceptance d): the files are read
back by the other tool (cv2.FileStorage + cv2.fisheye / cv2.projectPoints; mrcal where installed) and
project the same pixels as rigcal to 1e-6 px; rigcal reads its own files back exactly; what a format
cannot hold is refused with the reason."""

import numpy as np
import pytest

from rigcal.camera import CameraModel
from rigcal.errors import InputError
from rigcal.io.exporters import export_model
from rigcal.io.importers import load_models
from rigcal.result import ModelSet

cv2 = pytest.importorskip("cv2")

KB4 = CameraModel(1280, 1024, 322.5, 323.1, 642.6, 509.2, 0.0, None,
                  {"k1": -0.012, "k2": 0.003, "k3": -0.0008, "k4": 0.0001}, "fish", model="kb4")
RATIONAL = CameraModel(1280, 960, 1400.0, 1407.0, 641.3, 478.9, 0.0, None,
                       {"k1": -0.31, "k2": 0.12, "k3": -0.01, "k4": 0.05, "k5": 0.02, "k6": -0.004,
                        "p1": 1.1e-3, "p2": -0.8e-3}, "wide", model="rational")
OMNI = CameraModel(1280, 1024, 600.0, 601.0, 640.0, 512.0, 0.0, None,
                   {"xi": 1.5, "k1": -0.1, "k2": 0.02, "p1": 3e-4, "p2": -2e-4}, "omni", model="omni")


def single(cam):
    return ModelSet(cameras=[cam], camera_names=[cam.name], T_cam_cam0=[np.eye(4)])


def points(max_deg, n=500, seed=5):
    rng = np.random.default_rng(seed)
    theta = np.radians(rng.uniform(0, max_deg, n))
    phi = rng.uniform(-np.pi, np.pi, n)
    d = np.c_[np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
    return d * rng.uniform(0.5, 5.0, n)[:, None]


def file_storage(path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients").mat().ravel()
    kind = fs.getNode("distortion_model").string()
    fs.release()
    return K, D, kind


@pytest.mark.parametrize("fmt,suffix", [("opencv", "yml"), ("opencv-json", "json")])
def test_kb4_to_opencv_is_read_by_file_storage_and_cv2_fisheye(fmt, suffix, tmp_path):
    path = export_model(single(KB4), fmt, tmp_path / f"fish.{suffix}")
    K, D, kind = file_storage(path)
    assert kind == "fisheye" and D.shape == (4,)
    p = points(89.0)
    uv, _ = cv2.fisheye.projectPoints(p[:, None, :], np.zeros(3), np.zeros(3), K, D)
    assert np.abs(uv[:, 0] - KB4.project(p)).max() < 1e-6
    back = load_models(path).cameras[0]
    assert back.model == "kb4" and np.array_equal(back.params, KB4.params)


@pytest.mark.parametrize("fmt,suffix", [("opencv", "yml"), ("opencv-json", "json")])
def test_rational_to_opencv_is_read_by_file_storage_and_cv2_project_points(fmt, suffix, tmp_path):
    path = export_model(single(RATIONAL), fmt, tmp_path / f"wide.{suffix}")
    K, D, _ = file_storage(path)
    assert D.shape == (8,)
    p = points(30.0)
    uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), K, D)
    assert np.abs(uv[:, 0] - RATIONAL.project(p)).max() < 1e-6
    back = load_models(path).cameras[0]
    assert back.model == "rational" and np.array_equal(back.params, RATIONAL.params)


def test_kb4_to_kalibr_and_ros_projects_like_cv2_fisheye(tmp_path):
    """Kalibr's pinhole-equi and ROS's equidistant hold cv2.fisheye's coefficients: the values written
    (read by rigcal's reader) put into cv2.fisheye project rigcal's pixels."""
    p = points(89.0)
    for fmt in ("kalibr", "ros"):
        path = export_model(single(KB4), fmt, tmp_path / f"fish.{fmt}.yaml")
        text = path.read_text()
        assert ("distortion_model: equidistant" in text) and ("camera_model: pinhole" in text or fmt == "ros")
        back = load_models(path).cameras[0]
        assert back.model == "kb4" and np.array_equal(back.params, KB4.params)
        D = np.array([back.distortion[f"k{i}"] for i in range(1, 5)])
        uv, _ = cv2.fisheye.projectPoints(p[:, None, :], np.zeros(3), np.zeros(3), back.K, D)
        assert np.abs(uv[:, 0] - KB4.project(p)).max() < 1e-6


def test_omni_to_kalibr_round_trips_and_matches_cv2_omnidir_where_present(tmp_path):
    path = export_model(single(OMNI), "kalibr", tmp_path / "omni.yaml")
    text = path.read_text()
    assert "camera_model: omni" in text and "intrinsics: [ 1.5, 600.0, 601.0, 640.0, 512.0 ]" in text
    back = load_models(path).cameras[0]
    assert back.model == "omni" and np.array_equal(back.params, OMNI.params)
    if not hasattr(cv2, "omnidir"):
        pytest.skip("cv2.omnidir is in opencv-contrib only (not in opencv-python-headless): Kalibr's file "
                    "checked by rigcal's reader; with opencv-contrib-python-headless on PYTHONPATH this checks it "
                    "against cv2.omnidir.projectPoints (docs/lens-models.md)")
    p = points(95.0)
    D = np.array([[OMNI.distortion[k] for k in ("k1", "k2", "p1", "p2")]])
    uv, _ = cv2.omnidir.projectPoints(p[:, None, :], np.zeros(3), np.zeros(3), OMNI.K, OMNI.distortion["xi"], D)
    assert np.abs(uv[:, 0] - OMNI.project(p)).max() < 1e-6


def test_rational_to_mrcal_and_ros_round_trips(tmp_path):
    for fmt, suffix in (("mrcal", "cameramodel"), ("ros", "yaml")):
        path = export_model(single(RATIONAL), fmt, tmp_path / f"wide.{suffix}")
        back = load_models(path).cameras[0]
        assert back.model == "rational" and np.array_equal(back.params, RATIONAL.params)
    assert "LENSMODEL_OPENCV8" in (tmp_path / "wide.cameramodel").read_text()
    assert "distortion_model: rational_polynomial" in (tmp_path / "wide.yaml").read_text()


@pytest.mark.parametrize("cam,fmt,message", [
    (KB4, "mrcal", r"the kb4 lens model has no mrcal equivalent \(mrcal holds the models callab, rational, splined\)"),
    (OMNI, "opencv", r"the omni lens model has no OpenCV equivalent"),
    (OMNI, "ros", r"the omni lens model has no ROS camera_info equivalent"),
    (RATIONAL, "kalibr", r"the rational lens model has no Kalibr equivalent"),
])
def test_a_model_the_format_has_not_is_refused_with_the_reason(cam, fmt, message, tmp_path):
    with pytest.raises(InputError, match=message):
        export_model(single(cam), fmt, tmp_path / "x.yaml")
    assert not (tmp_path / "x.yaml").exists()


def test_skew_of_a_fisheye_is_refused(tmp_path):
    import dataclasses
    with pytest.raises(InputError, match=r"skew 0.5 px of its kb4 model cannot be written to OpenCV"):
        export_model(single(dataclasses.replace(KB4, skew=0.5)), "opencv", tmp_path / "x.yml")


SYSTEM_PYTHON = "/usr/bin/python3"
MRCAL_PROJECT = """
import json, sys
import numpy as np
import mrcal
m = mrcal.cameramodel(sys.argv[1])
lens, intr = m.intrinsics()
print(json.dumps({"lensmodel": lens, "uv": mrcal.project(np.array(json.loads(sys.stdin.read())), lens, intr).tolist()}))
"""


def _system_mrcal() -> bool:
    import subprocess
    try:
        return subprocess.run([SYSTEM_PYTHON, "-c", "import mrcal"], capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def splined_camera():
    from rigcal.camera import lens_model
    lens = lens_model("splined:11x9:200")
    c = np.random.default_rng(3).normal(0.0, 0.01, len(lens.params_order))
    return CameraModel(1280, 1024, 300.0, 301.0, 640.0, 512.0, 0.0, None, dict(zip(lens.params_order, c)), "spl",
                       model="splined:11x9:200")


def test_splined_to_mrcal_round_trips(tmp_path):
    cam = splined_camera()
    path = export_model(single(cam), "mrcal", tmp_path / "spl.cameramodel")
    assert "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=11_Ny=9_fov_x_deg=200" in path.read_text()
    back = load_models(path).cameras[0]
    assert back.model == "splined" and back.lens_config == cam.lens_config
    assert np.array_equal(back.params, cam.params)


@pytest.mark.skipif(not _system_mrcal(), reason="mrcal is not importable by /usr/bin/python3 (python3-mrcal)")
def test_mrcal_projects_rigcals_splined_model_like_rigcal(tmp_path):
    import json
    import subprocess
    cam = splined_camera()
    path = export_model(single(cam), "mrcal", tmp_path / "spl.cameramodel")
    p = points(95.0)
    uv = cam.project(p)
    ok = np.isfinite(uv).all(1)
    r = subprocess.run([SYSTEM_PYTHON, "-c", MRCAL_PROJECT, str(path)], input=json.dumps(p[ok].tolist()),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["lensmodel"].startswith("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3")
    assert ok.sum() > 300 and np.abs(np.array(got["uv"]) - uv[ok]).max() < 1e-6


def test_a_rational_calibration_reads_back_whatever_its_conditioning(tmp_path):
    # the rational model's k1..k6 are strongly correlated: the inverse of its normal matrix was
    # symmetric only to 5e-5 relative, and the reader refused the file as "not symmetric"
    from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
    from rigcal.result import Calibration
    from rigcal.simulate import simulate_scene
    ds, _ = simulate_scene(n_stations=15, seed=5)
    cal = calibrate_stage1(ds, Stage1Options(model="rational"))
    C = cal.covariance.matrix
    assert np.array_equal(C, C.T)
    back = Calibration.load_json(cal.save_json(tmp_path / "rational.json"))
    assert back.cameras[0].model == "rational" and np.array_equal(back.covariance.matrix, C)
