"""The pristine inputs every corpus case starts from: valid files of every kind rigcal reads.

``build_base(folder)`` writes (names relative to ``folder``):

* ``sim/shot0..4.pts``: a simulated camera, 5 stations of a 10x7 board, with robot readings;
* ``rig/shot0..3.pts``: a simulated stereo rig, 4 stations;
* ``cal.json``: the calibration of ``sim`` (rigcal JSON, with covariance and observations);
* ``cal.par``, ``cal.m``: the same as HH .par and Bouguet .m;
* ``o.yml``, ``o.json``, ``m.cameramodel``, ``k.yaml``, ``r.yaml``: its camera exported to OpenCV
  YAML/JSON, mrcal, Kalibr and ROS camera_info;
* ``poses.csv``: the robot readings of ``sim`` as a pose CSV (quaternions, mm);
  ``poses_yaml/0..4.yaml``: the same as ROS-industrial YAML files (m);
* ``images/left01..03.jpg``: three of the bundled OpenCV chessboard images (9x6 corners);
  ``det/shot0..2.pts`` their detected corners.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from typer.testing import CliRunner

from rigcal.cli.app import app
from rigcal.data import opencv_left_right_path
from rigcal.geometry import quaternion_from_matrix
from rigcal.io.poses import RobotPoses, write_poses_csv
from rigcal.io.pts import read_pts_folder
from rigcal.simulate import simulate_scene, write_scene

SIM_STATIONS = 5


def build_base(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    data, truth = simulate_scene(n_stations=SIM_STATIONS, robot=True, seed=11)
    write_scene(folder / "sim", data, truth)
    rig, rig_truth = simulate_scene(n_stations=4, n_cameras=2, seed=12)
    write_scene(folder / "rig", rig, rig_truth)

    def rigcal(*args: object) -> None:
        r = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
        assert r.exit_code == 0, r.output

    rigcal("calibrate", folder / "sim", "--out", folder / "cal.json", "--par", folder / "cal.par",
           "--matlab", folder / "cal.m")
    for fmt, name in [("opencv", "o.yml"), ("opencv-json", "o.json"), ("mrcal", "m.cameramodel"),
                      ("kalibr", "k.yaml"), ("ros", "r.yaml")]:
        rigcal("export", folder / "cal.json", "--format", fmt, "--out", folder / name)

    read = read_pts_folder(folder / "sim")

    stations = [st.name for st in read.stations]
    T = [st.T_world_tcp for st in read.stations]
    write_poses_csv(folder / "poses.csv", RobotPoses(stations, T, "", "mm"))
    (folder / "poses_yaml").mkdir()
    for name, T_world_tcp in zip(stations, T):
        q = quaternion_from_matrix(T_world_tcp[:3, :3])
        t = T_world_tcp[:3, 3] / 1000.0
        keys = dict(zip("xyz", t)) | dict(qx=q[1], qy=q[2], qz=q[3], qw=q[0])
        (folder / "poses_yaml" / f"{name.removeprefix('shot')}.yaml").write_text(
            "".join(f"{k}: {float(v)!r}\n" for k, v in keys.items()), encoding="utf-8")

    (folder / "images").mkdir()
    for name in ("left01.jpg", "left02.jpg", "left03.jpg"):
        shutil.copy(opencv_left_right_path() / name, folder / "images" / name)
    rigcal("detect", folder / "images", "--pattern", "chessboard:9x6:30", "--out", folder / "det")
    return folder
