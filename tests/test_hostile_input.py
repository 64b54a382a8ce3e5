"""Hostile input (issue 11): malformed and adversarial files give one line naming the file, fast,
never a traceback, a hang or a silently wrong result."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from rigcal import simulate_scene
from rigcal.calib.stage1 import calibrate_stage1
from rigcal.errors import FormatError, RigcalError
from rigcal.io.importers import load_models
from rigcal.result import Calibration
from rigcal.simulate import write_scene


def _alias_bomb(levels: int = 9, fan: int = 10) -> str:
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * fan) + "]")
    return "\n".join(lines) + "\n"


YAML_CASES = {
    "alias bomb (OpenCV)": ("bomb.yml", "%YAML:1.0\n---\n" + _alias_bomb() + "camera_matrix: *a9\n", "is not a number"),
    "alias bomb (Kalibr)": ("kbomb.yaml", "cam0:\n  camera_model: pinhole\n  intrinsics: [500, 500, 320, 240]\n"
                            + "".join("  " + ln + "\n" for ln in _alias_bomb().splitlines())
                            + "  resolution: *a9\n  distortion_model: radtan\n  distortion_coeffs: [0, 0, 0, 0]\n",
                            "resolution"),
    "control character 0x02": ("ctrl.yml", "%YAML:1.0\n---\ncamera_matrix: \x02\n", "control character 0x02"),
    "form feed": ("ff.yml", "%YAML:1.0\n---\n\x0c\ncamera_matrix: 1\n", "control character 0x0c"),
    "100 000-deep list (YAML)": ("deep.yml", "%YAML:1.0\n---\nx: " + "[" * 100_000 + "]" * 100_000 + "\n", "nested"),
    "400-digit integer": ("big.yml", "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
                          "  data: [" + "9" * 400 + ", 0, 0, 0, 1, 0, 0, 0, 1]\n", "too large"),
    "100 000-deep list (JSON)": ("deep.json", '{"camera_matrix": ' + "[" * 100_000 + "]" * 100_000 + "}", "nested"),
}


@pytest.mark.parametrize("case", list(YAML_CASES), ids=list(YAML_CASES))
def test_hostile_model_files_give_one_line_fast(case, tmp_path):
    name, text, expected = YAML_CASES[case]
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    t0 = time.perf_counter()
    with pytest.raises(RigcalError) as info:
        load_models(path)
    assert time.perf_counter() - t0 < 5.0
    message = str(info.value)
    assert "\n" not in message and name in message and expected in message and len(message) < 400


@pytest.fixture(scope="module")
def result_dict():
    data, _ = simulate_scene(n_stations=5, seed=2)
    return calibrate_stage1(data).to_dict()


def _broken(d: dict, how: str) -> dict:
    d = json.loads(json.dumps(d))
    if how == "no cameras":
        d["cameras"] = []
    elif how == "camera_names longer":
        d["camera_names"] = d["camera_names"] + ["extra"]
    elif how == "camera index out of range":
        d["observations"]["camera"][3] = 7
    elif how == "observation arrays of different lengths":
        d["observations"]["camera"] = d["observations"]["camera"][:-1]
    elif how == "handeye a string":
        d["handeye"] = "xyz"
    elif how == "version 1e400":
        d["version"] = "__INF__"
    elif how == "fx negative":
        d["cameras"][0]["fx"] = -5.0
    elif how == "fx true":
        d["cameras"][0]["fx"] = True
    elif how == "fx the string nan":
        d["cameras"][0]["fx"] = "nan"
    elif how == "fractional width":
        d["cameras"][0]["width"] = 640.5
    elif how == "zero width":
        d["cameras"][0]["width"] = 0
    elif how == "negative covariance diagonal":
        d["covariance"]["matrix"][0][0] = -1.0
    elif how == "non-rigid station transform":
        d["stations"][0]["T_cam0_object"][0][0] *= 2.0
    return d


BROKEN = {"no cameras": "cameras is empty", "camera_names longer": "camera_names",
          "camera index out of range": "observations.camera[3] = 7", "handeye a string": "hand-eye",
          "observation arrays of different lengths": "observations.camera has", "version 1e400": "version",
          "fx negative": "fx must be a finite positive number", "fx true": "fx must be a number",
          "fx the string nan": "fx must be a number", "fractional width": "width must be a whole number",
          "zero width": "width must be a whole number of pixels in 1..100000",
          "negative covariance diagonal": "a variance cannot be negative",
          "non-rigid station transform": "T_cam0_object of station shot0: not a proper rotation"}


@pytest.mark.parametrize("how", list(BROKEN), ids=list(BROKEN))
def test_inconsistent_result_json_is_refused_naming_the_file_and_field(how, result_dict, tmp_path):
    path = tmp_path / "r.json"
    path.write_text(json.dumps(_broken(result_dict, how)).replace('"__INF__"', "1e400"), encoding="utf-8")
    for read in (Calibration.load_json, load_models):
        with pytest.raises(FormatError) as info:
            read(path)
        assert "r.json" in str(info.value) and BROKEN[how] in str(info.value), str(info.value)


def test_the_intact_result_json_still_reads(result_dict, tmp_path):
    path = tmp_path / "r.json"
    path.write_text(json.dumps(result_dict), encoding="utf-8")
    assert len(Calibration.load_json(path).cameras) == 1


@pytest.mark.slow
def test_user_text_that_looks_like_markup_is_printed_literally(tmp_path):
    """A camera labelled ``[/b] CAMERA`` (a rich closing tag) and an output path ``[/x].json``."""
    data, truth = simulate_scene(n_stations=6, seed=1)
    write_scene(tmp_path / "sim", data, truth)
    for pts in (tmp_path / "sim").glob("*.pts"):
        pts.write_text(pts.read_text(encoding="utf-8").replace("# LEFT CAMERA", "# [/b] CAMERA"), encoding="utf-8")
    (tmp_path / "[").mkdir()
    out = tmp_path / "[" / "x].json"
    r = subprocess.run([sys.executable, "-m", "rigcal.cli", "calibrate", str(tmp_path / "sim"), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and out.exists() and str(out) in r.stdout
    assert "[/b]" in r.stdout                        # the label, as it is, in the intrinsics table


def _with_points(data, station, how):
    from dataclasses import replace

    from rigcal.dataset import Dataset, Station
    st = data.stations[station]
    v = st.views[0]
    uv = v.image_points.copy()
    if how == "one absurd pixel":
        uv[5, 0] = 6e9
    else:                                            # the whole view beyond the image's right border
        uv[:, 0] += 2 * v.image_size[0]
    stations = list(data.stations)
    stations[station] = Station([replace(v, image_points=uv)], st.T_world_tcp, st.name)
    return Dataset(stations, data.camera_names)


@pytest.mark.parametrize("how", ["one absurd pixel", "a station outside the image"])
def test_impossible_points_are_dropped_before_the_solve_and_said(how):
    data, truth = simulate_scene(n_stations=8, pixel_sigma=0.2, seed=4)
    cal = calibrate_stage1(_with_points(data, 3, how))
    lines = cal.settings["refused_points"]
    assert len(lines) == 1 and "station shot3, camera" in lines[0] and "outside the 1280x960 image" in lines[0]
    fx_true = truth.cameras[0].fx
    assert abs(cal.cameras[0].fx - fx_true) < 5 * cal.camera_std(0)["fx"]
    assert calibrate_stage1(data).settings["refused_points"] == []


@pytest.mark.parametrize("args,expected", [
    (["--out", "{d}/o.json", "--par", "{d}/o.json", "--overwrite"], "--out and --par name the same file"),
    (["--out", "{d}/sim/shot0.pts", "--overwrite"], "is one of the inputs"),
    (["--reject-k", "nan"], "reject_k must be a finite number"),
    (["--reject-k", "0"], "reject_k must be a finite number >= 1"),
    (["--max-iterations", "0"], "max_iterations must be a whole number >= 1"),
], ids=["two outputs on one file", "output on an input", "reject-k nan", "reject-k 0", "max-iterations 0"])
def test_calibrate_refuses_bad_outputs_and_options_before_any_work(args, expected, tmp_path):
    from typer.testing import CliRunner

    from rigcal.cli.app import app
    data, truth = simulate_scene(n_stations=4, seed=1)
    write_scene(tmp_path / "sim", data, truth)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    r = CliRunner().invoke(app, ["calibrate", str(tmp_path / "sim")] + [a.format(d=tmp_path) for a in args])
    assert r.exit_code == 2 and expected in r.output and "Traceback" not in r.output, r.output
    assert sorted(p.name for p in tmp_path.rglob("*")) == before          # nothing written, nothing replaced


@pytest.mark.parametrize("args,expected", [(["--pitch", "inf"], "pitch must be a finite number"),
                                           (["--skew", "nan"], "skew must be a finite number"),
                                           (["--pitch", "0"], "pitch must be positive")])
def test_simulate_refuses_non_finite_options(args, expected, tmp_path):
    from typer.testing import CliRunner

    from rigcal.cli.app import app
    r = CliRunner().invoke(app, ["simulate", str(tmp_path / "s")] + args)
    assert r.exit_code == 2 and expected in r.output, r.output
    assert not (tmp_path / "s").exists()


def test_symlink_loop_as_output_is_one_line(tmp_path):
    from typer.testing import CliRunner

    from rigcal.cli.app import app
    data, truth = simulate_scene(n_stations=4, seed=1)
    write_scene(tmp_path / "sim", data, truth)
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    r = CliRunner().invoke(app, ["calibrate", str(tmp_path / "sim"), "--out", str(tmp_path / "a")])
    assert r.exit_code == 2 and "symbolic link loop" in r.output, r.output


@pytest.mark.slow
@pytest.mark.parametrize("sig,code,word", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")])
def test_signal_during_calibrate_leaves_no_temp_and_all_or_no_outputs(sig, code, word, tmp_path):
    import signal

    # big enough that the command is still running 1.5 s after its start (about 3 s on 2 cores)
    data, truth = simulate_scene(n_stations=1500, seed=3)
    write_scene(tmp_path / "big", data, truth)
    outs = [tmp_path / "r.json", tmp_path / "r.par", tmp_path / "r.m"]
    p = subprocess.Popen([sys.executable, "-m", "rigcal.cli", "calibrate", str(tmp_path / "big"), "--out", str(outs[0]),
                          "--par", str(outs[1]), "--matlab", str(outs[2])], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    time.sleep(1.5)
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert err.strip().splitlines()[-1].startswith(word) and "Traceback" not in err
    assert not list(tmp_path.glob(".*tmp")) and not list(tmp_path.glob(".r.*"))
    present = [o.exists() for o in outs]
    assert all(present) or not any(present)


def test_result_json_gets_the_usual_permissions(tmp_path, result_dict):
    import os

    from rigcal.result import write_json_atomic
    path = write_json_atomic(tmp_path / "r.json", result_dict)
    mask = os.umask(0o022)
    os.umask(mask)
    assert (path.stat().st_mode & 0o777) == (0o666 & ~mask)


def _pts_text() -> str:
    import tempfile
    from pathlib import Path
    data, truth = simulate_scene(n_stations=1, seed=1)
    with tempfile.TemporaryDirectory() as d:
        files = write_scene(Path(d) / "s", data, truth)
        return Path(files[0]).read_text(encoding="utf-8")


@pytest.mark.parametrize("kind,expected", [("utf-16", "UTF-16"), ("binary", "NUL byte")])
def test_a_pts_file_that_is_not_utf8_says_so(kind, expected, tmp_path):
    from rigcal.io.pts import read_pts

    path = tmp_path / "shot0.pts"
    if kind == "utf-16":
        path.write_bytes(_pts_text().encode("utf-16"))
    else:
        path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(FormatError) as info:
        read_pts(path)
    assert "not UTF-8 text" in str(info.value) and expected in str(info.value)


def test_par_is_a_model_source_with_or_without_a_bom(tmp_path, result_dict):
    from rigcal.io.par import write_par

    cal = Calibration.from_dict(json.loads(json.dumps(result_dict)))
    path = write_par(tmp_path / "a.par", cal.cameras)
    bom = tmp_path / "b.par"
    bom.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    for p in (path, bom):
        models = load_models(p)
        assert models.format == "par" and abs(models.cameras[0].fx - cal.cameras[0].fx) < 1e-6


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root may write anywhere: no unwritable folder")
def test_unwritable_output_folder_is_refused_before_the_work(tmp_path):
    from typer.testing import CliRunner

    from rigcal.cli.app import app
    data, truth = simulate_scene(n_stations=4, seed=1)
    write_scene(tmp_path / "sim", data, truth)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        r = CliRunner().invoke(app, ["calibrate", str(tmp_path / "sim"), "--out", str(locked / "r.json")])
    finally:
        locked.chmod(0o700)
    assert r.exit_code == 2 and "locked: this folder is not writable" in r.output and ".tmp" not in r.output


def test_a_huge_point_id_is_refused_with_its_line(tmp_path):
    from rigcal.io.pts import read_pts

    text = _pts_text()
    lines = text.splitlines()
    k = next(i for i, ln in enumerate(lines) if "# id " in ln)
    lines[k] = lines[k].split("# id ")[0] + "# id " + "1" + "0" * 30
    path = tmp_path / "shot0.pts"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(FormatError) as info:
        read_pts(path)
    assert f"shot0.pts:{k + 1}:" in str(info.value) and "outside 0.." in str(info.value)


def _png_with_bad_text_chunk(jpg: bytes) -> bytes:
    """A valid PNG of the image with a tEXt chunk whose CRC is wrong: libpng prints a warning, decodes."""
    import struct
    import zlib

    import cv2
    import numpy as np
    ok, buf = cv2.imencode(".png", cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_GRAYSCALE))
    png = buf.tobytes()
    data = b"Comment\x00hello"
    chunk = struct.pack(">I", len(data)) + b"tEXt" + data + struct.pack(">I", (zlib.crc32(b"tEXt" + data) + 1)
                                                                      & 0xFFFFFFFF)
    return png[:33] + chunk + png[33:]                  # after the signature and IHDR


@pytest.mark.slow
def test_codec_warnings_never_reach_stderr_and_damaged_images_are_said(tmp_path):
    """libpng and libjpeg print on the process's stderr past Python; rigcal keeps them off it: a PNG
    with a broken text chunk is read (libpng's warning is harmless), a JPEG with damaged data is refused
    with one warning line that says so, and nothing else appears on stderr."""
    from rigcal.data import opencv_left_right_path

    src = opencv_left_right_path()
    images = tmp_path / "images"
    images.mkdir()
    (images / "left01.jpg").write_bytes((src / "left01.jpg").read_bytes())
    (images / "left02.png").write_bytes(_png_with_bad_text_chunk((src / "left02.jpg").read_bytes()))
    damaged = bytearray((src / "left03.jpg").read_bytes())
    damaged[2000:2100] = bytes(100)
    (images / "left03.jpg").write_bytes(bytes(damaged))
    r = subprocess.run([sys.executable, "-m", "rigcal.cli", "detect", str(images), "--pattern", "chessboard:9x6:30",
                        "--out", str(tmp_path / "det")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("warning: ") for ln in lines), r.stderr
    assert any("left03.jpg" in ln and "damaged image data (Corrupt JPEG data" in ln for ln in lines), r.stderr
    assert not any("left02" in ln for ln in lines), r.stderr
    assert len(list((tmp_path / "det").glob("*.pts"))) == 2


def test_unwritable_output_folders_are_named_before_the_work(tmp_path, monkeypatch):
    """The unwritable-folder check without needing a user who cannot write (tests often run as root):
    os.access says no for one folder; the command refuses before any work, naming the user's folder."""
    from typer.testing import CliRunner

    from rigcal.cli.app import app
    data, truth = simulate_scene(n_stations=4, seed=1)
    write_scene(tmp_path / "sim", data, truth)
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if (mode & os.W_OK and os.path.realpath(p) ==
                                                                     str(locked.resolve()))
                        else real_access(p, mode, **kw))
    for args in (["calibrate", str(tmp_path / "sim"), "--out", str(locked / "r.json")],
                 ["calibrate", str(tmp_path / "sim"), "--out", str(tmp_path / "ok.json"), "--par", str(locked / "r.par")],
                 ["detect", str(tmp_path / "sim"), "--pattern", "chessboard:9x6:30", "--out", str(locked)]):
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 2 and f"{locked}: this folder is not writable" in r.output and ".tmp" not in r.output, \
            r.output
    assert not (tmp_path / "ok.json").exists() and list(locked.iterdir()) == []


def test_result_json_version_1_files_still_read(result_dict, tmp_path):
    """A version-1 file (observations as arrays of rows) reads to the same calibration as version 2."""
    v2 = json.loads(json.dumps(result_dict))
    o = v2["observations"]
    v1 = dict(v2, version=1)
    v1["observations"] = {
        "station": o["station"], "camera": o["camera"], "point_id": o["point_id"],
        "object_points": [list(p) for p in zip(o["object_x"], o["object_y"], o["object_z"])],
        "image_points": [list(p) for p in zip(o["image_u"], o["image_v"])],
        "residuals": [list(p) for p in zip(o["residual_u"], o["residual_v"])], "inlier": o["inlier"]}
    (tmp_path / "v1.json").write_text(json.dumps(v1), encoding="utf-8")
    a, b = Calibration.load_json(tmp_path / "v1.json"), Calibration.from_dict(v2)
    import numpy as np
    for x, y in ((a.observations.object_points, b.observations.object_points),
                 (a.observations.image_points, b.observations.image_points), (a.residuals, b.residuals)):
        assert np.array_equal(x, y, equal_nan=True)
    assert a.cameras[0].fx == b.cameras[0].fx and v2["version"] == 2
