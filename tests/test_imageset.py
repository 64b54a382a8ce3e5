"""Grouping images into stations and cameras (rigcal.pipeline.images): CalLab names, --camera globs, one camera."""

from __future__ import annotations

from pathlib import Path

import pytest

from rigcal.data import opencv_left_right_path
from rigcal.pipeline.images import collect_images, group_images, parse_camera_option


def touch(folder: Path, *names: str) -> list[Path]:
    out = []
    for n in names:
        p = folder / n
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"")
        out.append(p)
    return out


def names(image_set) -> list[tuple[str, list[str | None]]]:
    return [(k, [p.name if p is not None else None for p in paths]) for k, paths in image_set.stations]


# ------------------------------------------------------------------------------------------
# rule: CalLab names <project><i>.<camera>.<free>.png
# ------------------------------------------------------------------------------------------

def test_callab_left_right_with_a_missing_image(tmp_path):
    touch(tmp_path, "shot1.right.x.png", "shot0.left.free.png", "shot0.right.free.png", "shot1.left.x.png",
          "shot2.left.png")
    s = group_images([tmp_path])
    assert s.rule == "callab" and s.camera_names == ["left", "right"]
    assert names(s) == [("shot0", ["shot0.left.free.png", "shot0.right.free.png"]),
                        ("shot1", ["shot1.left.x.png", "shot1.right.x.png"]),
                        ("shot2", ["shot2.left.png", None])]
    assert s.n_images == 5 and s.n_stations == 3


def test_callab_upper_lower_order_and_numeric_station_order(tmp_path):
    touch(tmp_path, "cal10.lower.a.jpg", "cal10.upper.a.jpg", "cal2.lower.a.jpeg", "cal2.upper.a.JPG")
    s = group_images([tmp_path])
    assert s.camera_names == ["upper", "lower"]
    assert [k for k, _ in s.stations] == ["cal2", "cal10"]    # 2 before 10, not text order


def test_callab_four_word_cameras_order(tmp_path):
    touch(tmp_path, *(f"s0.{c}.png" for c in ("lower", "right", "upper", "left")))
    assert group_images([tmp_path]).camera_names == ["left", "upper", "right", "lower"]


def test_callab_numeric_cameras_in_numeric_order(tmp_path):
    touch(tmp_path, "shot0.10.raw.png", "shot0.2.raw.png", "shot0.0.raw.png", "shot1.2.raw.png")
    s = group_images([tmp_path])
    assert s.camera_names == ["cam0", "cam2", "cam10"]
    assert names(s) == [("shot0", ["shot0.0.raw.png", "shot0.2.raw.png", "shot0.10.raw.png"]),
                        ("shot1", [None, "shot1.2.raw.png", None])]


def test_callab_two_images_for_one_camera_and_station_is_an_error(tmp_path):
    touch(tmp_path, "shot0.left.a.png", "shot0.left.b.png", "shot0.right.a.png")
    with pytest.raises(ValueError, match=r"two images for camera 'left' at station shot0") as e:
        group_images([tmp_path])
    assert "\n" not in str(e.value)


def test_callab_names_mixed_with_other_names_is_an_error(tmp_path):
    touch(tmp_path, "shot0.left.png", "shot0.right.png", "holiday.png")
    with pytest.raises(ValueError, match=r"holiday\.png: does not follow the CalLab naming"):
        group_images([tmp_path])


def test_callab_same_number_written_differently_is_one_station(tmp_path):
    touch(tmp_path, "shot07.left.png", "shot7.left.png")
    with pytest.raises(ValueError, match="two images"):
        group_images([tmp_path])


# ------------------------------------------------------------------------------------------
# rule: --camera NAME=GLOB, stations paired by the last number in the name
# ------------------------------------------------------------------------------------------

def test_globs_pair_by_number_and_keep_missing_slots(tmp_path):
    touch(tmp_path, "left07.jpg", "right07.jpg", "left8.jpg", "right08.jpg", "left09.jpg", "right11.jpg",
          "notes.png")
    s = group_images([tmp_path], {"left": "left*.jpg", "right": "right*.jpg"})
    assert s.rule == "globs" and s.camera_names == ["left", "right"]
    # the key is the number as the first camera's file writes it (left8 and right08 are one station)
    assert names(s) == [("07", ["left07.jpg", "right07.jpg"]), ("8", ["left8.jpg", "right08.jpg"]),
                        ("09", ["left09.jpg", None]), ("11", [None, "right11.jpg"])]
    assert [p.name for p in s.ignored] == ["notes.png"]


def test_globs_keep_the_given_camera_order_and_are_case_insensitive(tmp_path):
    touch(tmp_path, "Left_01.JPG", "right_01.jpg")
    s = group_images([tmp_path], {"right": "RIGHT*", "left": "left*.jpg"})
    assert s.camera_names == ["right", "left"]
    assert names(s) == [("01", ["right_01.jpg", "Left_01.JPG"])]


def test_globs_by_folder(tmp_path):
    touch(tmp_path, "cams/a/img001.png", "cams/b/img001.png", "cams/b/img002.png")
    s = group_images([tmp_path / "cams" / "a", tmp_path / "cams" / "b"], {"a": "a/*.png", "b": "b/*.png"})
    assert [(k, [p.parent.name if p else None for p in ps]) for k, ps in s.stations] == \
        [("img001", ["a", "b"]), ("img002", [None, "b"])]    # the part the cameras' names share


def test_glob_matching_nothing_is_an_error(tmp_path):
    touch(tmp_path, "left01.jpg", "right01.jpg")
    with pytest.raises(ValueError, match=r"camera 'upper': the glob 'upper\*' matches none of the images$") as e:
        group_images([tmp_path], {"left": "left*", "upper": "upper*"})
    assert e.value.option == "camera_globs"          # the CLI names its --camera flag from this


def test_image_matching_two_globs_is_an_error(tmp_path):
    touch(tmp_path, "left01.jpg")
    with pytest.raises(ValueError, match="matches the globs of cameras a and b"):
        group_images([tmp_path], {"a": "*.jpg", "b": "left*"})


def test_glob_image_without_number_is_an_error(tmp_path):
    touch(tmp_path, "left.jpg", "right1.jpg")
    with pytest.raises(ValueError, match="left.jpg: no number in the file name"):
        group_images([tmp_path], {"left": "left*", "right": "right*"})


def test_globs_two_images_for_one_station_is_an_error(tmp_path):
    touch(tmp_path, "left01.jpg", "left1.png")
    with pytest.raises(ValueError, match="two images for camera 'left' at station left1"):
        group_images([tmp_path], {"left": "left*"})


def test_bundled_opencv_set_with_globs():
    s = group_images([opencv_left_right_path()], {"left": "left*.jpg", "right": "right*.jpg"})
    assert s.n_stations == 13 and s.n_images == 26
    assert [k for k, _ in s.stations] == [f"{i:02d}" for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)]
    assert all(p.name[-6:] == q.name[-6:] for _, (p, q) in s.stations)


# ------------------------------------------------------------------------------------------
# rule: one camera
# ------------------------------------------------------------------------------------------

def test_single_camera_in_natural_order(tmp_path):
    files = touch(tmp_path, "img10.png", "img2.png", "img1.png")
    s = group_images(files)
    assert s.rule == "single" and s.camera_names == ["cam0"]
    assert names(s) == [("img1", ["img1.png"]), ("img2", ["img2.png"]), ("img10", ["img10.png"])]


def test_single_camera_rule_refuses_names_of_several_cameras(tmp_path):
    touch(tmp_path, "left01.jpg", "right01.jpg")
    with pytest.raises(ValueError, match=r"look like 2 cameras \(left, right\); say which images belong to which "
                                         r"camera$") as e:
        group_images([tmp_path])
    assert e.value.option == "camera_globs" and e.value.suggestion == {"left": "left*", "right": "right*"}


def test_one_camera_of_the_bundled_set():
    left = sorted(opencv_left_right_path().glob("left*.jpg"))
    s = group_images(left)
    assert s.camera_names == ["cam0"] and s.n_stations == 13


# ------------------------------------------------------------------------------------------
# collecting files
# ------------------------------------------------------------------------------------------

def test_folder_contributes_the_image_formats_case_insensitively(tmp_path):
    touch(tmp_path, "a1.PNG", "a2.jpg", "a3.Jpeg", "a4.txt", "a5.pts", "a6.tif", "a7.BMP", "a8.pgm", "a9.webp")
    (tmp_path / "sub").mkdir()
    assert sorted(p.name for p in collect_images([tmp_path])) == ["a1.PNG", "a2.jpg", "a3.Jpeg", "a6.tif", "a7.BMP",
                                                                  "a8.pgm", "a9.webp"]


def test_explicit_file_of_any_extension_and_duplicates_count_once(tmp_path):
    a, t = touch(tmp_path, "a1.png", "a6.tif")
    assert [p.name for p in collect_images([tmp_path, a, t, a])] == ["a1.png", "a6.tif"]


def test_missing_path_and_no_images_are_errors(tmp_path):
    with pytest.raises(ValueError, match="nothing-here: no such file or folder"):
        group_images([tmp_path / "nothing-here"])
    touch(tmp_path, "readme.txt")
    with pytest.raises(ValueError, match="no images found"):
        group_images([tmp_path])
    with pytest.raises(ValueError, match="no image"):
        group_images([])


def test_parse_camera_option():
    assert parse_camera_option(["left=left*.jpg", " right = right*.jpg"]) == \
        {"left": "left*.jpg", "right": "right*.jpg"}
    for bad in (["left"], ["=x*"], ["left="]):
        with pytest.raises(ValueError, match="expected NAME=GLOB"):
            parse_camera_option(bad)
    with pytest.raises(ValueError, match="given twice"):
        parse_camera_option(["a=x*", "a=y*"])
    with pytest.raises(ValueError, match="camera name"):
        group_images([opencv_left_right_path()], {"left cam": "left*"})


def test_station_index_finds_keys_an_older_rigcal_recorded(tmp_path):
    # older .pts files record the station number alone ("1"); the keys are now the user's names
    touch(tmp_path, "shot1.left.png", "shot1.right.png", "shot12.left.png")
    s = group_images([tmp_path])
    assert s.station_index("shot1") == 0 and s.station_index("SHOT01") == 0
    assert s.station_index("1") == 0 and s.station_index("12") == 1 and s.station_index("3") is None
    g = group_images([tmp_path / "shot1.left.png", tmp_path / "shot12.left.png"], {"left": "*.left.png"})
    assert [k for k, _ in g.stations] == ["shot1", "shot12"] and g.station_index("01") == 0



def test_folders_contribute_every_image_format_opencv_reads(tmp_path):
    import cv2

    from rigcal.pipeline.detection import detect_images

    left = sorted(opencv_left_right_path().glob("left0[1-4].jpg"))
    for k, (p, ext) in enumerate(zip(left, (".tif", ".TIFF", ".bmp", ".png"))):
        assert cv2.imwrite(str(tmp_path / f"img{k}{ext}"), cv2.imread(str(p)))
    (tmp_path / "broken.tif").write_bytes(b"II*\x00 not really a tiff")
    (tmp_path / "notes.txt").write_text("not an image")
    s = group_images([tmp_path])
    assert [k for k, _ in s.stations] == ["broken", "img0", "img1", "img2", "img3"]     # no notes.txt
    report = detect_images([tmp_path], "chessboard:9x6:30", workers=1, progress=False)
    assert report.dataset.station_names == ["img0", "img1", "img2", "img3"]          # every board found
    assert len(report.problems()) == 1 and "broken.tif" in report.problems()[0]       # one line for it
