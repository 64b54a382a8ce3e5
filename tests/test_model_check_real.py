"""The model check and ``--distortion auto`` on real data (issue 25 a, e): the ROS-Industrial dot grid, the
bundled OpenCV stereo set, the ChArUco robot set and caliscope's four webcams.  The sets in ../shared/data
are skipped, saying so, where that folder is absent (``RIGCAL_SHARED_DATA`` names another)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import pytest

from rigcal.analysis.model_check import check_model
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.dataset import Dataset, Station, View
from rigcal.pipeline.jobs import calibrate_images

pytestmark = pytest.mark.slow          # detection of real images and several calibrations

SHARED = Path(os.environ.get("RIGCAL_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
REFERENCE_TERMS = ("radial3", "radial5", "radial7", "decentering2")


def shared(name: str) -> Path:
    folder = SHARED / name
    if not folder.exists():
        pytest.skip(f"real data set {folder} not found (shared data absent; set RIGCAL_SHARED_DATA)")
    return folder


@pytest.fixture(scope="module")
def dot_grid() -> Dataset:
    folder = shared("ic_handeye_circlegrid_10x10")
    _, report = calibrate_images([folder / "images"], "circles:10x10:25.4", Stage1Options(terms=("radial3",)),
                                 workers=1, progress=False)
    return report.dataset


def test_auto_takes_decentering_on_the_dot_grid_and_agrees_with_the_reference_model(dot_grid):
    auto = calibrate_stage1(dot_grid, Stage1Options(terms="auto"))
    ref = calibrate_stage1(dot_grid, Stage1Options(terms=REFERENCE_TERMS))
    assert "decentering2" in auto.cameras[0].terms
    sa, sr = auto.camera_std(0), ref.camera_std(0)
    for k in ("cx", "cy"):
        assert abs(getattr(auto.cameras[0], k) - getattr(ref.cameras[0], k)) < 3 * np.hypot(sa[k], sr[k]), k
    # the data do not support any model of the family: said, with the reasons
    assert not check_model(auto).adequate


def test_the_default_two_radial_terms_on_the_dot_grid_warn_of_decentering(dot_grid):
    check = check_model(calibrate_stage1(dot_grid, Stage1Options(terms=("radial3", "radial5"))))
    assert check.cameras[0].missing[0] == "decentering2"
    line = check.warnings()[0]
    assert "the model misses decentering2" in line and "cy would move by" in line


def test_the_bundled_stereo_set_calibrates_with_auto():
    from rigcal.data import opencv_left_right_path
    cal, _ = calibrate_images([opencv_left_right_path()], "chessboard:9x6:30", Stage1Options(terms="auto"),
                              {"left": "left*.jpg", "right": "right*.jpg"}, workers=1, progress=False)
    assert cal.solver.converged and cal.rms < 0.3
    for cam in cal.cameras:
        assert {"radial3", "radial5"} <= set(cam.terms)
        assert 520 < cam.fx < 550 and 300 < cam.cx < 360 and 210 < cam.cy < 270    # Bouguet's toolbox: 533, 342, 235


def test_the_charuco_robot_set_calibrates_with_auto():
    folder = shared("ic_handeye_charuco_static_cam")
    cal, _ = calibrate_images([folder / "images"], "charuco:5x7:36.195:18.256:DICT_6X6_250",
                              Stage1Options(terms="auto"), workers=1, progress=False)
    assert cal.solver.converged and cal.rms < 1.0
    assert cal.settings["terms_chosen_by"] == "auto"


def _caliscope_camera(folder: Path, cam_id: int) -> Dataset:
    """One camera's intrinsic-session ChArUco corners of caliscope's set (board coordinates in metres)."""
    rows = {}
    with open(folder / "intrinsic" / "CHARUCO" / "xy_CHARUCO.csv", newline="") as f:
        for r in csv.DictReader(f):
            if int(r["cam_id"]) == cam_id:
                rows.setdefault(int(r["sync_index"]), []).append(
                    (int(r["keypoint_id"]), float(r["obj_loc_x"]) * 1000, float(r["obj_loc_y"]) * 1000,
                     float(r["img_loc_x"]), float(r["img_loc_y"])))
    stations = []
    for sync, pts in sorted(rows.items()):
        if len(pts) < 6:
            continue
        a = np.array(pts)
        stations.append(Station([View(np.c_[a[:, 1:3], np.zeros(len(a))], a[:, 3:5], (1280, 720),
                                      a[:, 0].astype(np.int64))], None, f"sync{sync}"))
    return Dataset(stations, [f"cam{cam_id}"])


def test_caliscope_webcams_calibrate_with_auto_near_caliscope():
    folder = shared("caliscope_4cam_charuco")
    import tomllib
    ref = tomllib.loads((folder / "reference" / "camera_array.toml").read_text())["cameras"]
    for cam_id in range(4):
        cal = calibrate_stage1(_caliscope_camera(folder, cam_id), Stage1Options(terms="auto"))
        assert cal.solver.converged
        fx_ref = ref[str(cam_id)]["matrix"][0][0]
        # 12-corner boards: fx is known to 1-4 %; caliscope's own fit (OpenCV's five coefficients) agrees
        # within 4 of rigcal's sigma or 5 %
        tol = max(0.05 * fx_ref, 4 * cal.camera_std(0)["fx"])
        assert abs(cal.cameras[0].fx - fx_ref) < tol, (cam_id, cal.cameras[0].fx, fx_ref, tol)
