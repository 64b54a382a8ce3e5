"""CalLab .pts reading and writing (rigcal.io.pts) against the manual's example and malformed input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rigcal.dataset import Dataset, Station, View
from rigcal.geometry import transform_from_Rt
from rigcal.io import (
    FormatError,
    camera_names_from_labels,
    format_pts,
    read_pts,
    read_pts_folder,
    read_pts_with_labels,
    textfile,
    write_pts,
    write_pts_folder,
)

DATA = Path(__file__).parent / "data"
EXAMPLE = DATA / "callab_manual_example.pts"
EXAMPLE_LINES = EXAMPLE.read_text().splitlines()


def _rot(axis: str, deg: float) -> np.ndarray:
    """Elementary rotation written out independently of rigcal.geometry."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def assert_format_error(exc: pytest.ExceptionInfo, path: Path, line: int | None) -> None:
    e = exc.value
    text = str(e)
    assert type(e) is FormatError
    assert "\n" not in text and "\r" not in text
    assert path.name in text
    assert e.line == line
    if line is None:
        assert text.startswith(f"{path}: ")
    else:
        assert text.startswith(f"{path}:{line}: ")
    assert e.message and e.path == str(path)


# ------------------------------------------------------------------------------------------
# the manual's example
# ------------------------------------------------------------------------------------------

def test_manual_example_parses():
    station, labels = read_pts_with_labels(EXAMPLE)
    assert labels == ["LEFT CAMERA", "RIGHT CAMERA"]
    assert station.name == "callab_manual_example"
    assert [v.n_points for v in station.views] == [6, 6]
    assert [v.image_size for v in station.views] == [(720, 576), (720, 576)]
    left, right = station.views
    np.testing.assert_array_equal(left.object_points[0], [-80.16, -100.05, 0.0])
    np.testing.assert_array_equal(left.image_points[0], [168.362, 513.732])
    np.testing.assert_array_equal(left.image_points[-1], [595.977, 145.182])
    np.testing.assert_array_equal(right.object_points[0], [40.08, -140.07, 0.0])
    np.testing.assert_array_equal(right.object_points[-1], [100.2, 180.09, 0.0])
    np.testing.assert_array_equal(right.image_points[-1], [637.205, 99.9516])
    np.testing.assert_array_equal(left.point_ids, np.arange(6))


def test_manual_example_world_to_tcp_is_movable_zyx_in_degrees():
    T = read_pts(EXAMPLE).T_world_tcp
    rx, ry, rz = -158.537, 5.19935, -54.5185
    R = _rot("z", rz) @ _rot("y", ry) @ _rot("x", rx)
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-15)
    np.testing.assert_array_equal(T[:3, 3], [350.358, 50.6219, 325.064])
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    # T_world_tcp maps TCP points into the world: the TCP origin is at the translation
    np.testing.assert_allclose(T @ [0, 0, 0, 1], [350.358, 50.6219, 325.064, 1])


def test_manual_example_rewrites_identically(tmp_path):
    station, labels = read_pts_with_labels(EXAMPLE)
    out = write_pts(tmp_path / "shot0.pts", station, labels)
    again, labels2 = read_pts_with_labels(out)
    assert labels2 == labels
    for a, b in zip(station.views, again.views):
        np.testing.assert_array_equal(a.object_points, b.object_points)
        np.testing.assert_array_equal(a.image_points, b.image_points)
    np.testing.assert_allclose(again.T_world_tcp, station.T_world_tcp, rtol=0, atol=1e-12)
    # the angles come back as the manual's numbers, in its layout
    text = out.read_text().splitlines()
    assert text[0] == "CIP" and text[1] == "#World to TCP"
    assert text[2].split() == EXAMPLE_LINES[2].split()
    assert text[7] == EXAMPLE_LINES[7]


def test_tabs_crlf_extra_comments_blank_lines_and_any_label(tmp_path):
    out = []
    for i, line in enumerate(EXAMPLE_LINES, start=1):
        line = line.replace("LEFT CAMERA", "upper camera  (serial 123)").replace("RIGHT CAMERA", "LOWER")
        if not line.startswith("#"):
            line = "\t" + "\t ".join(line.split()) + "   # trailing comment"
        out += [line, "", "#   an extra comment"] if i in (3, 8, 11, 15, 33) else [line]
    path = tmp_path / "crlf.pts"
    path.write_bytes(("\r\n".join(out) + "\r\n").encode())
    station, labels = read_pts_with_labels(path)
    ref = read_pts(EXAMPLE)
    assert labels == ["upper camera (serial 123)", "LOWER"]
    for a, b in zip(ref.views, station.views):
        np.testing.assert_array_equal(a.object_points, b.object_points)
        np.testing.assert_array_equal(a.image_points, b.image_points)
        assert a.image_size == b.image_size
    np.testing.assert_array_equal(ref.T_world_tcp, station.T_world_tcp)


def test_block_without_label_and_zero_points(tmp_path):
    path = tmp_path / "p.pts"
    path.write_text("CIP\n0 0 0 1 2 3\n640 480\n0\n# second\n640 480\n1\n1 2 3 4 5\n"
                    "# a note\n# Third Camera\n# another note\n1 1\n0\n")
    station, labels = read_pts_with_labels(path)
    assert labels == ["", "second", "Third Camera"]
    assert [v.n_points for v in station.views] == [0, 1, 0]
    np.testing.assert_array_equal(station.T_world_tcp, transform_from_Rt(np.eye(3), [1, 2, 3]))


# ------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------

def _random_station(rng: np.random.Generator, counts=(7, 0, 13), name="s", tcp=True, sizes=None) -> Station:
    """Random numbers of every magnitude; ``sizes`` the image size per camera (default random: a folder
    of stations needs one size per camera)."""
    views = []
    for c, n in enumerate(counts):
        mag = 10.0 ** rng.uniform(-6, 6, size=(n, 5))
        data = rng.choice([-1.0, 1.0], size=(n, 5)) * mag * rng.random((n, 5))
        size = sizes[c] if sizes is not None else (int(rng.integers(1, 5000)), int(rng.integers(1, 5000)))
        views.append(View(data[:, :3], data[:, 3:], size))
    T = None
    if tcp:
        rx, rz = rng.uniform(-180, 180, 2)
        ry = rng.uniform(-89.9, 89.9)
        R = _rot("z", rz) @ _rot("y", ry) @ _rot("x", rx)
        T = transform_from_Rt(R, rng.normal(scale=1000, size=3))
    return Station(views, T, name)


def _assert_same_station(a: Station, b: Station) -> None:
    assert len(a.views) == len(b.views)
    for va, vb in zip(a.views, b.views):
        assert va.image_size == vb.image_size
        np.testing.assert_allclose(vb.object_points, va.object_points, rtol=1e-12, atol=0)
        np.testing.assert_allclose(vb.image_points, va.image_points, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(vb.point_ids, np.arange(va.n_points))
    Ta = np.eye(4) if a.T_world_tcp is None else a.T_world_tcp
    scale = max(1.0, np.abs(Ta[:3, 3]).max())
    np.testing.assert_allclose(b.T_world_tcp[:3, :3], Ta[:3, :3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.T_world_tcp[:3, 3], Ta[:3, 3], rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("seed", range(5))
def test_write_read_round_trip_random_station(tmp_path, seed):
    rng = np.random.default_rng(seed)
    station = _random_station(rng, counts=(7, 0, 13, int(rng.integers(1, 50))))
    path = write_pts(tmp_path / "x.pts", station)
    back, labels = read_pts_with_labels(path)
    _assert_same_station(station, back)
    assert labels == [f"CAM{i} CAMERA" for i in range(4)]
    assert back.name == "x"


@pytest.mark.parametrize("angles", [(10, 90, 30), (10, -90, -30), (180, 0, -180), (0, 0, 0)])
def test_round_trip_special_angles(tmp_path, angles):
    rx, ry, rz = angles
    T = transform_from_Rt(_rot("z", rz) @ _rot("y", ry) @ _rot("x", rx), [1.5, -2.5, 3.5])
    station = Station([View(np.zeros((1, 3)), np.ones((1, 2)), (10, 10))], T)
    _assert_same_station(station, read_pts(write_pts(tmp_path / "a.pts", station)))


def test_station_without_tcp_is_written_as_a_marked_identity_and_read_back_as_none(tmp_path):
    station = _random_station(np.random.default_rng(9), counts=(3,), tcp=False)
    path = write_pts(tmp_path / "a.pts", station)
    lines = path.read_text().splitlines()
    # the format needs the line: the identity is written, and a header comment says it is a placeholder
    assert "# rigcal: no world->TCP reading" in lines
    assert [float(x) for x in lines[lines.index("#World to TCP") + 1].split()] == [0.0] * 6
    assert read_pts(path).T_world_tcp is None
    # a user who writes the robot's reading into the placeholder line gets that reading back
    text = path.read_text().replace(lines[lines.index("#World to TCP") + 1], "  10 20 30 100 200 300", 1)
    path.write_text(text)
    T = read_pts(path).T_world_tcp
    assert T is not None and np.allclose(T[:3, 3], [100, 200, 300])
    # a real identity reading (no marker) stays a reading
    station.T_world_tcp = np.eye(4)
    np.testing.assert_array_equal(read_pts(write_pts(tmp_path / "b.pts", station)).T_world_tcp, np.eye(4))


def test_folder_round_trip_natural_order(tmp_path):
    rng = np.random.default_rng(1)
    stations = [_random_station(rng, counts=(4, 5), name=f"st{i}", sizes=[(720, 576), (640, 480)]) for i in range(12)]
    ds = Dataset(stations, camera_names=["left", "right"])
    paths = write_pts_folder(ds, tmp_path / "new", project="shot")
    assert [p.name for p in paths] == [f"shot{i}.pts" for i in range(12)]
    back = read_pts_folder([tmp_path / "new"])
    assert back.camera_names == ["left", "right"]
    # shot2.pts before shot10.pts, and each station keeps its own name through the files
    assert [s.name for s in back.stations] == [f"st{i}" for i in range(12)]
    for a, b in zip(stations, back.stations):
        _assert_same_station(a, b)
    # explicit files in any order, a single folder argument, and duplicates
    files = [tmp_path / "new" / f"shot{i}.pts" for i in (11, 3, 0, 10, 2)]
    again = read_pts_folder(files + [files[0]])
    assert [s.name for s in again.stations] == ["st0", "st2", "st3", "st10", "st11"]   # natural file order
    assert read_pts_folder(tmp_path / "new").n_stations == 12


def test_folder_with_mixed_projects_is_sorted(tmp_path):
    station = _random_station(np.random.default_rng(2), counts=(2,))
    for name in ("b0", "a10", "a2", "b1"):
        write_pts(tmp_path / f"{name}.pts", station)
    (tmp_path / "notes.txt").write_text("not a point file")
    ds = read_pts_folder([tmp_path])
    assert [s.name for s in ds.stations] == ["a2", "a10", "b0", "b1"]
    assert ds.camera_names == ["cam0"]


def test_manual_labels_give_camera_names(tmp_path):
    ds = read_pts_folder([EXAMPLE])
    assert ds.camera_names == ["left", "right"]


@pytest.mark.parametrize("labels, names", [
    (["LEFT CAMERA", "RIGHT CAMERA"], ["left", "right"]),
    (["Upper", "lower camera"], ["upper", "lower"]),
    (["CAMERA 0", "CAMERA 1"], ["cam0", "cam1"]),
    (["", "RIGHT"], ["cam0", "cam1"]),
    ([], []),
])
def test_camera_names_from_labels(labels, names):
    assert camera_names_from_labels(labels) == names


# ------------------------------------------------------------------------------------------
# malformed input
# ------------------------------------------------------------------------------------------

def _set(lineno: int, text: str):
    return lambda lines: lines[:lineno - 1] + [text] + lines[lineno:]


def _field(lineno: int, k: int, text: str):
    def edit(lines):
        f = lines[lineno - 1].split()
        f[k] = text
        return _set(lineno, "   ".join(f))(lines)
    return edit


def _delete(lineno: int):
    return lambda lines: lines[:lineno - 1] + lines[lineno:]


def _truncate(n: int):
    return lambda lines: lines[:n]


# (case id, edit of the example's lines, expected 1-based line of the error, words in the message)
MALFORMED = [
    ("left count too large", _set(11, "7"), 11, "declares 7 points"),
    ("left count too small", _set(11, "5"), 19, "extra point line"),
    ("right count too large", _set(27, "9"), 27, "ends after 6"),
    ("right count too small", _set(27, "4"), 34, "extra point line"),
    ("non-numeric field", _field(16, 3, "147.3x5"), 16, "not a number"),
    ("comma decimal", _field(30, 0, "40,08"), 30, "not a number"),
    ("underscore number", _field(30, 0, "1_0"), 30, "not a plain decimal"),
    ("nan field", _field(17, 4, "nan"), 17, "NaN"),
    ("inf field", _field(31, 2, "inf"), 31, "infinite"),
    ("minus infinity", _field(32, 0, "-Infinity"), 32, "infinite"),
    ("overflow", _field(32, 1, "1e999"), 32, "out of the range"),
    ("four fields", _field(15, 4, ""), 15, "5 fields"),
    ("six fields", _set(15, EXAMPLE_LINES[14] + "  1.0"), 15, "5 fields"),
    ("missing world->TCP line", _delete(3), 7, "world->TCP"),
    ("world->TCP with 5 numbers", _field(3, 5, ""), 3, "world->TCP"),
    ("world->TCP not numeric", _field(3, 1, "abc"), 3, "world->TCP"),
    ("world->TCP nan", _field(3, 0, "NaN"), 3, "NaN"),
    ("missing magic word", _delete(1), 2, "magic word"),
    ("file ends before the count", _truncate(24), 24, "number of points"),
    ("file ends after the count", _truncate(27), 27, "ends after 0"),
    ("file ends inside the points", _truncate(32), 27, "ends after 3"),
    ("no camera block", _truncate(3), 3, "no camera block"),
    ("negative count", _set(11, "-6"), 11, "negative"),
    ("negative width", _set(8, "-720 576"), 8, "negative"),
    ("fractional size", _set(24, "720.0 576"), 24, "not an integer"),
    ("size with three fields", _set(24, "720 576 3"), 24, "2 integers"),
    ("count not an integer", _set(11, "six"), 11, "not an integer"),
]


@pytest.mark.parametrize("edit, line, words", [c[1:] for c in MALFORMED], ids=[c[0] for c in MALFORMED])
def test_malformed_raises_format_error_with_line(tmp_path, edit, line, words):
    path = tmp_path / "shot3.pts"
    path.write_text("\n".join(edit(list(EXAMPLE_LINES))) + "\n")
    with pytest.raises(FormatError) as exc:
        read_pts(path)
    assert_format_error(exc, path, line)
    assert words in exc.value.message


@pytest.mark.parametrize("content, words", [
    (b"", "empty"), (b"  \n\t\r\n", "empty"), (b"# only\n# comments\n", "only comments"),
    (b"\xff\xfe\x00binary", "not UTF-8 text"), (b"12 13\n", "magic word")])
def test_empty_or_junk_file(tmp_path, content, words):
    path = tmp_path / "e.pts"
    path.write_bytes(content)
    with pytest.raises(FormatError) as exc:
        read_pts(path)
    assert words in exc.value.message
    assert "\n" not in str(exc.value) and "e.pts" in str(exc.value)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(FormatError) as exc:
        read_pts(tmp_path / "nope.pts")
    assert_format_error(exc, tmp_path / "nope.pts", None)
    with pytest.raises(FormatError) as exc:
        read_pts(tmp_path)
    assert "folder" in str(exc.value)
    with pytest.raises(FormatError) as exc:
        read_pts_folder([tmp_path / "nope"])
    assert_format_error(exc, tmp_path / "nope", None)


def test_unreadable_file(tmp_path, monkeypatch):
    path = tmp_path / "locked.pts"
    path.write_text(EXAMPLE.read_text())

    def refuse(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", refuse)   # as root, chmod 0 would not stop us
    with pytest.raises(FormatError) as exc:
        read_pts(path)
    assert_format_error(exc, path, None)
    assert "Permission denied" in exc.value.message


def test_folder_without_pts_files(tmp_path):
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(FormatError) as exc:
        read_pts_folder([tmp_path])
    assert "no .pts files" in str(exc.value) and "\n" not in str(exc.value)


def test_a_camera_with_two_image_sizes_in_a_folder_is_refused(tmp_path):
    rng = np.random.default_rng(4)
    write_pts(tmp_path / "shot0.pts", _random_station(rng, counts=(3, 3), sizes=[(640, 480), (800, 600)]))
    write_pts(tmp_path / "shot1.pts", _random_station(rng, counts=(3, 3), sizes=[(640, 480), (600, 800)]))
    with pytest.raises(FormatError) as exc:
        read_pts_folder([tmp_path])
    assert_format_error(exc, tmp_path / "shot1.pts", None)
    assert "camera 2 (RIGHT CAMERA) has images of 600x800 pixels, but 800x600 in" in exc.value.message


def test_folder_with_different_camera_counts(tmp_path):
    rng = np.random.default_rng(3)
    sizes = [(640, 480)] * 3
    write_pts(tmp_path / "shot0.pts", _random_station(rng, counts=(3, 3), sizes=sizes))
    write_pts(tmp_path / "shot1.pts", _random_station(rng, counts=(3, 3), sizes=sizes))
    write_pts(tmp_path / "shot2.pts", _random_station(rng, counts=(3, 3, 3), sizes=sizes))
    with pytest.raises(FormatError) as exc:
        read_pts_folder([tmp_path])
    assert_format_error(exc, tmp_path / "shot2.pts", None)
    assert exc.value.message == f"3 cameras, but {tmp_path / 'shot0.pts'} has 2"


def test_error_in_folder_names_the_file(tmp_path):
    write_pts(tmp_path / "shot0.pts", read_pts(EXAMPLE))
    lines = list(EXAMPLE_LINES)
    lines[15] = lines[15].replace("147.325", "oops")
    (tmp_path / "shot1.pts").write_text("\n".join(lines))
    with pytest.raises(FormatError) as exc:
        read_pts_folder([tmp_path])
    assert_format_error(exc, tmp_path / "shot1.pts", 16)


def test_format_error_str_is_one_line():
    assert str(FormatError("a/b.pts", 3, "bad\nthing")) == "a/b.pts:3: bad thing"
    assert str(FormatError("a/b.pts", None, "gone")) == "a/b.pts: gone"
    assert isinstance(FormatError("p", 1, "m"), ValueError)


# ------------------------------------------------------------------------------------------
# writing safely
# ------------------------------------------------------------------------------------------

def test_never_overwrites_unless_asked(tmp_path):
    path = tmp_path / "shot0.pts"
    path.write_text("keep me")
    station = read_pts(EXAMPLE)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_pts(path, station)
    assert path.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shot0.pts"]
    write_pts(path, station, overwrite=True)
    assert read_pts(path).views[0].n_points == 6


def test_invalid_data_writes_nothing(tmp_path):
    station = read_pts(EXAMPLE)
    station.views[1].image_points[2, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        write_pts(tmp_path / "a.pts", station)
    bad_pose = Station([View(np.zeros((1, 3)), np.zeros((1, 2)), (1, 1))], 2 * np.eye(4))
    with pytest.raises(ValueError):
        write_pts(tmp_path / "b.pts", bad_pose)
    with pytest.raises(ValueError, match="labels"):
        write_pts(tmp_path / "c.pts", read_pts(EXAMPLE), labels=["ONLY ONE"])
    assert list(tmp_path.iterdir()) == []


def test_folder_write_is_all_or_nothing(tmp_path, monkeypatch):
    rng = np.random.default_rng(4)
    ds = Dataset([_random_station(rng, counts=(2,)) for _ in range(4)])
    (tmp_path / "shot2.pts").write_text("keep")
    with pytest.raises(FileExistsError, match="shot2.pts"):
        write_pts_folder(ds, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shot2.pts"]
    assert (tmp_path / "shot2.pts").read_text() == "keep"

    # a failure while moving the third file into place removes what was placed, and the temps
    real_place = textfile._place
    calls = []

    def failing_place(tmp, target, overwrite):
        calls.append(target)
        if len(calls) == 3:
            raise OSError("disk full")
        real_place(tmp, target, overwrite)

    monkeypatch.setattr(textfile, "_place", failing_place)
    out = tmp_path / "out"
    with pytest.raises(OSError, match="disk full"):
        write_pts_folder(ds, out)
    assert list(out.iterdir()) == []


def test_format_pts_layout():
    station = Station([View([[1.0, 2.0, 0.0]], [[3.25, 4.5]], (720, 576))], None)
    text = format_pts(station, labels=["LEFT CAMERA"])
    assert text.splitlines() == [
        "CIP", "# rigcal: no world->TCP reading", "#World to TCP",
        "          0.0          0.0          0.0          0.0          0.0          0.0",
        "#", "# LEFT CAMERA", "#", "# WIDTH  HEIGHT", "         720         576", "# ",
        "# Number of Points", "           1", "# GRID Coordinates            PIXEL Coordinates",
        "# x    y    z                  x          y",
        "          1.0          2.0          0.0         3.25          4.5"]
    with pytest.raises(ValueError):
        format_pts(station, magic="two words")


# ------------------------------------------------------------------------------------------
# point ids as "# id N" comments, header comments (rigcal extensions)
# ------------------------------------------------------------------------------------------

def _partial_station() -> Station:
    rng = np.random.default_rng(7)
    partial = View(rng.random((5, 3)) * 100, rng.random((5, 2)) * 600, (640, 480), point_ids=[3, 4, 9, 10, 27])
    full = View(rng.random((4, 3)) * 100, rng.random((4, 2)) * 600, (640, 480))
    return Station([partial, full], None, "p")


def test_partial_ids_round_trip_and_full_views_stay_plain(tmp_path):
    station = _partial_station()
    path = write_pts(tmp_path / "shot0.pts", station)
    lines = path.read_text().splitlines()
    points = [ln for ln in lines if len(ln.split("#")[0].split()) == 5]
    assert [ln.split("#")[1].strip() for ln in points[:5]] == ["id 3", "id 4", "id 9", "id 10", "id 27"]
    assert all("#" not in ln for ln in points[5:])          # ids 0..n-1: no comment, as before
    back = read_pts(path)
    np.testing.assert_array_equal(back.views[0].point_ids, [3, 4, 9, 10, 27])
    np.testing.assert_array_equal(back.views[1].point_ids, np.arange(4))
    for a, b in zip(station.views, back.views):
        np.testing.assert_array_equal(a.object_points, b.object_points)
        np.testing.assert_array_equal(a.image_points, b.image_points)


def test_ids_survive_a_folder_round_trip_into_observations(tmp_path):
    ds = Dataset([_partial_station(), _partial_station()], ["left", "right"])
    write_pts_folder(ds, tmp_path)
    obs = read_pts_folder(tmp_path).observations()
    np.testing.assert_array_equal(obs.point_id[:9], [3, 4, 9, 10, 27, 0, 1, 2, 3])


def test_ids_with_tabs_and_spacing_variants(tmp_path):
    path = tmp_path / "p.pts"
    path.write_text("CIP\n0 0 0 0 0 0\n640 480\n2\n1 2 0 3 4\t#id 8\n5 6 0 7 8 #  ID   2  \n")
    np.testing.assert_array_equal(read_pts(path).views[0].point_ids, [8, 2])


def test_other_trailing_comments_are_not_ids(tmp_path):
    path = tmp_path / "p.pts"
    path.write_text("CIP\n0 0 0 0 0 0\n640 480\n2\n1 2 0 3 4 # identity of nothing\n5 6 0 7 8 # note\n")
    np.testing.assert_array_equal(read_pts(path).views[0].point_ids, [0, 1])


@pytest.mark.parametrize("lines, bad_line, words", [
    (["1 2 0 3 4 # id 8", "5 6 0 7 8"], 6, "no '# id N' comment"),       # ids on some lines only
    (["1 2 0 3 4", "5 6 0 7 8 # id 3"], 5, "no '# id N' comment"),
    (["1 2 0 3 4 # id 8", "5 6 0 7 8 # id 8"], 6, "repeats the id of line 5"),
    (["1 2 0 3 4 # id -1", "5 6 0 7 8 # id 2"], 5, "negative"),
    (["1 2 0 3 4 # id x", "5 6 0 7 8 # id 2"], 5, "point id"),
    (["1 2 0 3 4 # id 1 2", "5 6 0 7 8 # id 2"], 5, "'# id N'"),
])
def test_malformed_ids_are_refused_with_the_line(tmp_path, lines, bad_line, words):
    path = tmp_path / "p.pts"
    path.write_text("CIP\n0 0 0 0 0 0\n640 480\n2\n" + "\n".join(lines) + "\n")
    with pytest.raises(FormatError) as exc:
        read_pts(path)
    assert_format_error(exc, path, bad_line)
    assert words in str(exc.value)


def test_writer_refuses_ids_the_reader_would_refuse(tmp_path):
    for ids in ([1, 1, 2], [-1, 0, 1]):
        station = Station([View(np.zeros((3, 3)), np.zeros((3, 2)), (10, 10), point_ids=ids)])
        with pytest.raises(ValueError, match="point id"):
            write_pts(tmp_path / "x.pts", station)
        assert not (tmp_path / "x.pts").exists()


def test_header_comments_round_trip(tmp_path):
    from rigcal.io import read_pts_file

    station = _partial_station()
    path = write_pts(tmp_path / "shot0.pts", station, comments=["rigcal station: 7", "two\nlines"])
    lines = path.read_text().splitlines()
    assert lines[:5] == ["CIP", "# rigcal station: 7", "# two lines", "# rigcal: no world->TCP reading",
                         "#World to TCP"]
    f = read_pts_file(path)
    assert f.comments == ["rigcal station: 7", "two lines", "rigcal: no world->TCP reading"] and f.magic == "CIP"
    # the recorded key names the station, not the file stem; the placeholder pose reads back as None
    assert f.station.name == "7" and f.station.T_world_tcp is None
    assert f.labels == ["LEFT CAMERA", "RIGHT CAMERA"]
    assert read_pts_file(EXAMPLE).comments == []
    ds = Dataset([station, station], ["left", "right"])
    write_pts_folder(ds, tmp_path / "f", comments=[["a"], ["b"]])
    # the station's name is not the file stem: it is recorded, and read back
    assert read_pts_file(tmp_path / "f" / "shot1.pts").comments == ["rigcal station: p", "b",
                                                                    "rigcal: no world->TCP reading"]
    assert read_pts_file(tmp_path / "f" / "shot1.pts").station.name == "p"
    with pytest.raises(ValueError, match="comment lists"):
        write_pts_folder(ds, tmp_path / "g", comments=[["a"]])


def test_views_and_stations_check_their_shapes():
    # a planar target given without z is z = 0; anything else that does not fit is refused, not reshaped
    v = View(np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([[1.0, 2.0], [3.0, 4.0]]), (64, 48))
    np.testing.assert_array_equal(v.object_points, [[0, 0, 0], [20, 0, 0]])
    with pytest.raises(ValueError, match=r"View: object_points must have shape \(n, 3\), got \(4, 4\)"):
        View(np.zeros((4, 4)), np.zeros((4, 2)), (64, 48))
    with pytest.raises(ValueError, match=r"View: image_points must have shape \(n, 2\), got \(2, 3\)"):
        View(np.zeros((3, 3)), np.zeros((2, 3)), (64, 48))
    with pytest.raises(ValueError, match="6 object points but 4 image points"):
        View(np.zeros((6, 3)), np.zeros((4, 2)), (64, 48))
    assert View(np.zeros((0,)), np.zeros((0,)), (64, 48)).n_points == 0
    with pytest.raises(ValueError, match=r"Station: T_world_tcp must be a 4x4 transform: shape \(4, 4\), got \(3, 3\)"):
        Station([v], np.eye(3))


def test_stations_of_two_folders_with_the_same_file_names_get_distinct_names(tmp_path):
    rng = np.random.default_rng(5)
    for folder in ("day1", "day2"):
        (tmp_path / folder).mkdir()
        write_pts(tmp_path / folder / "shot0.pts", _random_station(rng, counts=(3,), sizes=[(640, 480)]))
    ds = read_pts_folder([tmp_path / "day1", tmp_path / "day2"])
    assert ds.station_names == ["day1/shot0", "day2/shot0"]
    assert read_pts_folder(tmp_path / "day1").station_names == ["shot0"]      # alone: its own name



# ----------------------------------------------------------------------------------------------
# the vectorised point-block path gives exactly what the token path gives, or steps aside
# ----------------------------------------------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as hs  # noqa: E402

from rigcal.io.numbers import parse_floats  # noqa: E402
from rigcal.io.pts import _fast_point_block  # noqa: E402

_FORMATS = (repr, lambda x: f"{x:.17g}", lambda x: f"{x:e}", lambda x: f"{x:+.3f}", lambda x: f"{x:.0f}.")


@settings(max_examples=60, deadline=None)
@given(hs.lists(hs.lists(hs.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12),
                         min_size=5, max_size=5), min_size=1, max_size=30),
       hs.integers(0, len(_FORMATS) - 1), hs.sampled_from([" ", "\t", "   ", " \t "]), hs.booleans())
def test_fast_point_block_values_equal_the_token_parser_to_the_bit(rows, fmt, sep, with_ids):
    fmt_fn = _FORMATS[fmt]
    chunk = [sep + sep.join(fmt_fn(x) for x in row) + (f"  # id {3 * i + 1}" if with_ids else "")
             for i, row in enumerate(rows)]
    fast = _fast_point_block(chunk)
    assert fast is not None
    values, ids = fast
    tokens = [t for line in chunk for t in line.partition("#")[0].split()]
    expected = parse_floats(tokens).reshape(len(rows), 5)
    assert values.tobytes() == expected.tobytes()
    if with_ids:
        assert ids.tolist() == [3 * i + 1 for i in range(len(rows))]
    else:
        assert ids is None


@pytest.mark.parametrize("chunk", [
    ["1 2 3 4 nan"], ["1 2 3 4 inf"], ["1 2 3 4 1e999"], ["1,5 2 3 4 5"], ["1 2 3 4"], ["1 2 3 4 5 6"],
    ["1 2 3 4 5", ""], ["1 2 3 4 5 # id 1", "1 2 3 4 5"], ["1 2 3 4 5 # id 1", "1 2 3 4 5 # id 1"],
    ["1 2 3 4 5 # id 99999999999"], ["1 2 3 4 5 # note"], ["1 2 3 4 1_0"], ["1 2 3 4 ５"], ["1 2 3 4 e5"],
    ["1 2 3 4 5.5.5"], ["1 2 3 4 5\x0b"],
], ids=lambda c: repr(c)[:30])
def test_fast_point_block_steps_aside_for_anything_unusual(chunk):
    """The line-by-line parser then reads the block and names what is wrong (or takes it)."""
    assert _fast_point_block(chunk) is None
