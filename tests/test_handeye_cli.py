"""`rigcal calibrate --handeye` and `rigcal handeye`: contract, outputs and clear errors."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from rigcal.cli.app import app
from rigcal.geometry import invert_transform, pose_error
from rigcal.io.par import read_par
from rigcal.io.poses import RobotPoses, write_poses_csv
from rigcal.simulate import simulate_scene, write_scene

runner = CliRunner()


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robot")
    ds, truth = simulate_scene(n_stations=12, robot=True, tcp_sigma_mm=0.3, tcp_sigma_deg=0.03, seed=21)
    write_scene(folder, ds, truth)
    return folder, ds, truth


def run(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_calibrate_handeye_writes_rc_tc_and_the_json(scene, tmp_path):
    folder, _, truth = scene
    r = run("calibrate", folder, "--handeye", "--solver", "lm", "--out", tmp_path / "c.json", "--par", tmp_path / "c.par")
    assert r.exit_code == 0, r.output
    assert "Hand-eye (eye-in-hand, method optimal)" in r.output and "Stage 3" in r.output
    par = read_par(tmp_path / "c.par")
    he = json.loads((tmp_path / "c.json").read_text())["handeye"]
    ang, dist = pose_error(par.T_cam0_tcp, invert_transform(truth.T_tcp_cam0))
    s = he["std"]
    assert ang < 4 * np.linalg.norm([s["X.rx"], s["X.ry"], s["X.rz"]])     # within the reported uncertainty
    assert dist < 4 * np.linalg.norm([s["X.tx"], s["X.ty"], s["X.tz"]])
    assert he["method"] == "optimal" and he["solver"]["converged"] and he["solver"]["ratio_converged"]
    assert len(he["stage3"]["stations"]) == 12 and set(he["std"]) >= {"X.rx", "Z.tz"}


@pytest.mark.parametrize("method", ["tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li", "reprojection"])
def test_handeye_command_runs_every_method_on_a_saved_calibration(scene, tmp_path, method):
    folder, _, truth = scene
    assert run("calibrate", folder, "--out", tmp_path / "s1.json").exit_code == 0
    r = run("handeye", tmp_path / "s1.json", "--method", method, "--out", tmp_path / "he.json")
    assert r.exit_code == 0, r.output
    he = json.loads((tmp_path / "he.json").read_text())["handeye"]
    ang, dist = pose_error(np.array(he["T_tcp_cam0"]), truth.T_tcp_cam0)
    # closed forms report no std: bounds a few times the optimal method's std on this scene
    assert he["method"] == method and np.rad2deg(ang) < 0.5 and dist < 5.0


def test_poses_file_replaces_the_pts_readings(scene, tmp_path):
    folder, ds, truth = scene
    # the poses file holds the TRUE poses: the hand-eye result must then be nearer the truth
    poses = RobotPoses([s.name for s in ds.stations], truth.T_world_tcp_true, "truth")
    write_poses_csv(tmp_path / "poses.csv", poses)
    r = run("calibrate", folder, "--poses", tmp_path / "poses.csv", "--solver", "lm", "--out", tmp_path / "c.json")
    assert r.exit_code == 0, r.output
    he = json.loads((tmp_path / "c.json").read_text())["handeye"]
    assert he["stage3"]["translation_error_rms"] < 0.1       # camera-level errors only


def test_eye_to_hand_from_the_cli(tmp_path):
    ds, truth = simulate_scene(n_stations=12, robot=True, eye_to_hand=True, tcp_sigma_mm=0.3, tcp_sigma_deg=0.03,
                               seed=22)
    write_scene(tmp_path / "s", ds, truth)
    r = run("calibrate", tmp_path / "s", "--handeye", "--eye-to-hand", "--solver", "lm", "--out", tmp_path / "c.json",
            "--par", tmp_path / "c.par")
    assert r.exit_code == 0, r.output
    he = json.loads((tmp_path / "c.json").read_text())["handeye"]
    ang, dist = pose_error(np.array(he["T_world_cam0"]), truth.T_world_cam0)
    assert he["setup"] == "eye-to-hand" and np.rad2deg(ang) < 0.2 and dist < 3.0
    assert "Rc=" not in (tmp_path / "c.par").read_text()          # a fixed camera has no camleft->TCP


def test_bad_hand_eye_input_exits_2_with_the_reason(scene, tmp_path):
    folder, ds, _ = scene
    r = run("calibrate", folder, "--handeye", "--method", "magic")
    assert r.exit_code == 2 and "unknown hand-eye method" in r.output
    bad = tmp_path / "bad.csv"
    bad.write_text("station, x, y, z, qw, qx, qy, qz\nshot0, 1, 2, 3, 1, 0, 0\n")
    r = run("calibrate", folder, "--poses", bad)
    assert r.exit_code == 2 and "bad.csv:2:" in r.output
    other = tmp_path / "other.csv"
    write_poses_csv(other, RobotPoses(["a", "b", "c"], [np.eye(4)] * 3, "x"))
    r = run("calibrate", folder, "--poses", other)
    assert r.exit_code == 2 and "none of the calibration's stations" in r.output
    r = run("handeye", tmp_path / "missing.json")
    assert r.exit_code == 2 and "no such file" in r.output


def test_no_robot_poses_is_refused(tmp_path):
    ds, truth = simulate_scene(n_stations=8, seed=3)
    write_scene(tmp_path / "s", ds, truth)
    r = run("calibrate", tmp_path / "s", "--handeye")
    assert r.exit_code == 2 and "no robot poses" in r.output.replace("\n", " ")


def test_wrong_setup_is_flagged_implausible_exit_1(scene, tmp_path):
    folder, _, _ = scene
    assert run("calibrate", folder, "--out", tmp_path / "s1.json").exit_code == 0
    r = run("handeye", tmp_path / "s1.json", "--eye-to-hand", "--solver", "lm")   # the scene is eye-in-hand
    assert r.exit_code == 1 and "implausible robot errors" in r.output


def test_partial_poses_file_is_reported_and_stage1_kept_when_stage2_fails(scene, tmp_path):
    folder, ds, truth = scene
    few = RobotPoses([s.name for s in ds.stations[:5]] + ["extra"], truth.T_world_tcp_measured[:5] + [np.eye(4)], "x")
    write_poses_csv(tmp_path / "few.csv", few)
    r = run("calibrate", folder, "--poses", tmp_path / "few.csv", "--solver", "lm")
    assert r.exit_code == 0, r.output
    text = r.output.replace("\n", " ")
    assert "5 of 12 stations have a robot pose" in text and "match no station: extra" in text
    # a hand-eye failure after a good Stage 1: the Stage 1 result is still written
    two = RobotPoses([s.name for s in ds.stations[:2]], truth.T_world_tcp_measured[:2], "x")
    write_poses_csv(tmp_path / "two.csv", two)
    r = run("calibrate", folder, "--poses", tmp_path / "two.csv", "--out", tmp_path / "s1.json")
    assert r.exit_code == 2 and "at least 3 stations" in r.output.replace("\n", " ")
    assert json.loads((tmp_path / "s1.json").read_text())["handeye"] is None


def test_hand_eye_inputs_checked_before_any_work(scene, tmp_path):
    folder, _, _ = scene
    for args, msg in [(["--handeye", "--pose-units", "km"], "--pose-units must be m or mm"),
                      (["--handeye", "--angle-units", "grad"], "--angle-units must be deg or rad"),
                      (["--poses", tmp_path / "missing.csv"], "no such file or folder"),
                      (["--handeye", "--out", tmp_path / "no" / "c.json"], "no such folder")]:
        r = run("calibrate", folder, *args)
        assert r.exit_code == 2 and msg in r.output.replace("\n", " "), (args, r.output)
    (tmp_path / "list.json").write_text("[1, 2]")
    r = run("handeye", tmp_path / "list.json")
    assert r.exit_code == 2 and "not a readable rigcal calibration" in r.output
    r = run("handeye", tmp_path)
    assert r.exit_code == 2 and "is a folder" in r.output
