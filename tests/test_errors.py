"""One error type: every kind is a RigcalError and the builtin it promises, pickles whole, maps to
its exit code in one place, and library messages name the data while the CLI adds the flag hint."""

import ast
import pickle
import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from rigcal.analysis.uncertainty import NoCovarianceError
from rigcal.calib.init import InitialisationError
from rigcal.calib.stage1 import CalibrationError
from rigcal.cli._common import EXIT_BAD_INPUT, EXIT_FAILED, exit_on_error, message_for
from rigcal.cli.app import app
from rigcal.detect.errors import DetectionError
from rigcal.errors import (
    ConvergenceError,
    DegenerateDataError,
    FormatError,
    InputError,
    OutputExistsError,
    RigcalError,
)
from rigcal.handeye.calibrate import HandEyeError
from rigcal.handeye.closed_form import DegenerateMotionError
from rigcal.pipeline.batch import BatchError
from rigcal.pipeline.detection import detect_images
from rigcal.pipeline.images import group_images
from rigcal.pipeline.jobs import calibrate_pts, check_handeye_units, run_handeye
from rigcal.simulate import simulate_scene, write_scene

SRC = Path(__file__).resolve().parents[1] / "src" / "rigcal"
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z-]*")


def cli(*args):
    # as the conftest runner: an exception is a test failure, never an exit code that happens to match
    return CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)


def touch(folder: Path, *names: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for n in names:
        (folder / n).write_bytes(b"")
    return folder


# --------------------------------------------------------------------------------------------
# the kinds and the builtins they promise
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("error, kinds", [
    (InputError("x"), (InputError, ValueError)),
    (DegenerateDataError("x"), (InputError, ValueError)),
    (ConvergenceError("x"), (RuntimeError,)),
    (OutputExistsError("out.json"), (InputError, FileExistsError, OSError, ValueError)),
    (FormatError("f.pts", 3, "x"), (InputError, ValueError)),
    (CalibrationError("x"), (ConvergenceError, RuntimeError)),
    (InitialisationError("x"), (DegenerateDataError, ValueError)),
    (HandEyeError("x"), (DegenerateDataError, ValueError)),
    (DegenerateMotionError("x"), (DegenerateDataError, ValueError)),
    (BatchError("x"), (RuntimeError,)),
    (DetectionError("x", "a.png"), (InputError, ValueError)),
    (NoCovarianceError("x"), (InputError, ValueError)),
])
def test_every_kind_is_a_rigcal_error_and_its_builtin(error, kinds):
    assert isinstance(error, RigcalError)
    for k in kinds:
        assert isinstance(error, k), (type(error).__name__, k.__name__)
    assert not isinstance(error, ConvergenceError) or not isinstance(error, ValueError)


def test_format_error_is_one_line_naming_file_and_line():
    assert str(FormatError("a/b.pts", 7, "bad\nnumber  'x'")) == "a/b.pts:7: bad number  'x'"
    assert str(FormatError("a/b.pts", None, "empty")) == "a/b.pts: empty"


def test_output_exists_names_the_file_and_the_parameter_not_a_flag():
    e = OutputExistsError("out/r.json")
    assert e.path == "out/r.json" and e.option == "overwrite"
    assert str(e) == "out/r.json exists; pass overwrite=True to replace it"
    assert message_for(e) == "out/r.json exists (use --overwrite to replace it)"


@pytest.mark.parametrize("error", [
    FormatError("cams/intrinsics.yml", None, "no image size", option="image_size"),
    FormatError("shot3.pts", 12, "'1.2.3' is not a number"),
    OutputExistsError("out/shot0.pts"),
    OutputExistsError("r.html", "r.html would replace its input", option=None),
    InputError("two cameras", option="camera_globs", suggestion={"left": "left*"}),
    DetectionError("a.png: cannot read", "a.png"),
])
def test_errors_pickle_whole(error):
    back = pickle.loads(pickle.dumps(error))
    assert type(back) is type(error) and str(back) == str(error) and back.args == error.args
    assert vars(back) == vars(error)


# --------------------------------------------------------------------------------------------
# exit codes in one place
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("error, code", [
    (InputError("bad option value"), EXIT_BAD_INPUT),
    (FormatError("f.pts", 2, "bad line"), EXIT_BAD_INPUT),
    (DegenerateDataError("too few stations"), EXIT_BAD_INPUT),
    (ConvergenceError("the solve diverged"), EXIT_FAILED),
    (CalibrationError("no finite cost"), EXIT_FAILED),
])
def test_exit_on_error_maps_the_kind_to_the_exit_code(error, code, capsys):
    with pytest.raises(typer.Exit) as e, exit_on_error():
        raise error
    assert e.value.exit_code == code
    err = capsys.readouterr().err
    assert err.strip() == f"error: {error}" and len(err.strip().splitlines()) == 1


def test_exit_on_error_prefix_code_and_kinds(capsys):
    with pytest.raises(typer.Exit) as e, exit_on_error("a half could not be calibrated: ", code=EXIT_FAILED):
        raise InputError("station 3: no points")
    assert e.value.exit_code == EXIT_FAILED
    assert capsys.readouterr().err.strip() == "error: a half could not be calibrated: station 3: no points"
    # an inner one narrowed to one kind gives that kind its own prefix; the outer one takes the rest
    for error, shown in [(NoCovarianceError("no covariance"), "error: r.json: no covariance"),
                         (InputError("bad grid"), "error: bad grid")]:
        with pytest.raises(typer.Exit), exit_on_error(), exit_on_error("r.json: ", kinds=(NoCovarianceError,)):
            raise error
        assert capsys.readouterr().err.strip() == shown
    with pytest.raises(KeyError), exit_on_error():     # a bug keeps its traceback
        raise KeyError("x")


def test_the_hint_is_added_once():
    assert message_for(InputError("no poses", option="poses")) == "no poses (give them with --poses FILE)"
    assert message_for(InputError("use --approximate", option="approximate")) == "use --approximate"
    assert message_for(InputError("unknown method", option="method")) == "unknown method"
    assert message_for(InputError("plain")) == "plain"
    assert message_for(FileExistsError("x.png exists; pass overwrite to replace it")) == \
        "x.png exists (use --overwrite to replace it)"


# --------------------------------------------------------------------------------------------
# library messages name the data; the CLI adds the flag
# --------------------------------------------------------------------------------------------

def test_ambiguous_camera_names_library_message_and_cli_hint(tmp_path):
    images = touch(tmp_path / "img", "left01.jpg", "right01.jpg", "left02.jpg", "right02.jpg")
    with pytest.raises(InputError) as e:
        group_images([images])
    assert "look like 2 cameras (left, right)" in str(e.value) and not FLAG.search(str(e.value))
    r = cli("detect", images, "--pattern", "chessboard:9x6:30", "--out", tmp_path / "pts", "--workers", "1")
    assert r.exit_code == EXIT_BAD_INPUT
    assert r.stderr.strip() == (f"error: {e.value} (e.g. --camera left='left*' --camera right='right*')")
    assert not (tmp_path / "pts").exists()


def test_glob_matching_nothing_library_message_and_cli_hint(tmp_path):
    images = touch(tmp_path / "img", "left01.jpg", "right01.jpg")
    with pytest.raises(InputError, match="camera 'up': the glob 'up\\*' matches none of the images") as e:
        group_images([images], {"left": "left*", "up": "up*"})
    assert not FLAG.search(str(e.value))
    r = cli("detect", images, "--pattern", "chessboard:9x6:30", "--out", tmp_path / "pts", "--camera", "left=left*",
            "--camera", "up=up*", "--workers", "1")
    assert r.exit_code == EXIT_BAD_INPUT and "--camera" in r.stderr and "matches none" in r.stderr


def test_detect_into_an_existing_folder_library_message_and_cli_hint(tmp_path):
    images = touch(tmp_path / "img", "img1.png", "img2.png")
    out = touch(tmp_path / "out", "shot0.pts")
    with pytest.raises(OutputExistsError) as e:
        detect_images([images], "chessboard:9x6:30", out, workers=1, progress=False)
    assert Path(e.value.path) == out / "shot0.pts" and not FLAG.search(str(e.value))
    r = cli("detect", images, "--pattern", "chessboard:9x6:30", "--out", out, "--workers", "1")
    assert r.exit_code == EXIT_BAD_INPUT
    assert r.stderr.strip() == f"error: {out / 'shot0.pts'} exists (use --overwrite to replace it)"
    assert (out / "shot0.pts").read_bytes() == b""


def test_handeye_without_robot_poses_library_message_and_cli_hint(tmp_path):
    ds, truth = simulate_scene(n_stations=8, seed=3)
    write_scene(tmp_path / "s", ds, truth)
    cal = calibrate_pts([tmp_path / "s"])
    with pytest.raises(HandEyeError) as e:
        run_handeye(cal)
    assert "no robot poses" in str(e.value) and not FLAG.search(str(e.value))
    assert e.value.option == "poses"
    r = cli("calibrate", tmp_path / "s", "--handeye")
    assert r.exit_code == EXIT_BAD_INPUT
    assert r.stderr.splitlines()[0] == f"error: {e.value} (give them with --poses FILE)"


def test_bad_unit_library_message_and_cli_flag():
    with pytest.raises(InputError) as e:
        check_handeye_units("km", "mm", "deg")
    assert "'km'" in str(e.value) and not FLAG.search(str(e.value)) and e.value.option == "pose_units"
    assert message_for(e.value).endswith("(--pose-units)")
    # `rigcal handeye` checks its options before reading the calibration, as `calibrate --handeye` does
    r = cli("handeye", "missing.json", "--pose-units", "km")
    assert r.exit_code == EXIT_BAD_INPUT and r.stderr.strip() == "error: --pose-units must be m or mm, got 'km'"


def _raise_texts(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every string constant inside a ``raise`` statement of ``path``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Raise) and node.exc is not None:
            for sub in ast.walk(node.exc):
                if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
                    out.append((node.lineno, sub.value))
    return out


#: library messages that must still name a flag, and why
FLAG_ALLOWED = {
    ("report/html.py", "--handeye"),        # the HTML report tells its reader which command adds the section
}


def test_no_library_error_message_names_a_command_line_flag():
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel.startswith("cli/"):
            continue
        for line, text in _raise_texts(path):
            for flag in FLAG.findall(text):
                if (rel, flag) not in FLAG_ALLOWED:
                    bad.append(f"{rel}:{line}: {flag} in {text!r}")
    assert bad == []
