"""Stations keep the user's own names end to end: from the image names through detection, the .pts
files, Stage 1, the console, the JSON, the Bouguet .m and the HTML report; and a station without a
robot pose keeps ``T_world_tcp = None`` all the way (detect -> calibrate -> JSON -> load)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

import rigcal
from rigcal.cli import app
from rigcal.data import opencv_left_right_path

DATA = opencv_left_right_path()
PATTERN = ["--pattern", "chessboard:9x6:30"]
NUMBERS = ["01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14"]


def run(*args):
    # exceptions propagate (a traceback fails the test instead of becoming an exit code)
    return CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)


def m_station_names(path: Path) -> list[str]:
    line = next(x for x in path.read_text().splitlines() if x.startswith("station_names = {"))
    return re.findall(r"'((?:[^']|'')*)'", line)


def stations_line(stdout: str) -> list[str]:
    """The names of the summary's ``Stations (n): a, b, ...`` paragraph (rich may wrap it)."""
    lines = stdout.splitlines()
    k = next(i for i, x in enumerate(lines) if x.startswith("Stations ("))
    text = lines[k]
    for x in lines[k + 1:]:
        if not x.strip() or x.startswith("Intrinsics"):
            break
        text += " " + x.strip()
    return [n.strip() for n in text.split(": ", 1)[1].split(",")]


@pytest.fixture(scope="module")
def one_camera_folder(tmp_path_factory) -> Path:
    """The left images under the names a camera writes (Image1.jpg ...): one camera, no globs."""
    d = tmp_path_factory.mktemp("one_camera")
    for k in NUMBERS:
        shutil.copy(DATA / f"left{k}.jpg", d / f"Image{int(k)}.jpg")
    return d


@pytest.mark.slow
def test_one_camera_from_images_names_the_stations_by_the_image_stems(one_camera_folder, tmp_path):
    stems = [f"Image{int(k)}" for k in NUMBERS]
    out, m, html = tmp_path / "r.json", tmp_path / "r.m", tmp_path / "r.html"
    r = run("calibrate", one_camera_folder, *PATTERN, "--workers", "1", "--distortion", "radial3,radial5",
            "--out", out, "--matlab", m, "--report", html)
    assert r.exit_code == 0, r.stderr
    assert stations_line(r.stdout) == stems                                     # console
    doc = json.loads(out.read_text())
    assert [s["name"] for s in doc["stations"]] == stems                        # JSON
    assert all(s["T_world_tcp"] is None for s in doc["stations"])               # no robot pose: None
    assert m_station_names(m) == stems                                          # Bouguet .m
    page = html.read_text()
    table = page[page.index("The 10 worst stations"):]
    named = re.findall(r"<tr><td>([^<]*)</td>", table[:table.index("</table>")])
    assert len(named) == 10 and set(named) <= set(stems)                        # the report's station table
    assert "shot0" not in page
    cal = rigcal.load(out)
    assert cal.station_names == stems and all(T is None for T in cal.T_world_tcp)


@pytest.mark.slow
def test_detect_then_calibrate_keeps_the_images_keys_and_no_robot_pose(tmp_path):
    det = tmp_path / "det"
    r = run("detect", DATA, *PATTERN, "--camera", "left=left*.jpg", "--camera", "right=right*.jpg",
            "--out", det, "--workers", "1")
    assert r.exit_code == 0, r.stderr
    data = rigcal.read_dataset(det)
    assert data.station_names == NUMBERS                    # the part left07/right07 share: 07
    assert all(s.T_world_tcp is None for s in data.stations)
    out, m = tmp_path / "stereo.json", tmp_path / "stereo.m"
    r = run("calibrate", det, "--out", out, "--matlab", m)
    assert r.exit_code == 0, r.stderr
    assert stations_line(r.stdout) == NUMBERS
    assert m_station_names(m) == NUMBERS
    cal = rigcal.load(out)
    assert cal.station_names == NUMBERS and all(T is None for T in cal.T_world_tcp)
    # and straight from the images: the same names as through the files
    r = run("calibrate", DATA, *PATTERN, "--camera", "left=left*.jpg", "--camera", "right=right*.jpg",
            "--workers", "1", "--out", tmp_path / "direct.json")
    assert r.exit_code == 0, r.stderr
    direct = rigcal.load(tmp_path / "direct.json")
    assert direct.station_names == NUMBERS
    # the in-memory hand-over gives the calibration the files give (the .pts floats re-read exactly)
    assert direct.cameras[0].params.tolist() == cal.cameras[0].params.tolist()


@pytest.mark.slow
def test_callab_image_names_give_the_project_and_number(tmp_path):
    for k in NUMBERS[:6]:
        shutil.copy(DATA / f"left{k}.jpg", tmp_path / f"shot{int(k)}.left.png.jpg")
        shutil.copy(DATA / f"right{k}.jpg", tmp_path / f"shot{int(k)}.right.png.jpg")
    report = rigcal.detect_images([tmp_path], "chessboard:9x6:30", workers=1, progress=False)
    assert report.dataset.camera_names == ["left", "right"]
    assert report.dataset.station_names == [f"shot{int(k)}" for k in NUMBERS[:6]]
    assert report.pts_files == []                           # in memory: nothing written unless asked
    assert [v.image_path.name for v in report.dataset.stations[0].views] == ["shot1.left.png.jpg",
                                                                              "shot1.right.png.jpg"]


def test_pts_input_is_named_by_the_files_own_names(tmp_path):
    data, _ = rigcal.simulate_scene(n_stations=4, seed=2)
    data.stations = [s.__class__(s.views, None, name) for s, name in zip(data.stations, "abcd")]
    files = rigcal.io.write_pts_folder(data, tmp_path / "pts", project="cal")
    assert [f.name for f in files] == ["cal0.pts", "cal1.pts", "cal2.pts", "cal3.pts"]
    back = rigcal.read_dataset(tmp_path / "pts")
    assert back.station_names == ["a", "b", "c", "d"]          # the names are recorded and read back
    assert all(s.T_world_tcp is None for s in back.stations)
    # a file without a recorded key (e.g. written by CalLab) is named by its own name
    for f in files:
        f.write_text("\n".join(x for x in f.read_text().splitlines() if not x.startswith("# rigcal station:")))
    assert rigcal.read_dataset(tmp_path / "pts").station_names == ["cal0", "cal1", "cal2", "cal3"]
