"""`rigcal detect`, `rigcal refine` and `rigcal calibrate --pattern` end to end on the bundled OpenCV images."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from rigcal.data import opencv_left_right_path
from rigcal.io import read_pts_file, read_pts_folder, write_pts
from rigcal.result import Calibration

DATA = opencv_left_right_path()
PATTERN = ["--pattern", "chessboard:9x6:30"]
GLOBS = ["--camera", "left=left*", "--camera", "right=right*"]

# every test here runs the rigcal command as a separate process on the bundled images
pytestmark = pytest.mark.slow


def warnings(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("warning: ")]


def table_rows(stdout: str) -> dict[str, list[str]]:
    """The rows of the per-camera tables (left, right), without the box characters."""
    rows = [ln.replace("│", " ").split() for ln in stdout.splitlines()]
    return {r[0]: r[1:] for r in rows if r[:1] in (["left"], ["right"])}


def assert_clean(r) -> None:
    assert "Traceback" not in r.stderr and "distributed." not in r.stderr, r.stderr


@pytest.fixture(scope="module")
def detected(rigcal_process, tmp_path_factory):
    """All 26 bundled images, default workers (a small batch: in this process), with overlays."""
    d = tmp_path_factory.mktemp("detected")
    r = rigcal_process("detect", DATA, *PATTERN, *GLOBS, "--out", d / "pts", "--overlays", d / "overlays")
    return d, r


def test_detect_finds_every_board_and_writes_the_stations(detected):
    d, r = detected
    assert r.returncode == 0, r.stderr
    assert_clean(r)
    assert warnings(r.stderr) == []
    assert "26 images in" in r.stdout and "in this process (small batch)" in r.stdout
    assert table_rows(r.stdout) == {"left": ["13", "13", "702"], "right": ["13", "13", "702"]}
    ds = read_pts_folder(d / "pts")
    assert ds.n_stations == 13 and ds.camera_names == ["left", "right"]
    assert all(v.n_points == 54 and v.image_size == (640, 480) for s in ds.stations for v in s.views)
    first = read_pts_file(d / "pts" / "shot0.pts")
    assert first.comments == ["rigcal station: 01", "rigcal images: left01.jpg right01.jpg",
                              "rigcal pattern: chessboard:9x6:30", "rigcal: no world->TCP reading"]
    assert read_pts_file(d / "pts" / "shot9.pts").comments[0] == "rigcal station: 11"   # no pair 10
    assert ds.station_names[:2] == ["01", "02"] and first.station.T_world_tcp is None    # the images' keys
    _, xyz = first.station.views[0].point_ids, first.station.views[0].object_points
    assert xyz[:, 0].max() == 240 and xyz[:, 1].max() == 150                             # 9x6 corners, 30 mm


def test_overlays_are_written(detected):
    import cv2

    d, _ = detected
    overlays = sorted(p.name for p in (d / "overlays").iterdir())
    assert len(overlays) == 26 and overlays[0] == "left01.png"
    img = cv2.imread(str(d / "overlays" / "right14.png"))
    assert img is not None and img.shape == (480, 640, 3)


def test_no_overwrite_without_asking(rigcal_process, detected, tmp_path):
    d, _ = detected
    before = (d / "pts" / "shot0.pts").read_text()
    r = rigcal_process("detect", DATA / "left01.jpg", DATA / "right01.jpg", *PATTERN, *GLOBS, "--out", d / "pts",
                       "--workers", "1")
    assert r.returncode == 2 and "exists" in r.stderr and "--overwrite" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert (d / "pts" / "shot0.pts").read_text() == before
    out = tmp_path / "pts"
    shutil.copytree(d / "pts", out)
    r = rigcal_process("detect", DATA / "left01.jpg", DATA / "right01.jpg", *PATTERN, *GLOBS, "--out", out,
                       "--workers", "1", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["shot0.pts"]                  # stale stations removed


def _problem_folder(folder: Path, with_good: bool = True) -> Path:
    import cv2

    folder.mkdir()
    if with_good:
        for n in ("01", "02", "03", "05"):
            shutil.copy(DATA / f"right{n}.jpg", folder)
        for n in ("01", "02", "03"):
            shutil.copy(DATA / f"left{n}.jpg", folder)
    (folder / "left04.jpg").write_bytes(b"\xff\xd8 this is not a jpeg" * 50)      # corrupt
    (folder / "right04.jpg").write_bytes(b"")                                      # empty
    cv2.imwrite(str(folder / "left05.png"), np.full((480, 640), 128, np.uint8))    # no board
    return folder


def test_bad_images_give_one_line_each_and_the_rest_is_processed(rigcal_process, tmp_path):
    images = _problem_folder(tmp_path / "img")
    r = rigcal_process("detect", images, *PATTERN, *GLOBS, "--out", tmp_path / "pts", "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert_clean(r)
    lines = warnings(r.stderr)
    assert len(lines) == 3 and len(r.stderr.strip().splitlines()) == 3, r.stderr
    assert [ln for ln in lines if "left04.jpg" in ln] and [ln for ln in lines if "right04.jpg" in ln]
    assert [ln for ln in lines if "left05.png" in ln]
    assert "skipped station 04" in r.stdout           # the images' own key (left04, right04)
    ds = read_pts_folder(tmp_path / "pts")
    assert [[v.n_points for v in s.views] for s in ds.stations] == [[54, 54]] * 3 + [[0, 54]]
    assert ds.stations[3].views[0].image_size == (640, 480)


def test_nothing_usable_is_exit_2(rigcal_process, tmp_path):
    images = _problem_folder(tmp_path / "img", with_good=False)
    r = rigcal_process("detect", images, *PATTERN, *GLOBS, "--out", tmp_path / "pts", "--workers", "1")
    assert r.returncode == 2
    assert_clean(r)
    assert len(warnings(r.stderr)) == 3 and "nothing written" in r.stderr
    assert not (tmp_path / "pts").exists()


def test_wrong_pattern_size_says_the_size_the_images_show(rigcal_process, tmp_path):
    # issue 26: one line with the size seen, before the detection runs (no per-image warnings)
    r = rigcal_process("detect", DATA / "left01.jpg", DATA / "left02.jpg", "--pattern", "chessboard:9x7:30",
                       "--out", tmp_path / "pts", "--workers", "1")
    assert r.returncode == 2
    assert_clean(r)
    assert warnings(r.stderr) == []
    assert r.stderr.strip() == ("error: no 9x7 chessboard; found 9x6 inner corners in 2 of 2 images: --pattern "
                                "chessboard:9x6:SQUARE (chessboard sizes count inner corners)")
    assert not (tmp_path / "pts").exists()


@pytest.mark.parametrize("args, words", [
    (["--out", "x"], "needs --pattern"),
    (["--pattern", "chessboard:9x6", "--out", "x"], "bad pattern"),
    (["--pattern", "chessboard:9x6:30", "--out", "x", "--camera", "left"], "NAME=GLOB"),
    (["--pattern", "chessboard:9x6:30", "--out", "x", "--camera", "up=up*"], "matches none"),
    (["--pattern", "chessboard:9x6:30", "--out", "x", "--workers", "0"], "at least 1"),
])
def test_bad_detect_input_is_one_line(rigcal_process, tmp_path, args, words):
    r = rigcal_process("detect", DATA, *args, cwd=tmp_path)
    assert r.returncode == 2 and words in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "x").exists()


def test_refine_already_refined_points_barely_move(rigcal_process, detected, tmp_path):
    d, _ = detected
    r = rigcal_process("refine", d / "pts", "--images", *sorted(DATA.glob("*.jpg")), *GLOBS, "--out", tmp_path / "ref",
                       "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert_clean(r)
    rows = table_rows(r.stdout)
    assert set(rows) == {"left", "right"}
    for views, points, mean, biggest in rows.values():
        assert (views, points) == ("13", "702")
        assert float(mean) < 0.2 and float(biggest) >= float(mean)
        # (the max is not bounded here: corner 45 of right02.jpg, at the board's lower edge, slides
        # along an edge by ~3 px when refined again; that is the detector's refinement, not the job)
    assert len(list((tmp_path / "ref").glob("shot*.pts"))) == 13


def test_refine_pulls_perturbed_points_back(detected, tmp_path):
    from rigcal.pipeline.refinement import refine_pts

    d, _ = detected
    moved = tmp_path / "moved"
    moved.mkdir()
    rng = np.random.default_rng(3)
    for f in sorted((d / "pts").glob("*.pts")):
        pf = read_pts_file(f)
        for v in pf.station.views:
            angle = rng.uniform(0, 2 * np.pi, v.n_points)
            v.image_points = v.image_points + np.stack([np.cos(angle), np.sin(angle)], axis=1)   # 1 px away
        write_pts(moved / f.name, pf.station, pf.labels, pf.magic, comments=pf.comments)
    report = refine_pts([moved], [DATA], tmp_path / "ref", camera_globs={"left": "left*", "right": "right*"},
                        workers=1, progress=False)
    assert report.problems() == []
    for cam in report.camera_summary():
        assert cam.points == 702 and 0.8 < cam.mean_shift < 1.2
    back, orig = read_pts_folder(tmp_path / "ref"), read_pts_folder(d / "pts")
    err = np.concatenate([np.linalg.norm(a.image_points - b.image_points, axis=1)
                          for s, t in zip(back.stations, orig.stations) for a, b in zip(s.views, t.views)])
    assert np.median(err) < 0.1


def test_calibrate_from_the_left_images(rigcal_process, tmp_path):
    left = sorted(DATA.glob("left*.jpg"))
    r = rigcal_process("calibrate", *left, *PATTERN, "--out", tmp_path / "left.json", "--detections", tmp_path / "det",
                       "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert_clean(r)
    cal = Calibration.load_json(tmp_path / "left.json")
    assert cal.rms < 0.5 and cal.solver.converged
    fx, fy = cal.cameras[0].K[0, 0], cal.cameras[0].K[1, 1]
    assert abs(fx - 536) < 10 and abs(fy - 536) < 10                 # OpenCV / Bouguet: 533-536
    assert cal.provenance["pattern"] == "chessboard:9x6:30" and len(cal.provenance["inputs"]) == 13
    assert len(list((tmp_path / "det").glob("shot*.pts"))) == 13
    r = rigcal_process("calibrate", *left, *PATTERN, "--detections", tmp_path / "det", "--workers", "1")
    assert r.returncode == 2 and "exists" in r.stderr


def test_stereo_calibration_from_the_detections_gives_the_bouguet_baseline(rigcal_process, detected, tmp_path):
    d, _ = detected
    r = rigcal_process("calibrate", d / "pts", "--out", tmp_path / "stereo.json")
    assert r.returncode == 0, r.stderr
    cal = Calibration.load_json(tmp_path / "stereo.json")
    assert cal.rms < 0.5
    assert np.linalg.norm(cal.T_cam_cam0[1][:3, 3]) == pytest.approx(99.8, abs=1.5)   # Bouguet: 99.80 mm


def test_calibrate_image_options_need_a_pattern(rigcal_process, tmp_path):
    r = rigcal_process("calibrate", DATA, "--camera", "left=left*")
    assert r.returncode == 2 and "need --pattern" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_refine_with_kind_and_its_bad_input(rigcal_process, detected, tmp_path):
    d, _ = detected
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(d / "pts" / "shot0.pts", one)
    r = rigcal_process("refine", one, "--images", DATA / "left01.jpg", DATA / "right01.jpg", *GLOBS,
                       "--kind", "corners", "--out", tmp_path / "ref", "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert table_rows(r.stdout)["left"][:2] == ["1", "54"]
    for args, words in [([], "needs --images"),
                        (["--images", DATA, "--kind", "corners", "--pattern", "chessboard:9x6:30"], "not both"),
                        (["--images", DATA, "--kind", "edges"], "corners or circles"),
                        (["--images", DATA / "left01.jpg"], "2 cameras, but the images give 1")]:
        r = rigcal_process("refine", one, *args, "--out", tmp_path / "bad")
        assert r.returncode == 2 and words in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "bad").exists()


def test_dashboard_runs_on_a_cluster_and_prints_its_address(rigcal_process, tmp_path):
    """--dashboard: a local cluster with its dashboard, the address on stderr, nothing else there."""
    left = sorted(DATA.glob("left0*.jpg"))[:4]
    r = rigcal_process("detect", *left, *PATTERN, "--out", tmp_path / "pts", "--dashboard")
    assert r.returncode == 0, r.stderr
    assert_clean(r)
    assert "local Dask cluster" in r.stdout and "dashboard asked" in r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Dask dashboard: http://"), r.stderr
    r = rigcal_process("calibrate", DATA, "--dashboard")
    assert r.returncode == 2 and "need --pattern" in r.stderr and len(r.stderr.strip().splitlines()) == 1
