"""`rigcal calibrate --handeye` and `rigcal handeye`: contract, outputs and clear errors."""

import json

import numpy as np
import pytest

from rigcal.geometry import invert_transform, pose_error
from rigcal.io.par import read_par
from rigcal.io.poses import RobotPoses, write_poses_csv
from rigcal.simulate import simulate_scene, write_scene


def test_calibrate_handeye_writes_rc_tc_and_the_json(robot_scene, cli, tmp_path):
    folder, _, truth = robot_scene
    r = cli("calibrate", folder, "--handeye", "--solver", "lm", "--out", tmp_path / "c.json", "--par", tmp_path / "c.par")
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
def test_handeye_command_runs_every_method_on_a_saved_calibration(robot_scene, robot_scene_stage1, cli, tmp_path,
                                                                  method):
    _, _, truth = robot_scene
    r = cli("handeye", robot_scene_stage1, "--method", method, "--out", tmp_path / "he.json")
    assert r.exit_code == 0, r.output
    he = json.loads((tmp_path / "he.json").read_text())["handeye"]
    ang, dist = pose_error(np.array(he["T_tcp_cam0"]), truth.T_tcp_cam0)
    # closed forms report no std: bounds a few times the optimal method's std on this scene
    assert he["method"] == method and np.rad2deg(ang) < 0.5 and dist < 5.0


def test_poses_file_replaces_the_pts_readings(robot_scene, cli, tmp_path):
    folder, ds, truth = robot_scene
    # the poses file holds the TRUE poses: the hand-eye result must then be nearer the truth
    poses = RobotPoses([s.name for s in ds.stations], truth.T_world_tcp_true, "truth")
    write_poses_csv(tmp_path / "poses.csv", poses)
    r = cli("calibrate", folder, "--poses", tmp_path / "poses.csv", "--solver", "lm", "--out", tmp_path / "c.json")
    assert r.exit_code == 0, r.output
    he = json.loads((tmp_path / "c.json").read_text())["handeye"]
    assert he["stage3"]["translation_error_rms"] < 0.1       # camera-level errors only


def test_eye_to_hand_from_the_cli(cli, tmp_path):
    ds, truth = simulate_scene(n_stations=12, robot=True, eye_to_hand=True, tcp_sigma_mm=0.3, tcp_sigma_deg=0.03,
                               seed=22)
    write_scene(tmp_path / "s", ds, truth)
    r = cli("calibrate", tmp_path / "s", "--handeye", "--eye-to-hand", "--solver", "lm", "--out", tmp_path / "c.json",
            "--par", tmp_path / "c.par")
    assert r.exit_code == 0, r.output
    he = json.loads((tmp_path / "c.json").read_text())["handeye"]
    ang, dist = pose_error(np.array(he["T_world_cam0"]), truth.T_world_cam0)
    assert he["setup"] == "eye-to-hand" and np.rad2deg(ang) < 0.2 and dist < 3.0
    assert "Rc=" not in (tmp_path / "c.par").read_text()          # a fixed camera has no camleft->TCP


def test_bad_hand_eye_input_exits_2_with_the_reason(robot_scene, cli, tmp_path):
    folder, ds, _ = robot_scene
    r = cli("calibrate", folder, "--handeye", "--method", "magic")
    assert r.exit_code == 2 and "unknown hand-eye method" in r.output
    bad = tmp_path / "bad.csv"
    bad.write_text("station, x, y, z, qw, qx, qy, qz\nshot0, 1, 2, 3, 1, 0, 0\n")
    r = cli("calibrate", folder, "--poses", bad)
    assert r.exit_code == 2 and "bad.csv:2:" in r.output
    other = tmp_path / "other.csv"
    write_poses_csv(other, RobotPoses(["a", "b", "c"], [np.eye(4)] * 3, "x"))
    r = cli("calibrate", folder, "--poses", other)
    assert r.exit_code == 2 and "none of the calibration's stations" in r.output
    r = cli("handeye", tmp_path / "missing.json")
    assert r.exit_code == 2 and "no such file" in r.output


def test_no_robot_poses_is_refused(no_robot_scene, cli):
    r = cli("calibrate", no_robot_scene[0], "--handeye")
    assert r.exit_code == 2 and "no robot poses" in r.output.replace("\n", " ")


def test_wrong_setup_is_flagged_implausible_exit_1(robot_scene_stage1, cli):
    r = cli("handeye", robot_scene_stage1, "--eye-to-hand", "--solver", "lm")   # the scene is eye-in-hand
    assert r.exit_code == 1 and "implausible robot errors" in r.output


def test_partial_poses_file_is_reported_and_stage1_kept_when_stage2_fails(robot_scene, cli, tmp_path):
    folder, ds, truth = robot_scene
    few = RobotPoses([s.name for s in ds.stations[:5]] + ["extra"], truth.T_world_tcp_measured[:5] + [np.eye(4)], "x")
    write_poses_csv(tmp_path / "few.csv", few)
    r = cli("calibrate", folder, "--poses", tmp_path / "few.csv", "--solver", "lm")
    assert r.exit_code == 0, r.output
    text = r.output.replace("\n", " ")
    assert "5 of 12 stations have a robot pose" in text and "match no station: extra" in text
    # a hand-eye failure after a good Stage 1: the Stage 1 result is still written
    two = RobotPoses([s.name for s in ds.stations[:2]], truth.T_world_tcp_measured[:2], "x")
    write_poses_csv(tmp_path / "two.csv", two)
    r = cli("calibrate", folder, "--poses", tmp_path / "two.csv", "--out", tmp_path / "s1.json")
    assert r.exit_code == 2 and "at least 3 stations" in r.output.replace("\n", " ")
    assert json.loads((tmp_path / "s1.json").read_text())["handeye"] is None


def test_hand_eye_inputs_checked_before_any_work(robot_scene, cli, tmp_path):
    folder, _, _ = robot_scene
    for args, msg in [(["--handeye", "--pose-units", "km"], "--pose-units must be m or mm"),
                      (["--handeye", "--angle-units", "grad"], "--angle-units must be deg or rad"),
                      (["--poses", tmp_path / "missing.csv"], "no such file or folder"),
                      (["--handeye", "--out", tmp_path / "no" / "c.json"], "no such folder")]:
        r = cli("calibrate", folder, *args)
        assert r.exit_code == 2 and msg in r.output.replace("\n", " "), (args, r.output)
    (tmp_path / "list.json").write_text("[1, 2]")
    r = cli("handeye", tmp_path / "list.json")
    assert r.exit_code == 2 and "not a readable rigcal calibration" in r.output
    r = cli("handeye", tmp_path)
    assert r.exit_code == 2 and "is a folder" in r.output
