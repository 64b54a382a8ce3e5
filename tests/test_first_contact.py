"""What a user of OpenCV, mrcal or Kalibr takes for granted, driven through the CLI on the bundled images.

The fix flags hold what OpenCV's flags hold; ``--intrinsic-guess`` and ``--fix-intrinsics`` take any
model file; ``undistort`` uses each image's own camera (pixel for pixel as cv2.undistort); exports to a
format with a fixed unit convert; the OpenCV YAML carries the calibration sample's keys and E, F as
cv2.stereoCalibrate gives them; ``triangulate`` and ``diff`` take any model file.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigcal.data import opencv_left_right_path
from rigcal.io import read_pts_folder
from rigcal.io.importers import load_models
from rigcal.result import Calibration

DATA = opencv_left_right_path()
PATTERN = ["--pattern", "chessboard:9x6:30"]
LEFT = ["--camera", "left=left*.jpg"]
GLOBS = ["--camera", "left=left*.jpg", "--camera", "right=right*.jpg"]
# OpenCV's 5-coefficient model: what cv2.stereoCalibrate and cv2.undistort take as they are
OPENCV5 = ["--distortion", "radial3,radial5,decentering2"]


@pytest.fixture(scope="module")
def stereo_pts(cli, tmp_path_factory) -> Path:
    """The 13 bundled stereo pairs detected into .pts files."""
    out = tmp_path_factory.mktemp("first_contact") / "pts"
    r = cli("detect", DATA, *PATTERN, *GLOBS, "--out", out, "--workers", "1")
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def stereo_json(cli, stereo_pts) -> Path:
    """``rigcal calibrate`` of the bundled stereo pairs with OpenCV's 5 coefficients (lengths in mm)."""
    out = stereo_pts.parent / "stereo.json"
    r = cli("calibrate", stereo_pts, *OPENCV5, "--out", out)
    assert r.exit_code == 0, r.output
    return out


def _left(cli, tmp_path, *flags) -> Calibration:
    out = tmp_path / "left.json"
    r = cli("calibrate", DATA, *PATTERN, *LEFT, *OPENCV5, "--out", out, "--overwrite", *flags)
    assert r.exit_code == 0, r.output
    return Calibration.load_json(out)


def _values(cam) -> dict[str, float]:
    return dict(zip(cam.param_names, cam.params.tolist()))


# ---------------------------------------------------------------- 1. fix flags, guesses, fixed intrinsics

def test_fix_principal_point_holds_the_image_centre_or_the_given_point(cli, tmp_path):
    cam = _left(cli, tmp_path, "--fix-principal-point").cameras[0]
    assert (cam.cx, cam.cy) == (319.5, 239.5)                        # (W - 1) / 2, (H - 1) / 2 exactly
    cam = _left(cli, tmp_path, "--fix-principal-point", "--principal-point", "left=322.25,241").cameras[0]
    assert (cam.cx, cam.cy) == (322.25, 241.0)


def test_fix_aspect_ratio_holds_fx_equal_to_fy_or_the_given_ratio(cli, tmp_path):
    free = _left(cli, tmp_path).cameras[0]
    assert free.fx != free.fy
    cam = _left(cli, tmp_path, "--fix-aspect-ratio").cameras[0]
    assert cam.fx == cam.fy
    cam = _left(cli, tmp_path, "--fix-aspect-ratio", "--aspect-ratio", "1.01").cameras[0]
    assert cam.fx / cam.fy == pytest.approx(1.01, rel=1e-14)


def test_an_intrinsic_guess_from_opencvs_sample_calibration_converges_to_the_same_result(cli, tmp_path):
    free = _left(cli, tmp_path)
    guessed = _left(cli, tmp_path, "--intrinsic-guess", DATA / "reference" / "left_intrinsics.yml")
    std = free.camera_std(0)
    for k in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"):
        a, b = _values(free.cameras[0])[k], _values(guessed.cameras[0])[k]
        assert abs(a - b) < 1e-3 * std[k], (k, a, b, std[k])
    assert guessed.provenance["intrinsic_guess"].endswith("left_intrinsics.yml")


def test_fix_intrinsics_holds_the_files_cameras_and_solves_the_rig(cli, stereo_pts, stereo_json, tmp_path):
    ref = Calibration.load_json(stereo_json)
    out = tmp_path / "rig.json"
    r = cli("calibrate", stereo_pts, "--fix-intrinsics", stereo_json, "--out", out)
    assert r.exit_code == 0, r.output
    rig = Calibration.load_json(out)
    for a, b in zip(ref.cameras, rig.cameras):
        assert _values(a) == _values(b) and a.terms == b.terms
    assert all(v == 0 for v in rig.camera_std(0).values())          # held: no uncertainty of their own
    # the same ML problem with the intrinsics at their optimum: the same rig
    np.testing.assert_allclose(rig.T_cam_cam0[1], ref.T_cam_cam0[1], atol=1e-6)


def test_a_guess_file_of_other_images_is_refused_with_the_reason(cli, tmp_path, stereo_json):
    bad = tmp_path / "small.yml"
    ms = load_models(stereo_json)
    cam = ms.cameras[0]
    text = (stereo_json.parent / "x").with_suffix(".yml")
    r = cli("export", stereo_json, "--format", "opencv", "--out", text, "--camera", "left", "--overwrite")
    assert r.exit_code == 0, r.output
    bad.write_text(text.read_text().replace(f"image_width: {cam.width}", "image_width: 800"))
    r = cli("calibrate", DATA, *PATTERN, *LEFT, "--intrinsic-guess", bad, "--out", tmp_path / "o.json")
    assert r.exit_code != 0
    assert "800x480" in r.output and "640x480" in r.output


# ---------------------------------------------------------------- 2. undistort: each image with its own camera

def test_undistort_uses_each_images_own_camera_pixel_for_pixel_as_cv2(cli, stereo_json, tmp_path):
    # lossless copies, so that the written images are compared before any encoding
    src = tmp_path / "png"
    src.mkdir()
    for f in sorted(DATA.glob("*0[1-3].jpg")):
        cv2.imwrite(str(src / (f.stem + ".png")), cv2.imread(str(f), cv2.IMREAD_UNCHANGED))
    out = tmp_path / "und"
    r = cli("undistort", stereo_json, src, "--camera", "left=left*", "--camera", "right=right*", "--out", out)
    assert r.exit_code == 0, r.output
    yml = tmp_path / "stereo.yml"
    assert cli("export", stereo_json, "--format", "opencv", "--out", yml).exit_code == 0
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    fu = cv2.FileStorage(str(out / "undistorted.yml"), cv2.FILE_STORAGE_READ)
    K = {i: fs.getNode(f"camera_matrix_{i}").mat() for i in (0, 1)}
    D = {i: fs.getNode(f"distortion_coefficients_{i}").mat() for i in (0, 1)}
    K_new = {i: fu.getNode(f"camera_matrix_{i}").mat() for i in (0, 1)}
    assert fu.getNode("camera_name_1").string() == "right"
    for i, side in enumerate(("left", "right")):
        for f in sorted(src.glob(f"{side}*.png")):
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            got = cv2.imread(str(out / f.name), cv2.IMREAD_UNCHANGED).astype(int)
            want = cv2.undistort(img, K[i], D[i], None, K_new[i]).astype(int)
            assert np.abs(got - want)[5:-5, 5:-5].max() <= 1, f.name
            other = cv2.undistort(img, K[1 - i], D[1 - i], None, K_new[1 - i]).astype(int)
            assert np.abs(got - other)[5:-5, 5:-5].mean() > 5, f.name     # clearly not the other camera's


def test_undistort_refuses_an_image_whose_camera_cannot_be_told(cli, stereo_json, tmp_path):
    src = tmp_path / "imgs"
    src.mkdir()
    for name in ("left01.jpg", "right01.jpg"):
        (src / name).write_bytes((DATA / name).read_bytes())
    (src / "centre01.jpg").write_bytes((DATA / "left01.jpg").read_bytes())
    r = cli("undistort", stereo_json, src, "--camera", "left=left*", "--camera", "right=right*",
            "--out", tmp_path / "und")
    assert r.exit_code != 0
    assert "centre01.jpg" in r.output
    r = cli("undistort", stereo_json, src, "--out", tmp_path / "und2")       # no grouping, 2 cameras
    assert r.exit_code != 0 and "--camera" in r.output


# ---------------------------------------------------------------- 3. exports convert the length unit

def test_the_kalibr_camchain_has_the_baseline_in_metres(cli, stereo_json, tmp_path):
    out = tmp_path / "camchain.yaml"
    r = cli("export", stereo_json, "--format", "kalibr", "--out", out)
    assert r.exit_code == 0, r.output
    text = out.read_text()
    rows = re.search(r"T_cn_cnm1:\s*\n((?:\s*- \[.*\]\s*\n){4})", text).group(1)
    T = np.array([[float(x) for x in row.strip()[3:-1].split(",")] for row in rows.strip().splitlines()])
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(0.0998, abs=0.0003)


def test_an_export_to_metres_from_a_file_without_a_unit_needs_it(cli, stereo_json, tmp_path):
    yml = tmp_path / "stereo.yml"
    assert cli("export", stereo_json, "--format", "opencv", "--out", yml).exit_code == 0
    r = cli("export", yml, "--format", "kalibr", "--out", tmp_path / "k.yaml")
    assert r.exit_code != 0 and "--translation-scale" in r.output and "--length-unit" in r.output
    assert not (tmp_path / "k.yaml").exists()
    for flags in (["--length-unit", "mm"], ["--translation-scale", "0.001"]):
        out = tmp_path / f"k{flags[0]}.yaml"
        r = cli("export", yml, "--format", "kalibr", "--out", out, *flags)
        assert r.exit_code == 0, r.output
        assert "- [1.0, 0.0, 0.0, -99" not in out.read_text()
        assert "-0.099" in out.read_text()


# ---------------------------------------------------------------- 4. compare-methods on inliers, as the README runs it

def test_compare_methods_held_out_errors_leave_the_gross_outliers_out(rigcal_process, tmp_path):
    sim = rigcal_process("simulate", "sim/", "--cameras", "2", "--stations", "20", "--outliers", "0.02",
                         cwd=tmp_path)
    assert sim.returncode == 0, sim.stderr
    assert (tmp_path / "sim" / "sensor.toml").is_file()
    r = rigcal_process("compare-methods", "sim/", "--sensor", "sim/sensor.toml", "--holdout", "0.2",
                       "--out", "cm.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    methods = {m["method"]: m for m in json.loads((tmp_path / "cm.json").read_text())["methods"]}
    zhang = methods["zhang"]
    assert zhang["holdout_excluded"] > 0
    assert zhang["holdout_rms_px"] < 2 * 0.3 * np.sqrt(2)                # the simulator's 0.3 px per axis
    assert zhang["holdout_rms_px"] < methods["tsai"]["holdout_rms_px"]


# ---------------------------------------------------------------- 5. OpenCV's files

def test_the_opencv_yaml_carries_the_calibration_samples_keys(cli, stereo_pts, stereo_json, tmp_path):
    yml = tmp_path / "left.yml"
    assert cli("export", stereo_json, "--format", "opencv", "--camera", "left", "--out", yml).exit_code == 0
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    cal = Calibration.load_json(stereo_json)
    assert (fs.getNode("board_width").real(), fs.getNode("board_height").real()) == (9, 6)
    assert fs.getNode("square_size").real() == 30
    assert fs.getNode("nframes").real() == 13
    per_view = fs.getNode("per_view_reprojection_errors").mat().ravel()
    ext = fs.getNode("extrinsic_parameters").mat()
    assert per_view.shape == (13,) and ext.shape == (13, 6)
    # the extrinsics project the board onto the detections with the per-view errors written
    ds = read_pts_folder(stereo_pts)
    K, D = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    # (on the points the calibration kept: rigcal's figures, as its summary's, are of the inliers)
    obs = cal.observations
    sq = []
    for j, st in enumerate(ds.stations):
        v = st.views[0]
        kept = cal.inlier[(obs.station == j) & (obs.camera == 0)]
        assert kept.sum() > 40
        uv, _ = cv2.projectPoints(np.ascontiguousarray(v.object_points, float), ext[j, :3].copy(), ext[j, 3:].copy(), K, D)
        e = np.sum((uv.reshape(-1, 2) - v.image_points) ** 2, axis=1)[kept]
        assert np.sqrt(e.mean()) == pytest.approx(per_view[j], rel=1e-3, abs=1e-4)
        sq.append(e)
    assert np.sqrt(np.concatenate(sq).mean()) == pytest.approx(fs.getNode("avg_reprojection_error").real(), rel=1e-3)


def test_the_rig_yaml_has_E_and_F_as_cv2_stereo_calibrate_gives_them(cli, stereo_pts, stereo_json, tmp_path):
    yml = tmp_path / "stereo.yml"
    assert cli("export", stereo_json, "--format", "opencv", "--out", yml).exit_code == 0
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    K = [fs.getNode(f"camera_matrix_{i}").mat() for i in (0, 1)]
    D = [fs.getNode(f"distortion_coefficients_{i}").mat() for i in (0, 1)]
    E, F = fs.getNode("E_1").mat(), fs.getNode("F_1").mat()
    ds = read_pts_folder(stereo_pts)
    obj = [s.views[0].object_points.astype(np.float32) for s in ds.stations]
    uv0 = [s.views[0].image_points.astype(np.float32) for s in ds.stations]
    uv1 = [s.views[1].image_points.astype(np.float32) for s in ds.stations]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    *_, R_cv, T_cv, E_cv, F_cv = cv2.stereoCalibrate(obj, uv0, uv1, K[0], D[0], K[1], D[1], (640, 480),
                                                     flags=cv2.CALIB_FIX_INTRINSIC, criteria=crit)
    np.testing.assert_allclose(E, E_cv, atol=2e-3 * np.abs(E_cv).max())
    np.testing.assert_allclose(F / F[2, 2], F_cv / F_cv[2, 2], rtol=0, atol=2e-3 * np.abs(F_cv / F_cv[2, 2]).max())
    # the epipolar constraint holds on the detections, undistorted: x1^T F x0 = 0 to a fraction of a pixel
    und = [cv2.undistortPoints(np.vstack(u).reshape(-1, 1, 2).astype(float), K[i], D[i], P=K[i]).reshape(-1, 2)
           for i, u in ((0, uv0), (1, uv1))]
    x0 = np.column_stack([und[0], np.ones(len(und[0]))])
    x1 = np.column_stack([und[1], np.ones(len(und[1]))])
    line = x0 @ F.T
    d = np.abs(np.sum(x1 * line, axis=1)) / np.hypot(line[:, 0], line[:, 1])
    assert np.median(d) < 0.5


# ---------------------------------------------------------------- 6. any model file, everywhere

def test_triangulate_takes_an_opencv_rig_file(cli, stereo_json, stereo_pts, tmp_path):
    yml = tmp_path / "stereo.yml"
    assert cli("export", stereo_json, "--format", "opencv", "--out", yml).exit_code == 0
    ds = read_pts_folder(stereo_pts)
    st = ds.stations[0]
    obs = tmp_path / "obs.csv"
    rows = ["point,camera,u,v"] + [f"{p},{name},{float(u)!r},{float(v)!r}" for c, name in enumerate(("left", "right"))
                                   for p, (u, v) in zip(st.views[c].point_ids, st.views[c].image_points)]
    obs.write_text("\n".join(rows) + "\n")
    r = cli("triangulate", yml, obs, "--out", tmp_path / "p.csv")
    assert r.exit_code != 0 and "--pixel-sigma" in r.output                # a model file has no noise figure
    r = cli("triangulate", yml, obs, "--pixel-sigma", "0.2", "--out", tmp_path / "p.csv")
    assert r.exit_code == 0, r.output
    pts = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1)
    ref = tmp_path / "ref.csv"
    assert cli("triangulate", stereo_json, obs, "--out", ref).exit_code == 0
    np.testing.assert_allclose(pts[:, 1:4], np.loadtxt(ref, delimiter=",", skiprows=1)[:, 1:4], atol=1e-6)
    # neighbouring board corners are 30 mm apart
    xyz = pts[:, 1:4]
    assert np.linalg.norm(xyz[1] - xyz[0]) == pytest.approx(30.0, abs=0.3)


def test_diff_reads_simulates_truth(cli, no_robot_scene, tmp_path):
    folder = no_robot_scene[0]
    out = tmp_path / "c.json"
    assert cli("calibrate", folder, "--distortion", "radial3,radial5", "--out", out).exit_code == 0
    r = cli("diff", folder / "truth.json", out)
    assert r.exit_code == 0, r.output
    assert "RMS" in r.output
    models = load_models(folder / "truth.json")
    assert models.cameras[0].fx == pytest.approx(no_robot_scene[2].cameras[0].fx)
