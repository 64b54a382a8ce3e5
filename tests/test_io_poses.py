"""Robot pose files (rigcal.io.poses): CSV (quaternion and CalLab Euler layouts), ROS-industrial
YAML folders, units, every malformed input, and the real hand-eye data sets of ../shared/data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_detect_real import _shared_data  # the shared-data location (RIGCAL_SHARED_DATA or ../shared/data)

from rigcal.errors import FormatError
from rigcal.geometry import transform_from_Rt
from rigcal.io.poses import RobotPoses, format_poses_csv, read_poses, write_poses_csv


def _rot(axis: str, deg: float) -> np.ndarray:
    """Elementary rotation written out independently of rigcal.geometry."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _write(path: Path, text: str) -> Path:
    path.write_bytes(text.encode("utf-8"))
    return path


def assert_format_error(exc: pytest.ExceptionInfo, path: Path, line: int | None, *words: str) -> None:
    """One-line ``file:line: message`` naming ``path`` and ``line``, whose message has ``words``."""
    e = exc.value
    text = str(e)
    assert type(e) is FormatError
    assert "\n" not in text and "\r" not in text
    assert e.path == str(path) and e.line == line
    assert text.startswith(f"{path}: " if line is None else f"{path}:{line}: ")
    for w in words:
        assert w.lower() in e.message.lower(), (w, text)


def _random_poses(n: int, seed: int, scale: float = 500.0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    return [transform_from_Rt(R[i], rng.uniform(-scale, scale, 3)) for i in range(n)]


# ------------------------------------------------------------------------------------------
# CSV, quaternion layout
# ------------------------------------------------------------------------------------------

def test_csv_quaternion_layout(tmp_path):
    h = np.sqrt(0.5)
    f = _write(tmp_path / "poses.csv",
               "# robot readings\r\n"
               "\r\n"
               "  Station ,QW, qx , qy, qz,  X, y, Z\r\n"          # any order, any case, spaces
               f"a,{h},0,0,{h},100,-20.5,300\r\n"
               "  # a comment between poses\r\n"
               "b , 1, 0, 0, 0, 0, 0, 0 \r\n"
               f"st 10, 0, {h}, 0, {h}, 1e-3, 2, 3\r\n")
    p = read_poses(f)
    assert isinstance(p, RobotPoses)
    assert p.stations == ["a", "b", "st 10"] and len(p) == 3
    assert p.source == str(f) and p.length_unit == "mm"
    # q = (cos 45, 0, 0, sin 45): 90 degrees about z
    np.testing.assert_allclose(p.T_world_tcp[0], transform_from_Rt(_rot("z", 90), [100, -20.5, 300]), atol=1e-15)
    np.testing.assert_array_equal(p.T_world_tcp[1], np.eye(4))
    # (0, sin 45, 0, cos 45) w-first: 180 degrees about (x + z) / sqrt 2
    R = p.T_world_tcp[2][:3, :3]
    np.testing.assert_allclose(R, Rotation.from_quat([h, 0, h, 0]).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(R @ [1, 0, 1], [1, 0, 1], atol=1e-15)
    np.testing.assert_array_equal(p.T_world_tcp[2][:3, 3], [1e-3, 2, 3])


def test_csv_quaternion_is_normalised(tmp_path):
    q = np.array([0.5, -0.5, 0.5, 0.5]) * (1 + 8e-4)                    # within the 1e-3 tolerance
    f = _write(tmp_path / "p.csv", "station,x,y,z,qw,qx,qy,qz\ns,1,2,3," + ",".join(repr(float(v)) for v in q) + "\n")
    R = read_poses(f).T_world_tcp[0][:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(R, Rotation.from_quat([-0.5, 0.5, 0.5, 0.5]).as_matrix(), atol=1e-15)


# ------------------------------------------------------------------------------------------
# CSV, CalLab Euler layout
# ------------------------------------------------------------------------------------------

def test_csv_euler_layout_is_callab_zyx(tmp_path):
    rx, ry, rz = -158.537, 5.19935, -54.5185
    t = [350.358, 50.6219, 325.064]
    expected = transform_from_Rt(_rot("z", rz) @ _rot("y", ry) @ _rot("x", rx), t)
    f = _write(tmp_path / "deg.csv", "station, rx, ry, rz, tx, ty, tz\n"
                                     f"shot0, {rx}, {ry}, {rz}, {t[0]}, {t[1]}, {t[2]}\n")
    np.testing.assert_allclose(read_poses(f).T_world_tcp[0], expected, atol=1e-12)
    # another column order, radians
    r = np.deg2rad([rx, ry, rz])
    g = _write(tmp_path / "rad.csv", "TZ,TY,TX,RZ,RY,RX,STATION\n"
                                     f"{t[2]},{t[1]},{t[0]},{float(r[2])!r},{float(r[1])!r},{float(r[0])!r},shot0\n")
    np.testing.assert_allclose(read_poses(g, angle_unit="rad").T_world_tcp[0], expected, atol=1e-12)
    # the same numbers read as degrees are another pose
    assert not np.allclose(read_poses(g).T_world_tcp[0], expected, atol=1e-3)


def test_csv_euler_single_axes(tmp_path):
    f = _write(tmp_path / "axes.csv", "station,rx,ry,rz,tx,ty,tz\n"
                                      "x,30,0,0,0,0,0\ny,0,30,0,0,0,0\nz,0,0,30,0,0,0\n")
    p = read_poses(f)
    for T, axis in zip(p.T_world_tcp, "xyz"):
        np.testing.assert_allclose(T[:3, :3], _rot(axis, 30), atol=1e-15)


# ------------------------------------------------------------------------------------------
# units
# ------------------------------------------------------------------------------------------

def test_length_units(tmp_path):
    f = _write(tmp_path / "p.csv", "station,x,y,z,qw,qx,qy,qz\na,1.5,-0.25,2,1,0,0,0\n")
    np.testing.assert_array_equal(read_poses(f).T_world_tcp[0][:3, 3], [1.5, -0.25, 2])           # CSV: mm
    np.testing.assert_array_equal(read_poses(f, length_unit="m").T_world_tcp[0][:3, 3], [0.0015, -0.00025, 0.002])
    np.testing.assert_array_equal(read_poses(f, file_unit="m").T_world_tcp[0][:3, 3], [1500, -250, 2000])
    np.testing.assert_array_equal(read_poses(f, file_unit="m", length_unit="m").T_world_tcp[0][:3, 3],
                                  [1.5, -0.25, 2])
    e = _write(tmp_path / "e.csv", "station,rx,ry,rz,tx,ty,tz\na,0,0,0,1,2,3\n")
    np.testing.assert_array_equal(read_poses(e, file_unit="m").T_world_tcp[0][:3, 3], [1000, 2000, 3000])
    d = tmp_path / "yaml"
    d.mkdir()
    _write(d / "0.yaml", "x: 1.5\ny: -0.25\nz: 2\nqx: 0\nqy: 0\nqz: 0\nqw: 1\n")
    np.testing.assert_array_equal(read_poses(d).T_world_tcp[0][:3, 3], [1500, -250, 2000])        # YAML: m
    np.testing.assert_array_equal(read_poses(d, length_unit="m").T_world_tcp[0][:3, 3], [1.5, -0.25, 2])
    np.testing.assert_array_equal(read_poses(d, file_unit="mm").T_world_tcp[0][:3, 3], [1.5, -0.25, 2])
    assert read_poses(d, length_unit="m").length_unit == "m"
    for kw in ({"length_unit": "cm"}, {"file_unit": "inch"}, {"angle_unit": "grad"}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            read_poses(f, **kw)


# ------------------------------------------------------------------------------------------
# malformed CSV
# ------------------------------------------------------------------------------------------

HEADER = "station, x, y, z, qw, qx, qy, qz\n"
GOOD = "a, 1, 2, 3, 1, 0, 0, 0\n"


@pytest.mark.parametrize("text, line, words", [
    # header problems
    ("# comment\n" + GOOD, 2, ["missing header"]),
    ("a, 1, 2, 3, 1, 0, 0, 0\nb, 1, 2, 3, 1, 0, 0, 0\n", 1, ["missing header"]),
    ("station, x, y, z, qw, qx, qy, qz, speed\n" + GOOD, 1, ["unknown column", "'speed'"]),
    ("station, x, y, z, qw, qx, qy, qz, note, speed\n" + GOOD, 1, ["'note'", "'speed'"]),
    ("station, x, y, z, qw, qx, qy\n" + GOOD, 1, ["missing column", "'qz'"]),
    ("x, y, z, qw, qx, qy, qz\n" + GOOD, 1, ["missing column", "'station'"]),
    ("station, rx, ry, rz, tx, ty\n" + GOOD, 1, ["missing column", "'tz'"]),
    ("station, x, y, z, rx, ry, rz\n" + GOOD, 1, ["mixes"]),
    ("station, x, x, y, z, qw, qx, qy, qz\n" + GOOD, 1, ["'x'", "twice"]),
    ("station, , x, y, z, qw, qx, qy, qz\n" + GOOD, 1, ["empty column name"]),
    ("station, name, id\n" + GOOD, 1, ["no pose column"]),
    # data problems
    (HEADER + GOOD + "b, 1, 2, 3, 1, 0, 0\n", 3, ["expected 8 fields", "found 7"]),
    (HEADER + GOOD + "b, 1, 2, 3, 1, 0, 0, 0, 9\n", 3, ["found 9"]),
    (HEADER + "a, 1, 2, 3, 1, 0, 0, 0,\n", 2, ["found 9"]),
    (HEADER + GOOD + "b, 1, two, 3, 1, 0, 0, 0\n", 3, ["column 'y'", "'two'", "not a number"]),
    (HEADER + "b, 1, 2, 3, 1, 0, 0, 0 # note\n", 2, ["column 'qz'"]),
    (HEADER + GOOD + "b, 1, 2, nan, 1, 0, 0, 0\n", 3, ["column 'z'", "nan"]),
    (HEADER + GOOD + "b, 1, 2, 3, 1, inf, 0, 0\n", 3, ["column 'qx'", "infinite"]),
    (HEADER + GOOD + "b, 1, 2, 3, 1, 0, 0, -Infinity\n", 3, ["column 'qz'", "infinite"]),
    (HEADER + GOOD + "b, 1, 2, 1e999, 1, 0, 0, 0\n", 3, ["column 'z'", "range"]),
    (HEADER + GOOD + "\n# c\n" + GOOD, 5, ["duplicate station 'a'", "line 2"]),
    (HEADER + "a, 1, 2, 3, 1.2, 0, 0, 0\n" + GOOD, 2, ["quaternion"]),            # the first error in line order
    (HEADER + ", 1, 2, 3, 1, 0, 0, 0\n", 2, ["station name is empty"]),
    (HEADER + GOOD + "b, 1, 2, 3, 2, 0, 0, 0\n", 3, ["quaternion", "norm 2"]),
    (HEADER + GOOD + "b, 1, 2, 3, 0.9, 0, 0, 0\n", 3, ["quaternion", "norm 0.9"]),
    (HEADER + "b, 1, 2, 3, 0, 0, 0, 0\n", 2, ["quaternion", "norm 0"]),
    (HEADER + "b, 1, 2, 3, 0.5, 0.5, 0.5, 0.503\n", 2, ["quaternion"]),          # |norm - 1| = 1.5e-3
    ("station, rx, ry, rz, tx, ty, tz\nb, 1, 2, 3, 4, 5, x\n", 2, ["column 'tz'", "'x'"]),
    ("station, rx, ry, rz, tx, ty, tz\nb, 1, 2, 3, 4, 5\n", 2, ["expected 7 fields"]),
    # nothing there
    (HEADER, 1, ["no poses"]),
    ("# only a comment\n\n# and another\n", None, ["no header"]),
    ("   \n\n", None, ["empty"]),
    ("", None, ["empty"]),
])
def test_csv_errors(tmp_path, text, line, words):
    f = _write(tmp_path / "bad.csv", text)
    with pytest.raises(FormatError) as exc:
        read_poses(f)
    assert_format_error(exc, f, line, *words)


def test_csv_errors_line_numbers_with_crlf_and_bom(tmp_path):
    f = _write(tmp_path / "bom.csv", "\ufeffStation,X,Y,Z,QW,QX,QY,QZ\r\n\r\na,1,2,3,1,0,0,0\r\nb,1,2,3,1,0,0\r\n")
    with pytest.raises(FormatError) as exc:
        read_poses(f)
    assert_format_error(exc, f, 4, "found 7")
    _write(f, "\ufeffStation,X,Y,Z,QW,QX,QY,QZ\r\na,1,2,3,1,0,0,0\r\n")
    assert read_poses(f).stations == ["a"]


def test_missing_paths(tmp_path):
    for p in (tmp_path / "nothing.csv", tmp_path / "no_folder"):
        with pytest.raises(FormatError) as exc:
            read_poses(p)
        assert_format_error(exc, p, None, "no such file or folder")


# ------------------------------------------------------------------------------------------
# YAML folders
# ------------------------------------------------------------------------------------------

def _yaml(t=(0.1, 0.2, 0.3), q_xyzw=(0.0, 0.0, 0.0, 1.0)) -> str:
    return "".join(f"{k}: {float(v)!r}\n" for k, v in zip(("x", "y", "z", "qx", "qy", "qz", "qw"), (*t, *q_xyzw)))


def test_yaml_folder_order_names_and_values(tmp_path):
    d = tmp_path / "poses"
    d.mkdir()
    rng = np.random.default_rng(3)
    truth = {}
    for i in (0, 1, 2, 10, 11, 3):
        t = rng.uniform(-1, 1, 3)
        q = Rotation.random(random_state=i).as_quat()                     # x, y, z, w
        truth[str(i)] = (t, q)
        _write(d / f"{i}.yaml", _yaml(t, q))
    _write(d / "notes.txt", "not a pose")                                 # other files are ignored
    p = read_poses(d)
    assert p.stations == ["0", "1", "2", "3", "10", "11"]
    assert p.source == str(d)
    for name, T in zip(p.stations, p.T_world_tcp):
        t, q = truth[name]
        np.testing.assert_allclose(T[:3, 3], t * 1000, rtol=1e-15)
        np.testing.assert_allclose(T[:3, :3], Rotation.from_quat(q).as_matrix(), atol=1e-15)


def test_yaml_accepted_variants(tmp_path):
    d = tmp_path / "v"
    d.mkdir()
    # keys in any order, no final newline, CRLF, comments, document markers, '.yml'
    _write(d / "0.yaml", "x: 0.1\ny: 0.2\nz: 0.3\nqz: 0\nqx: 0\nqw: 1\nqy: 0")
    _write(d / "1.yml", "%s---\r\n# pose 1\r\nx: 0.1   # metres\r\ny: 0.2\r\nz: 0.3\r\n\r\n"
                        "qx: 0\r\nqy: 0\r\nqz: 0\r\nqw: 1\r\n...\r\n" % "# header comment\r\n")
    _write(d / "2.yaml", "x : 0.1\ny:\t0.2\nz:    0.3\nqx: -0.0\nqy: +0\nqz: .0\nqw: 1.0e0\n")
    p = read_poses(d)
    assert p.stations == ["0", "1", "2"]
    for T in p.T_world_tcp:
        np.testing.assert_allclose(T, transform_from_Rt(np.eye(3), [100, 200, 300]), atol=1e-13)


@pytest.mark.parametrize("text, line, words", [
    (_yaml() + "frame: base\n", 8, ["unknown key 'frame'"]),
    (_yaml().replace("qw: 1.0\n", ""), None, ["missing key", "qw"]),
    (_yaml().replace("x: 0.1\n", "").replace("y: 0.2\n", ""), None, ["missing key", "x, y"]),
    (_yaml() + "x: 0.5\n", 8, ["'x' appears twice", "line 1"]),
    ("position:\n  x: 0.1\n", 1, ["unknown key 'position'"]),
    ("x: 0.1\n  y: 0.2\n", 2, ["indented"]),
    ("x: 0.1\n\ty: 0.2\n", 2, ["indented"]),
    ("- 0.1\n- 0.2\n", 1, ["key: value"]),
    ("x 0.1\n", 1, ["key: value"]),
    ("{x: 0.1, y: 0.2}\n", 1, ["key: value"]),
    ("x: 0.1\ny:\n", 2, ["'y' has no value"]),
    (_yaml().replace("y: 0.2", 'y: "0.2"'), 2, ["key 'y'", "not a number"]),
    (_yaml().replace("y: 0.2", "y: [0.2]"), 2, ["key 'y'", "not a number"]),
    (_yaml().replace("z: 0.3", "z: abc"), 3, ["key 'z'", "'abc'", "not a number"]),
    (_yaml().replace("z: 0.3", "z: .nan"), 3, ["key 'z'", "nan"]),
    (_yaml().replace("z: 0.3", "z: nan"), 3, ["key 'z'", "nan"]),
    (_yaml().replace("qx: 0.0", "qx: -.inf"), 4, ["key 'qx'", "infinite"]),
    (_yaml().replace("qw: 1.0", "qw: 1.5"), 4, ["quaternion", "norm 1.5"]),     # names the first q line
    (_yaml().replace("qw: 1.0", "qw: 0.0"), 4, ["quaternion", "norm 0"]),
    (_yaml() + "---\n" + _yaml(), 8, ["second YAML document"]),
    (_yaml() + "...\nx: 1\n", 9, ["after the end"]),
    ("\n\n", None, ["empty"]),
])
def test_yaml_errors(tmp_path, text, line, words):
    d = tmp_path / "poses"
    d.mkdir()
    _write(d / "0.yaml", _yaml())
    bad = _write(d / "1.yaml", text)
    with pytest.raises(FormatError) as exc:
        read_poses(d)
    assert_format_error(exc, bad, line, *words)


def test_yaml_folder_errors(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FormatError) as exc:
        read_poses(empty)
    assert_format_error(exc, empty, None, "no .yaml pose files")
    _write(empty / "0.txt", _yaml())
    with pytest.raises(FormatError) as exc:
        read_poses(empty)
    assert_format_error(exc, empty, None, "no .yaml pose files")
    # the same station twice
    dup = tmp_path / "dup"
    dup.mkdir()
    _write(dup / "0.yaml", _yaml())
    second = _write(dup / "0.yml", _yaml())
    with pytest.raises(FormatError) as exc:
        read_poses(dup)
    assert_format_error(exc, second, None, "duplicate station '0'", "0.yaml")
    # a single YAML file is not a folder of poses
    with pytest.raises(FormatError) as exc:
        read_poses(dup / "0.yaml")
    assert_format_error(exc, dup / "0.yaml", None, "folder")


# ------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------

def test_write_read_round_trip(tmp_path):
    T = _random_poses(25, seed=5)
    T[3] = np.eye(4)
    T[4] = transform_from_Rt(_rot("x", 180), [0.0, -0.0, 1e-9])     # quaternion w = 0
    names = [f"shot{i}" for i in range(24)] + ["last one"]
    poses = RobotPoses(stations=names, T_world_tcp=T, source="")
    path = write_poses_csv(tmp_path / "poses.csv", poses)
    assert path == tmp_path / "poses.csv"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["poses.csv"]        # no temporary left
    text = path.read_text()
    assert text.startswith("# ") and text.splitlines()[1] == "station, x, y, z, qw, qx, qy, qz"
    back = read_poses(path)
    assert back.stations == names and back.length_unit == "mm"
    for a, b in zip(T, back.T_world_tcp):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * 500)            # translations up to 500 mm
        np.testing.assert_allclose(b[:3, :3], a[:3, :3], rtol=0, atol=1e-12)
    # refuse to overwrite unless asked
    with pytest.raises(FileExistsError):
        write_poses_csv(path, poses)
    assert path.read_text() == text
    write_poses_csv(path, RobotPoses(["x"], [np.eye(4)], ""), overwrite=True)
    assert read_poses(path).stations == ["x"]


def test_write_metres_round_trip(tmp_path):
    T = _random_poses(10, seed=6, scale=0.8)
    poses = RobotPoses(stations=[str(i) for i in range(10)], T_world_tcp=T, source="", length_unit="m")
    path = write_poses_csv(tmp_path / "m.csv", poses)                          # the file holds mm
    mm = read_poses(path)
    back = read_poses(path, length_unit="m")
    for a, b, c in zip(T, back.T_world_tcp, mm.T_world_tcp):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c[:3, 3], a[:3, 3] * 1000, rtol=1e-15)


def test_yaml_to_csv_round_trip(tmp_path):
    d = tmp_path / "poses"
    d.mkdir()
    for i in range(4):
        _write(d / f"{i}.yaml", _yaml(np.random.default_rng(i).uniform(-1, 1, 3),
                                      Rotation.random(random_state=i).as_quat()))
    p = read_poses(d)
    back = read_poses(write_poses_csv(tmp_path / "p.csv", p))
    assert back.stations == p.stations
    for a, b in zip(p.T_world_tcp, back.T_world_tcp):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)


@pytest.mark.parametrize("names, T, match", [
    (["a", "b"], [np.eye(4)], "2 station names for 1 poses"),
    (["a", "a"], [np.eye(4)] * 2, "twice"),
    ([""], [np.eye(4)], "cannot be written"),
    (["a,b"], [np.eye(4)], "cannot be written"),
    (["#a"], [np.eye(4)], "cannot be written"),
    ([" a"], [np.eye(4)], "cannot be written"),
    (["a\nb"], [np.eye(4)], "cannot be written"),
    (["a"], [np.diag([1.0, 1.0, -1.0, 1.0])], "'a'"),
    (["a"], [np.full((4, 4), np.nan)], "non-finite"),
    (["a"], [np.eye(3)], "4x4"),
])
def test_write_refuses_what_the_format_cannot_hold(tmp_path, names, T, match):
    with pytest.raises(ValueError, match=match):
        write_poses_csv(tmp_path / "p.csv", RobotPoses(names, T, ""))
    assert not (tmp_path / "p.csv").exists()
    with pytest.raises(ValueError, match="length_unit"):
        format_poses_csv(RobotPoses(["a"], [np.eye(4)], "", length_unit="inch"))


# ------------------------------------------------------------------------------------------
# the real hand-eye data sets
# ------------------------------------------------------------------------------------------

def _real_folder(name: str) -> Path:
    folder = _shared_data() / name / "poses"
    if not folder.is_dir():
        pytest.skip(f"real poses {folder} not found (shared data absent; set RIGCAL_SHARED_DATA)")
    return folder


def _parse_flat_yaml(path: Path) -> dict[str, float]:
    """The file's numbers, read independently of rigcal."""
    return {k.strip(): float(v) for k, v in (line.split(":") for line in path.read_text().splitlines() if line)}


@pytest.mark.parametrize("name, n", [("ic_handeye_circlegrid_10x10", 15), ("ic_handeye_charuco_static_cam", 16)])
def test_real_pose_folders(name, n):
    folder = _real_folder(name)
    p = read_poses(folder)
    assert p.stations == [str(i) for i in range(n)]
    assert p.length_unit == "mm" and p.source == str(folder)
    for station, T in zip(p.stations, p.T_world_tcp):
        y = _parse_flat_yaml(folder / f"{station}.yaml")
        np.testing.assert_allclose(T[:3, 3], [1000 * y["x"], 1000 * y["y"], 1000 * y["z"]], rtol=1e-15)
        q = np.array([y["qx"], y["qy"], y["qz"], y["qw"]])
        np.testing.assert_allclose(T[:3, :3], Rotation.from_quat(q).as_matrix(), atol=1e-12)
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    # in metres, the numbers of the files
    m = read_poses(folder, length_unit="m")
    for a, b in zip(m.T_world_tcp, p.T_world_tcp):
        np.testing.assert_allclose(a[:3, 3] * 1000, b[:3, 3], rtol=1e-15)


def test_real_circlegrid_station_0():
    folder = _real_folder("ic_handeye_circlegrid_10x10")
    T0 = read_poses(folder).T_world_tcp[0]
    # poses/0.yaml: x 0.7169496300523684, y 0.00330346692205527, z 0.853313460465923,
    #               qx -0.01709391593413424, qy 0.99974825023776, qz -0.01437638468984423, qw -0.002133951223335981
    np.testing.assert_allclose(T0[:3, 3], [716.9496300523684, 3.30346692205527, 853.313460465923], rtol=1e-15)
    w, x, y, z = -0.002133951223335981, -0.01709391593413424, 0.99974825023776, -0.01437638468984423
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(T0[:3, :3], R, atol=1e-9)       # the file's quaternion has norm 1 - ~1e-9
    # the flange points down at the target on the table: TCP z ~ world -z
    assert T0[2, 2] < -0.99
    assert np.linalg.det(T0[:3, :3]) == pytest.approx(1.0, abs=1e-12)
