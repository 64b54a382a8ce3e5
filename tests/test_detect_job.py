"""The detection and refinement jobs with a fake detector (no OpenCV needed): station assembly,
per-image problems, skipped stations, ids, no overwrite, overlays, station matching."""

from __future__ import annotations

import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import rigcal
import rigcal.pipeline.tasks as detect_tasks
from rigcal.detect import DetectionError
from rigcal.io import read_pts_file, read_pts_folder
from rigcal.pipeline.detection import NoUsableImagesError, detect_images
from rigcal.pipeline.refinement import refine_pts


class FakeDetectionError(ValueError):
    pass


@dataclass(frozen=True)
class FakeSpec:
    kind: str = "charuco"
    cols: int = 6
    rows: int = 5

    def __str__(self) -> str:
        return f"{self.kind}:{self.cols}x{self.rows}:10"


@dataclass
class FakeDetection:
    image_size: tuple[int, int]
    point_ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    message: str

    @property
    def found(self) -> bool:
        return len(self.point_ids) > 0


def _read(path: Path) -> list[str]:
    text = Path(path).read_text()
    if not text:
        raise FakeDetectionError(f"{Path(path).name}: the file is empty")
    if text.startswith("junk"):
        raise FakeDetectionError(f"{Path(path).name}: not an image")
    if text.startswith("crash"):
        raise RuntimeError("the detector crashed")
    return text.split()


def fake_detect_file(path, spec, refine=True):
    """Image files are text: 'W H' and the ids found (none: nothing found)."""
    fields = _read(path)
    w, h, ids = int(fields[0]), int(fields[1]), np.array([int(i) for i in fields[2:]], np.int64)
    uv = np.stack([ids * 1.5 + 0.25, ids * 2.5 + 0.5], axis=1).reshape(-1, 2)
    xyz = np.stack([ids % 6 * 10.0, ids // 6 * 10.0, 0 * ids], axis=1).reshape(-1, 3)
    return FakeDetection((w, h), ids, uv, xyz, f"{len(ids)} points" if len(ids) else "no charuco board found")


def fake_load_image(path):
    w, h = map(int, _read(path)[:2])
    return np.zeros((h, w), np.uint8)


def fake_refine_points(gray, points, spec, window=None, object_points=None):
    return np.asarray(points, float) + [0.3, -0.4]            # a shift of 0.5 px


def fake_draw_overlay(image, detection, spec=None):
    return np.dstack([image] * 3)


FAKE = types.SimpleNamespace(detect_file=fake_detect_file, load_image=fake_load_image,
                             refine_points=fake_refine_points, draw_overlay=fake_draw_overlay,
                             parse_pattern=lambda text: FakeSpec())


@pytest.fixture(autouse=True)
def fake_detector(monkeypatch):
    monkeypatch.setattr(detect_tasks, "detector", lambda: FAKE)


def make(folder: Path, files: dict[str, str]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text)
    return folder


GLOBS = {"left": "left*", "right": "right*"}


def run(images, out, **kw):
    return detect_images([images], FakeSpec(), out, GLOBS, workers=1, progress=False, **kw)


def test_stations_blocks_skips_and_problems(tmp_path):
    imgs = make(tmp_path / "img", {
        "left01.png": "640 480 0 1 2 3", "right01.png": "640 480 2 3 4",
        "left02.png": "640 480", "right02.png": "640 480 7 8 9 10",           # left finds nothing
        "left03.png": "640 480", "right03.png": "640 480",                    # nobody: skipped
        "left04.png": "junk", "right04.png": "640 480 1 2 3 4",               # unreadable left
        "left05.png": "", "right05.png": "crash",                             # empty + crashing detector
        "left06.png": "320 240 1 2 3 4", "right06.png": "640 480 0 1 2 3 4",  # odd size
    })
    report = run(imgs, tmp_path / "out")
    assert report.n_usable_stations == 4 and report.station_keys == ["01", "02", "04", "06"]
    assert report.skipped_stations == ["03", "05"]
    problems = report.problems()
    assert len(problems) == 7 and all("\n" not in p for p in problems)
    by_name = {Path(p.split(": ", 1)[0]).name: p.split(": ", 1)[1] for p in problems}
    assert set(by_name) == {"left02.png", "left03.png", "right03.png", "left04.png", "left05.png",
                            "right05.png", "left06.png"}
    assert by_name["left02.png"] == "no charuco board found"
    assert "not an image" in by_name["left04.png"] and "empty" in by_name["left05.png"]
    assert by_name["right05.png"] == "detection failed: RuntimeError: the detector crashed"
    assert "320x240" in by_name["left06.png"] and "640x480" in by_name["left06.png"]
    summary = {c.name: (c.images, c.detected, c.points) for c in report.camera_summary()}
    assert summary == {"left": (6, 1, 4), "right": (6, 4, 16)}

    ds = read_pts_folder(tmp_path / "out")
    assert [p.name for p in report.pts_files] == [f"shot{i}.pts" for i in range(4)]
    assert ds.camera_names == ["left", "right"]
    assert [[v.n_points for v in s.views] for s in ds.stations] == [[4, 3], [0, 4], [0, 4], [0, 5]]
    assert all(v.image_size == (640, 480) for s in ds.stations for v in s.views)   # also where nothing was found
    np.testing.assert_array_equal(ds.stations[0].views[1].point_ids, [2, 3, 4])    # partial ids kept
    np.testing.assert_array_equal(ds.stations[1].views[1].point_ids, [7, 8, 9, 10])
    np.testing.assert_array_equal(ds.stations[0].views[1].image_points[0], [3.25, 5.5])
    head = read_pts_file(tmp_path / "out" / "shot2.pts").comments
    assert head == ["rigcal station: 04", "rigcal images: left04.png right04.png",
                    "rigcal pattern: charuco:6x5:10", "rigcal: no world->TCP reading"]
    # the stations keep the images' keys in memory and through the files, and no robot pose
    assert report.dataset.station_names == ["01", "02", "04", "06"] == ds.station_names
    assert all(s.T_world_tcp is None for s in ds.stations + report.dataset.stations)
    assert [v.image_path.name for v in report.dataset.stations[0].views] == ["left01.png", "right01.png"]


def test_nothing_usable_writes_nothing(tmp_path):
    # the error the command line prints, with the report of what each image gave attached
    imgs = make(tmp_path / "img", {"left01.png": "640 480", "right01.png": "junk"})
    with pytest.raises(NoUsableImagesError, match=r"^no image gave usable points of the pattern .*; nothing written$") \
            as e:
        run(imgs, tmp_path / "out")
    report = e.value.report
    assert isinstance(e.value, DetectionError) and isinstance(e.value, rigcal.RigcalError)
    assert report.n_usable_stations == 0 and report.pts_files == [] and len(report.problems()) == 2
    assert not (tmp_path / "out").exists()


def test_no_overwrite_is_checked_before_any_work_and_overwrite_removes_stale_files(tmp_path, monkeypatch):
    imgs = make(tmp_path / "img", {"left01.png": "640 480 0 1", "right01.png": "640 480 0 1"})
    out = make(tmp_path / "out", {"shot7.pts": "precious", "other.pts": "keep"})
    calls = []
    monkeypatch.setattr(FAKE, "detect_file", lambda *a, **k: calls.append(a) or fake_detect_file(*a, **k))
    with pytest.raises(FileExistsError, match=r"shot7\.pts exists; pass overwrite=True to replace it$"):
        run(imgs, out)
    assert calls == [] and (out / "shot7.pts").read_text() == "precious"
    report = run(imgs, out, overwrite=True)
    assert [p.name for p in report.removed] == ["shot7.pts"]
    assert sorted(p.name for p in out.iterdir()) == ["other.pts", "shot0.pts"]


def test_overlays_are_named_after_the_images_and_never_replace_inputs(tmp_path):
    imgs = make(tmp_path / "img", {"left01.png": "64 48 0 1", "right01.png": "64 48", "right02.png": "junk"})
    report = run(imgs, tmp_path / "out", overlays_dir=tmp_path / "ov")
    assert sorted(p.name for p in report.overlays) == ["left01.png", "right01.png"]   # not the unreadable one
    assert sorted(p.name for p in (tmp_path / "ov").iterdir()) == ["left01.png", "right01.png"]
    with pytest.raises(FileExistsError, match="left01.png exists"):
        run(imgs, tmp_path / "out2", overlays_dir=tmp_path / "ov")
    with pytest.raises(ValueError, match="other than the images' own folder"):
        run(imgs, tmp_path / "out3", overlays_dir=imgs, overwrite=True)


def test_overlay_names_of_images_with_the_same_stem(tmp_path):
    a = make(tmp_path / "a", {"img01.png": "64 48 0 1"})
    b = make(tmp_path / "b", {"img01.png": "64 48 0 1"})
    report = detect_images([a, b], FakeSpec(), tmp_path / "out", {"a": "a/*.png", "b": "b/*.png"}, workers=1,
                           overlays_dir=tmp_path / "ov", progress=False)
    assert sorted(p.name for p in report.overlays) == ["a-img01.png", "b-img01.png"]


def test_bad_project_name(tmp_path):
    imgs = make(tmp_path / "img", {"left01.png": "64 48 0 1"})
    with pytest.raises(ValueError, match="project"):
        run(imgs, tmp_path / "out", project="shot1")


# ------------------------------------------------------------------------------------------
# refinement job
# ------------------------------------------------------------------------------------------

def test_refine_matches_by_recorded_station_and_reports_shifts(tmp_path):
    imgs = make(tmp_path / "img", {"left01.png": "640 480 0 1 2", "right01.png": "640 480 2 3",
                                   "left02.png": "640 480", "right02.png": "640 480",
                                   "left03.png": "640 480 5 6", "right03.png": "640 480 5"})
    run(imgs, tmp_path / "det")                       # station 2 skipped: files shot0 (1), shot1 (3)
    (imgs / "right03.png").write_text("junk")
    report = refine_pts([tmp_path / "det"], [imgs], tmp_path / "ref", camera_globs=GLOBS, workers=1,
                        progress=False)
    assert [p.name for p in report.written] == ["shot0.pts", "shot1.pts"]
    summary = {c.name: c for c in report.camera_summary()}
    assert summary["left"].points == 5 and summary["right"].points == 2          # right03 unreadable
    assert summary["left"].mean_shift == pytest.approx(0.5) and summary["left"].max_shift == pytest.approx(0.5)
    assert len(report.problems()) == 1 and "right03.png" in report.problems()[0]
    assert "points kept" in report.problems()[0]
    before, after = read_pts_folder(tmp_path / "det"), read_pts_folder(tmp_path / "ref")
    np.testing.assert_allclose(after.stations[1].views[0].image_points,
                               before.stations[1].views[0].image_points + [0.3, -0.4])
    np.testing.assert_array_equal(after.stations[1].views[1].image_points,
                                  before.stations[1].views[1].image_points)
    np.testing.assert_array_equal(after.stations[0].views[1].point_ids, [2, 3])
    assert read_pts_file(tmp_path / "ref" / "shot1.pts").comments[0] == "rigcal station: 03"
    with pytest.raises(FileExistsError, match="exists"):
        refine_pts([tmp_path / "det"], [imgs], tmp_path / "ref", camera_globs=GLOBS, workers=1, progress=False)


def test_refine_input_that_does_not_fit(tmp_path):
    imgs = make(tmp_path / "img", {"left01.png": "640 480 0 1", "right01.png": "640 480 0 1"})
    run(imgs, tmp_path / "det")
    with pytest.raises(ValueError, match="2 cameras, but the images give 1"):
        refine_pts([tmp_path / "det"], [imgs / "left01.png"], tmp_path / "ref", workers=1, progress=False)
    other = make(tmp_path / "other", {"left05.png": "640 480 0 1", "right05.png": "640 480 0 1"})
    with pytest.raises(ValueError, match="no images for station 01"):
        refine_pts([tmp_path / "det"], [other], tmp_path / "ref", camera_globs=GLOBS, workers=1, progress=False)
    (imgs / "left01.png").write_text("800 600 0 1")
    report = refine_pts([tmp_path / "det"], [imgs], tmp_path / "ref", camera_globs=GLOBS, workers=1,
                        progress=False)
    assert "the image is 800x600, the .pts file says 640x480" in report.problems()[0]
