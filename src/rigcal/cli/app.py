"""The ``rigcal`` Typer application: one module per command group registers its commands here.

Command groups: :mod:`.calibrate` (calibrate, handeye), :mod:`.images` (detect, refine),
:mod:`.simulate` (simulate, demo), :mod:`.export`, :mod:`.analysis` (uncertainty, diff,
crossvalidate), :mod:`.report`, :mod:`.classical` (compare-methods, volumetric, design, undistort,
fit-undistortion), :mod:`.measure` (triangulate, accuracy).  Every command parses, calls one library function and prints; the
shared consoles, error lines and exit codes are :mod:`._common`.  Nothing imports the CLI.

Start-up (issue 12): a command imports the library modules it runs inside its function, so that
``rigcal --help`` or ``rigcal calibrate`` do not load the detectors, exporters, analysis or simulator
they do not use (the one exception to DESIGN's imports-at-the-top rule, with ``rigcal/__init__``'s
lazy public names).
"""

from __future__ import annotations

import os
import signal
import sys
import warnings
from typing import List

import numpy as np
import typer
import typer.core
from rich.text import Text

from rigcal._version import __version__
from rigcal.cli import (
    analysis,
    calibrate,
    classical,
    export,
    images,
    measure,
    montecarlo,
    pantilt,
    projector,
    report,
    simulate,
)
from rigcal.cli._common import err_console

try:                                   # typer >= 0.2x carries its own copy of click
    from typer._click import exceptions as click_errors
except ImportError:                    # pragma: no cover - older typer on the click package
    from click import exceptions as click_errors

__all__ = ["app", "main", "expand_multi_value_options"]

class RigcalGroup(typer.core.TyperGroup):
    """The command group, with click's usage errors (a bad option value, an unknown option, a missing
    argument) as one ``error:`` line on stderr, like every other rigcal error, instead of typer's
    usage box: scripts and the corpus rely on one line per problem."""

    def main(self, *args, standalone_mode: bool = True, **kwargs):  # noqa: D401 - click's signature
        try:
            code = super().main(*args, standalone_mode=False, **kwargs)
        except click_errors.NoArgsIsHelpError as e:       # the help was printed already
            sys.exit(e.exit_code)
        except click_errors.ClickException as e:
            ctx = getattr(e, "ctx", None)
            hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
            err_console.print(Text.assemble(("error: ", "bold red"), e.format_message() + hint),
                              highlight=False, soft_wrap=True)
            sys.exit(e.exit_code)
        if not standalone_mode:
            return code
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(add_completion=False, no_args_is_help=True, cls=RigcalGroup,
                  help="rigcal: calibrate cameras and camera rigs, then measure with them.")

def _print_version(value: bool) -> None:
    if value:
        print(f"rigcal {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", is_eager=True, callback=_print_version,
                                       help="Print rigcal's version and exit.")) -> None:
    """rigcal: calibrate cameras and camera rigs, then measure with them."""


for _group in (calibrate, images, simulate, export, analysis, report, classical, measure, pantilt, montecarlo,
               projector):
    _group.register(app)

#: per command, the options that take every value up to the next option
MULTI_VALUE_OPTIONS = dict(images.MULTI_VALUE_OPTIONS)


def expand_multi_value_options(argv: List[str]) -> List[str]:
    """Let ``--images a b c`` stand for ``--images a --images b --images c`` (up to the next option)."""
    if not argv or argv[0] not in MULTI_VALUE_OPTIONS:
        return list(argv)
    names = MULTI_VALUE_OPTIONS[argv[0]]
    out: List[str] = [argv[0]]
    current: str | None = None
    for arg in argv[1:]:
        if arg == "--":
            current = None
            out.append(arg)
        elif arg.startswith("-") and len(arg) > 1:
            name, eq, value = arg.partition("=")
            current = name if name in names and not eq else None
            out.append(arg)
        elif current is not None and out[-1] != current:
            out += [current, arg]
        else:
            out.append(arg)
    return out


def quiet_libraries() -> None:
    """Keep the libraries' own chatter off the user's stderr, where rigcal promises one line per
    problem: numpy's RuntimeWarnings (rigcal checks for non-finite results itself and says so) and
    OpenCV's log (errors only; OPENCV_LOG_LEVEL set by the user wins)."""
    warnings.simplefilter("ignore", RuntimeWarning)
    np.seterr(all="ignore")
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")


class Terminated(BaseException):
    """SIGINT or SIGTERM, raised in the main thread so that every ``finally`` and temp-file cleanup
    runs (not KeyboardInterrupt: click turns that into a silent exit before it reaches us)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum: int, frame: object) -> None:
    raise Terminated(signum)


def main() -> None:
    """Console-script entry point: SIGINT exits 130 and SIGTERM 143, each with one line on stderr,
    after the writers have removed their temporary files (they clean up on any exception)."""
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    quiet_libraries()
    try:
        app(args=expand_multi_value_options(sys.argv[1:]), prog_name="rigcal")
    except (Terminated, KeyboardInterrupt) as e:
        sigint = not isinstance(e, Terminated) or e.signum == signal.SIGINT
        err_console.print(f"{'interrupted' if sigint else 'terminated'}; files already reported as written "
                          "stay, nothing else was written", highlight=False, soft_wrap=True)
        sys.exit(130 if sigint else 143)
    finally:
        # the command is over (its files written, or removed): a signal during the interpreter's shutdown
        # (joining a cluster's threads) must not raise Terminated inside threading._shutdown and print a
        # traceback; the default action ends the process by the signal (exit status 130 / 143)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
