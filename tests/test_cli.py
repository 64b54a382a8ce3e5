"""The rigcal command end to end: simulate -> calibrate -> outputs, exit codes, one-line errors."""

import json
from pathlib import Path

import numpy as np
import pytest

from rigcal.io.par import read_par
from rigcal.result import Calibration

FIXTURE = Path(__file__).parent / "data" / "callab_manual_example.pts"

# every test here starts the rigcal command as a separate process (~0.75 s of start-up each)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scene(rigcal_process, tmp_path_factory):
    d = tmp_path_factory.mktemp("scene")
    r = rigcal_process("simulate", d / "pts", "--cameras", "2", "--stations", "12", "--outliers", "0.02", "--seed", "4")
    assert r.returncode == 0, r.stderr
    return d / "pts"


def test_calibrate_writes_every_output_and_they_agree(rigcal_process, scene, tmp_path):
    out, par, m = tmp_path / "r.json", tmp_path / "r.par", tmp_path / "r.m"
    r = rigcal_process("calibrate", scene, "--out", out, "--par", par, "--matlab", m)
    assert r.returncode == 0, r.stderr
    for word in ("fx", "cy", "k2", "RMS residual", "Rig extrinsics", "Dropped outliers", "converged"):
        assert word in r.stdout
    cal = Calibration.load_json(out)
    assert cal.camera_names == ["left", "right"] and cal.solver.converged
    assert len(cal.dropped) > 0
    back = read_par(par)
    for a, b in zip(back.cameras, cal.cameras):
        np.testing.assert_allclose(a.params, b.params, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(back.T_cam1_cam0, cal.T_cam_cam0[1], atol=1e-9)
    assert "fc_left" in m.read_text() and "om = " in m.read_text()


def test_existing_outputs_are_not_overwritten_without_asking(rigcal_process, scene, tmp_path):
    out = tmp_path / "r.json"
    out.write_text("precious")
    r = rigcal_process("calibrate", scene, "--out", out)
    assert r.returncode == 2 and "exists" in r.stderr and "--overwrite" in r.stderr
    assert out.read_text() == "precious"
    r = rigcal_process("calibrate", scene, "--out", out, "--overwrite")
    assert r.returncode == 0
    assert json.loads(out.read_text())["format"] == "rigcal.calibration"


def test_no_reject_keeps_all_points(rigcal_process, scene, tmp_path):
    r = rigcal_process("calibrate", scene, "--no-reject", "--out", tmp_path / "r.json")
    assert r.returncode == 0
    assert Calibration.load_json(tmp_path / "r.json").dropped == []


@pytest.mark.parametrize("edit, line", [
    (lambda t: t.replace("           6\n# GRID", "           7\n# GRID", 1), 11),   # wrong count
    (lambda t: t.replace("156.207", "15x6.207"), 15),                            # non-numeric
    (lambda t: t.replace("147.325", "nan"), 16),                                 # NaN
    # missing world->TCP line: the error names the line found in its place
    (lambda t: t.replace("     -158.537      5.19935     -54.5185      350.358      50.6219      325.064\n", ""), 7),
])
def test_malformed_file_gives_one_line_and_writes_nothing(rigcal_process, scene, tmp_path, edit, line):
    bad = tmp_path / "pts"
    bad.mkdir()
    for f in scene.glob("*.pts"):
        (bad / f.name).write_text(f.read_text())
    target = bad / "shot3.pts"
    target.write_text(edit(FIXTURE.read_text()))
    out = tmp_path / "r.json"
    r = rigcal_process("calibrate", bad, "--out", out)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert f"shot3.pts:{line}:" in lines[0]
    assert "Traceback" not in r.stderr and not out.exists()


def test_station_with_other_camera_count_is_named(rigcal_process, scene, tmp_path):
    bad = tmp_path / "pts"
    bad.mkdir()
    for f in scene.glob("*.pts"):
        (bad / f.name).write_text(f.read_text())
    text = FIXTURE.read_text()
    (bad / "shot5.pts").write_text(text[:text.index("#\n# RIGHT CAMERA")])
    r = rigcal_process("calibrate", bad)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "shot5.pts" in r.stderr and "cameras" in r.stderr


def test_bad_options_and_missing_input_are_bad_input(rigcal_process, scene, tmp_path):
    r = rigcal_process("calibrate", scene, "--distortion", "radial3,fisheye")
    assert r.returncode == 2 and "unknown distortion term" in r.stderr
    r = rigcal_process("calibrate", tmp_path / "nothing-here")
    assert r.returncode == 2 and "nothing-here" in r.stderr and "Traceback" not in r.stderr


def test_iteration_limit_is_a_visible_failure(rigcal_process, scene, tmp_path):
    r = rigcal_process("calibrate", scene, "--max-iterations", "1", "--no-reject")
    assert r.returncode == 1
    assert "max iterations" in r.stdout and "WARNING" in r.stdout


def test_simulated_demo_runs_and_writes_its_outputs(rigcal_process, tmp_path):
    r = rigcal_process("demo", "--simulated", "--out-dir", tmp_path / "demo")
    assert r.returncode == 0, r.stderr
    assert "Error against the simulated truth" in r.stdout
    assert "injected outliers dropped, 0 good point(s) dropped" in r.stdout
    for name in ("result.json", "demo.par", "demo.m", "pts/truth.json"):
        assert (tmp_path / "demo" / name).exists()


def test_demo_calibrates_the_bundled_real_images(rigcal_process, tmp_path):
    r = rigcal_process("demo", "--out-dir", tmp_path / "demo")
    assert r.returncode == 0, r.stderr
    assert "detected the board in 13 of 13 left images" in r.stdout
    assert "detected the board in 13 of 13 right images" in r.stdout
    for words in ("Left camera against the reference results", "Stereo baseline against Bouguet"):
        assert words in r.stdout
    for name in ("left.json", "stereo.json", "stereo.par", "stereo.m", "detections/shot0.pts"):
        assert (tmp_path / "demo" / name).exists()
    stereo = Calibration.load_json(tmp_path / "demo" / "stereo.json")
    baseline = np.linalg.norm(stereo.T_cam_cam0[1][:3, 3])
    assert abs(baseline - 99.808) / 99.808 < 0.01      # Bouguet's published |T| (mm)
