"""What every command shares: the consoles, one-line errors and warnings, exit codes, and the one
place where library errors become exit codes (:func:`exit_on_error`).

Exit codes: 0 success, 2 bad input (unreadable or malformed files, invalid options, data that cannot
be calibrated), 1 the estimation failed or did not converge.  The library raises
:class:`rigcal.errors.RigcalError` with messages that name the data, never a flag; the hints that
point at a flag are added here (:func:`message_for`): the error's ``option`` names the library
parameter the problem is about, :data:`FLAG_HINTS` says how the command line sets it.
"""

from __future__ import annotations

import os
import re
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import typer
from rich.console import Console
from rich.text import Text

from rigcal.errors import ConvergenceError, OutputExistsError, RigcalError

#: width of the tables when the output is not a terminal (a pipe, a file): wide enough that a rig's
#: tables do not wrap, so that piped output stays one row per line; a terminal's own width, or
#: COLUMNS when set, wins
PIPED_WIDTH = 200


def _console(stderr: bool = False) -> Console:
    stream = sys.stderr if stderr else sys.stdout
    piped = not (hasattr(stream, "isatty") and stream.isatty()) and "COLUMNS" not in os.environ
    # markup off: every string printed, table cells included, is user or file text shown literally
    # (a camera named "[/b] CAM", a path "[x].json", a YAML message quoting "[fx, s, cx]"); soft wrap:
    # a line of text stays one line whatever its length (a pipe keeps it whole, a terminal folds it
    # itself), tables still fit the width
    return Console(stderr=stderr, width=PIPED_WIDTH if piped else None, markup=False, soft_wrap=True)


console = _console()
err_console = _console(stderr=True)

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

#: user text (file names, labels) is never read as rich markup: ``[/b]`` in a name stays ``[/b]``
_PLAIN = dict(highlight=False, soft_wrap=True, markup=False)


def fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    """Print ``error: message`` on stderr and return the :class:`typer.Exit` to raise."""
    err_console.print(Text.assemble(("error: ", "bold red"), str(message)), highlight=False, soft_wrap=True)
    return typer.Exit(code)


def warn(line: str) -> None:
    """One warning line on stderr (no markup interpretation of file names)."""
    err_console.print(Text.assemble(("warning: ", "yellow"), str(line)), highlight=False, soft_wrap=True)


def say(line: str) -> None:
    """One plain line on stdout (no markup, no highlighting: file names are printed as they are)."""
    console.print(str(line), **_PLAIN)


def _camera_hint(suggestion: Any) -> str:
    if isinstance(suggestion, Mapping) and suggestion:
        return "e.g. " + " ".join(f"--camera {name}='{glob}'" for name, glob in suggestion.items())
    return "--camera NAME=GLOB"


#: the command-line hint for each library parameter an error can name (:attr:`RigcalError.option`);
#: a callable is given the error's ``suggestion``
FLAG_HINTS: dict[str, str | Callable[[Any], str]] = {
    "overwrite": "use --overwrite to replace it",
    "camera_globs": _camera_hint,
    "poses": "give them with --poses FILE",
    "pose_units": "--pose-units",
    "length_unit": "--length-unit",
    "angle_units": "--angle-units",
    "workers": "--workers",
    "robot": "add --robot",
    "joint": "--joint",
    "overlays": "--overlays",
    "pattern": "give --pattern SPEC or --kind corners|circles",
    "kind": "--kind corners|circles",
    "approximate": "--approximate refits it",
    "image_size": "give it with --image-size WxH",
    "extrinsics": "give it with --extrinsics FILE",
    "camera": "choose one with --camera",
    "reject_k": "--reject-k",
    "pitch": "--pitch",
    "pixel_sigma": "--sigma",
    "n_stations": "--stations",
    "n_cameras": "--cameras",
    "outlier_fraction": "--outliers",
    "skew": "--skew",
    "max_iterations": "--max-iterations",
    "fixed": "--fix",
    "units": "give it with --units",
    "holdout": "--holdout",
    "alpha": "--alpha",
    "inverse_model": "calibrate with --inverse-model first",
    "target": "--pattern ball:DIAMETER or --pattern spot",
    "board_warp": "--board-warp",
    "model": "--model",
    "principal_point": "--principal-point is the value --fix-principal-point holds; to start from a value, "
                       "--intrinsic-guess FILE",
    "aspect_ratio": "--aspect-ratio is the value --fix-aspect-ratio holds",
    "fixed_intrinsics": "--fix-intrinsics holds every intrinsic: drop --fix-principal-point, --fix-aspect-ratio, "
                        "--fix and --skew",
    "export_unit": "give --length-unit mm|cm|m|in, or --translation-scale",
    "terms": "--distortion",
    "pattern_size": "--pattern",
    "images_need_pattern": "add --pattern SPEC, e.g. --pattern chessboard:9x6:30 (chessboard sizes count inner "
                           "corners, ChArUco sizes squares: charuco:7x5:30:22:DICT_4X4_50)",
    "pixel_noise": "--pixel-sigma",
    "with_calibration_covariance": "drop --with-calibration-covariance",
}


#: per library parameter, the phrases of a library message that name it, and the flag to say instead
LIBRARY_PHRASES: dict[str, tuple[tuple[str, str], ...]] = {
    "approximate": (("approximate=True", "--approximate"),),
    "pattern_size": ((": the pattern is ", ": --pattern "),),
}


def flag_hint(error: BaseException) -> str | None:
    """The hint naming the flag of the parameter ``error`` is about (its ``option``), or None."""
    hint = FLAG_HINTS.get(getattr(error, "option", None) or "")
    if callable(hint):
        hint = hint(getattr(error, "suggestion", None))
    return hint


def with_hint(text: str, hint: str | None) -> str:
    """``text (hint)``; just ``text`` without a hint or when ``text`` names the hint's flag already."""
    flag = None if hint is None else re.search(r"--[a-z][a-z-]*", hint)
    if hint is None or (flag is not None and flag.group(0) in text):
        return text
    return f"{text} ({hint})"


def message_for(error: BaseException) -> str:
    """The one line shown for a library error, with the command-line hint where one helps."""
    if isinstance(error, OutputExistsError):        # the flag instead of "pass overwrite=True"
        return with_hint(error.message, flag_hint(error))
    if isinstance(error, RigcalError):
        text = str(error)
        # a library keyword the message names ("approximate=True refits ...") said as the flag
        for phrase, flag in LIBRARY_PHRASES.get(getattr(error, "option", None) or "", ()):
            text = text.replace(phrase, flag)
        return with_hint(text, flag_hint(error))
    if isinstance(error, FileExistsError):          # a builtin one: "x exists; pass overwrite ..."
        return with_hint(str(error).split(";")[0], FLAG_HINTS["overwrite"])
    if isinstance(error, FileNotFoundError) and error.filename is not None and not error.args[1:]:
        return str(error)
    if isinstance(error, OSError) and error.filename is not None and error.strerror:
        return f"{error.filename}: {error.strerror}"
    return str(error)


def exit_code_for(error: BaseException) -> int:
    """1 for an estimation that failed (:class:`ConvergenceError`), 2 for everything else."""
    return EXIT_FAILED if isinstance(error, ConvergenceError) else EXIT_BAD_INPUT


#: what :func:`exit_on_error` catches by default
EXPECTED_ERRORS: tuple[type[BaseException], ...] = (RigcalError, ValueError, OSError)


@contextmanager
def exit_on_error(prefix: str = "", code: int | None = None,
                  kinds: tuple[type[BaseException], ...] = EXPECTED_ERRORS) -> Iterator[None]:
    """Turn the errors a command expects into one ``error:`` line and its exit code.

    :class:`RigcalError` (and the builtin ``ValueError``/``OSError`` a library call can raise on bad
    input) are caught; anything else is a bug and keeps its traceback.  ``prefix`` is put before the
    message (e.g. ``"a half could not be calibrated: "``); ``code`` overrides the exit code;
    ``kinds`` narrows what is caught (an inner ``exit_on_error(prefix, kinds=(SomeError,))`` gives
    one kind its own prefix).
    """
    try:
        yield
    except kinds as e:
        raise fail(prefix + message_for(e), exit_code_for(e) if code is None else code) from None


def _resolved(path: Path) -> Path:
    try:
        return path.resolve()
    except (OSError, RuntimeError):                 # a symlink loop
        raise fail(f"{path}: the path cannot be resolved (a symbolic link loop?)") from None


def _input_files(paths: Sequence[Path]) -> dict[Path, Path]:
    """resolved -> given, for the input files and the files directly inside input folders."""
    out: dict[Path, Path] = {}
    for p in paths:
        try:
            if p.is_dir():
                real = p.resolve()
                out[real] = p
                with os.scandir(p) as entries:       # only links need a realpath (start-up: 1000 files)
                    for e in entries:
                        q = p / e.name
                        out.setdefault(q.resolve() if e.is_symlink() else real / e.name, q)
            elif p.exists():
                out[p.resolve()] = p
        except (OSError, RuntimeError):
            continue                                 # the reader says what is wrong with it
    return out


def check_outputs(files: Sequence[tuple[str, Path | None]], inputs: Sequence[Path | None] = (),
                  overwrite: bool = False, folders: Sequence[tuple[str, Path | None, bool]] = ()) -> None:
    """Check every output a command will write, before any work; exit 2 with one line otherwise.

    ``files`` are ``(flag, path)`` of output files; ``folders`` ``(flag, path, beside_inputs)`` of
    output folders (files are written inside them; ``beside_inputs`` when the files written there can
    never replace an input, so that the folder may be an input folder); ``inputs`` the files and folders
    the command reads.  Refused, in this order: a path that cannot be resolved (a symbolic link loop);
    two outputs on one path; an output that is one of the inputs (an input file, a link to one, or an
    input folder), which writing would replace; an output file that is a folder, an output folder
    that is a file; an existing output file without ``overwrite``; an output file whose folder is
    missing or not writable.  The messages name the user's path, never a temporary file.
    """
    outs = [(f, Path(p)) for f, p in files if p is not None]
    dirs = [(f, Path(p), beside) for f, p, beside in folders if p is not None]
    seen: dict[Path, str] = {}
    for flag, p in outs + [(f, p) for f, p, _ in dirs]:
        key = _resolved(p)
        if key in seen:
            raise fail(f"{seen[key]} and {flag} name the same file {p}: each output needs its own")
        seen[key] = flag
    ins = _input_files([Path(p) for p in inputs if p is not None])
    for flag, p in outs + [(f, p) for f, p, beside in dirs if not beside]:
        key = _resolved(p)
        if key in ins:
            raise fail(f"{flag} {p} is one of the inputs ({ins[key]}): writing it would replace the data")
    for flag, p in outs:
        if p.is_dir():
            raise fail(f"{flag} {p} is a folder; give a file name")
        if p.exists() and not overwrite:
            raise fail(f"{p} exists (use --overwrite to replace it)")
    for flag, p, _ in dirs:
        if p.exists() and not p.is_dir():
            raise fail(f"{flag} {p} is a file, not a folder")
    for flag, p in outs:
        parent = _resolved(p).parent
        if not parent.is_dir():
            raise fail(f"{p.parent}: no such folder")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise fail(f"{p.parent}: this folder is not writable")
    for flag, p, _ in dirs:
        if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
            raise fail(f"{p}: this folder is not writable")


def check_project(project: str) -> None:
    """A ``--project`` prefix must be a plain file-name part (no folder, no separator)."""
    if not project or project != Path(project).name or project in (".", "..") or "\\" in project:
        raise fail(f"--project must be a file name prefix without folders, got {project!r}")


def parse_pair(text: str, what: str, maximum: int = 100_000) -> tuple[int, int]:
    """``"1280x960"`` -> ``(1280, 960)``; bad text exits 2 naming the option ``what``."""
    try:
        a, b = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise fail(f"{what} must look like 1280x960, got {text!r}") from None
    if not (0 < a <= maximum and 0 < b <= maximum):
        raise fail(f"{what}: both numbers must be in 1..{maximum}, got {text!r}")
    return a, b


def camera_globs(values: Sequence[str]) -> Mapping[str, str] | None:
    """The ``--camera NAME=GLOB`` options as ``{name: glob}`` (None when there are none)."""
    from rigcal.pipeline.images import parse_camera_option
    with exit_on_error():
        return parse_camera_option(values) or None


def check_workers(workers: int | None, scheduler: str | None = None) -> None:
    """``--workers`` at least 1, and not beside ``--scheduler`` (a running cluster has its own workers)."""
    if workers is not None and workers < 1:
        raise fail(f"--workers must be at least 1, got {workers}")
    if workers is not None and scheduler is not None:
        raise fail("--workers and --scheduler exclude each other: --workers N starts N local workers, "
                   "--scheduler ADDRESS uses a running cluster's")


def print_detection(report) -> None:
    """A detection's per-image problems (stderr, one line each), its summary table and lines."""
    from rigcal.report.detection import detection_lines, detection_table
    for line in report.problems():
        warn(line)
    console.print(detection_table(report))
    for line in detection_lines(report):
        say(line)
