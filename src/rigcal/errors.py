"""The one error type of the library, :class:`RigcalError`, and its kinds.

Everything rigcal raises on purpose is a :class:`RigcalError`, so a caller can catch one type; the
kinds say what went wrong and decide the command line's exit code (:mod:`rigcal.cli._common`):

* :class:`InputError` — the input cannot be used as given: a malformed or missing file
  (:class:`FormatError`, which names the file and line), an invalid option value, an output that
  exists already (:class:`OutputExistsError`), a folder that is missing.  Exit code 2.
* :class:`DegenerateDataError` — well-formed data that cannot determine what is asked: too few
  views, coplanar points where a 3-D target is needed, robot motions without rotation.  Exit code 2.
* :class:`ConvergenceError` — the estimation ran but failed (no finite cost, a singular system, the
  solve did not converge where convergence is required).  Exit code 1.

Each kind also derives from the builtin exception a Python user would expect (``ValueError`` for
input and data, ``RuntimeError`` for convergence, ``FileExistsError`` for an existing output), so
code written against those keeps working.  Messages are one line, name the problem and the data
(file, line, camera, station), and never a command-line flag: the CLI adds the flag hint.
"""

from __future__ import annotations

import re
from os import PathLike

__all__ = ["RigcalError", "InputError", "FormatError", "OutputExistsError", "DegenerateDataError",
           "ConvergenceError", "one_line"]


def one_line(text: object) -> str:
    """``text`` with its line breaks (and the blanks around them) folded into single spaces."""
    return re.sub(r"\s*[\r\n]+\s*", " ", str(text)).strip()


class RigcalError(Exception):
    """Base of every error rigcal raises on purpose; ``str(e)`` is one line."""


class InputError(RigcalError, ValueError):
    """The input (a file, an option value, a path) cannot be used as given."""


class DegenerateDataError(InputError):
    """Well-formed data that cannot determine the requested estimate (the message says why)."""


class ConvergenceError(RigcalError, RuntimeError):
    """An estimation ran and failed: no finite cost, a singular system, no convergence."""


class OutputExistsError(InputError, FileExistsError):
    """An output file exists and replacing it was not allowed (``overwrite=False``).

    ``path`` is the file; the message names it.  The CLI adds how to allow the replacement.
    """

    def __init__(self, path: str | PathLike[str], message: str | None = None) -> None:
        self.path = str(path)
        self.message = one_line(message if message is not None else f"{self.path} exists")
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message

    def __reduce__(self):  # picklable across dask workers despite the extra argument
        return (type(self), (self.path, self.message))


class FormatError(InputError):
    """A file could not be read or does not follow its format.

    ``str(e)`` is one line: ``"{path}:{line}: {message}"``, or ``"{path}: {message}"`` when the
    problem concerns the file as a whole (``line is None``).  Newlines in ``message`` are folded
    into spaces so the one-line promise holds for any message.
    """

    def __init__(self, path: str | PathLike[str], line: int | None, message: str) -> None:
        self.path = str(path)
        self.line = None if line is None else int(line)
        self.message = one_line(message)
        super().__init__(str(self))

    def __str__(self) -> str:
        if self.line is None:
            return f"{self.path}: {self.message}"
        return f"{self.path}:{self.line}: {self.message}"

    def __reduce__(self):  # keep pickling (e.g. across dask workers) working with our signature
        return (type(self), (self.path, self.line, self.message))
