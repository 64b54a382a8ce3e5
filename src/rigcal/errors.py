"""The one error type of the library, :class:`RigcalError`, and its kinds.

Everything rigcal raises on purpose is a :class:`RigcalError`, so a caller can catch one type; the
kinds say what went wrong and decide the command line's exit code (:mod:`rigcal.cli._common`):

* :class:`InputError` — the input cannot be used as given: a malformed or missing file
  (:class:`FormatError`, which names the file and line), an invalid option value, an output that
  exists already (:class:`OutputExistsError`), a folder that is missing.  Exit code 2.
* :class:`DegenerateDataError` — well-formed data that cannot determine what is asked: too few
  views, coplanar points where a 3-D target is needed, robot motions without rotation.  Exit code 2.
* :class:`ArgumentTypeError` — a Python caller passed an argument of the wrong kind (a path where a
  :class:`~rigcal.dataset.Dataset` is taken, a dict where options are): the message says what the
  function takes and how to get it (:mod:`rigcal.arguments`).  Also a ``TypeError``.
* :class:`ConvergenceError` — the estimation ran but failed (no finite cost, a singular system, the
  solve did not converge where convergence is required).  Exit code 1.

Each kind also derives from the builtin exception a Python user would expect (``ValueError`` for
input and data, ``RuntimeError`` for convergence, ``FileExistsError`` for an existing output), so
code written against those keeps working.  Messages are one line, name the problem and the data
(file, line, camera, station), and never a command-line flag: the CLI adds the flag hint.

How a front end finds its hint: every error may carry ``option``, the name of the library
parameter the problem is about (the keyword a Python caller would change: ``"overwrite"``,
``"camera_globs"``, ``"poses"``, ``"pattern"``, ...), and ``suggestion``, a value of it that would
do (e.g. ``{"left": "left*", "right": "right*"}`` for ``camera_globs``).  Neither is part of
``str(e)``; :func:`rigcal.cli._common.message_for` turns them into the flag hint.
"""

from __future__ import annotations

import re
import reprlib
from os import PathLike
from typing import Any

__all__ = ["RigcalError", "InputError", "FormatError", "OutputExistsError", "DegenerateDataError",
           "ConvergenceError", "ArgumentTypeError", "one_line"]


def one_line(text: object) -> str:
    """``text`` with its line breaks (and the blanks around them) folded into single spaces."""
    return re.sub(r"\s*[\r\n]+\s*", " ", str(text)).strip()


class RigcalError(Exception):
    """Base of every error rigcal raises on purpose; ``str(e)`` is one line.

    ``option`` (keyword only): the library parameter the problem concerns, or None; ``suggestion``:
    a value for it that would help, or None (module docstring).  Both survive pickling.
    """

    option: str | None = None
    suggestion: Any = None

    def __init__(self, *args: object, option: str | None = None, suggestion: Any = None) -> None:
        super().__init__(*args)
        self.option = option
        self.suggestion = suggestion


class InputError(RigcalError, ValueError):
    """The input (a file, an option value, a path, an array's shape) cannot be used as given.

    One ``except`` catches every kind, and code written against ``ValueError`` keeps working:

    >>> from rigcal.geometry import matrix_from_rotvec
    >>> try:
    ...     matrix_from_rotvec([1.0, 2.0])
    ... except RigcalError as e:
    ...     print(type(e).__name__, isinstance(e, ValueError), "|", e)
    InputError True | matrix_from_rotvec: r must have shape (..., 3), got (2,)
    """


class DegenerateDataError(InputError):
    """Well-formed data that cannot determine the requested estimate (the message says why)."""


class ArgumentTypeError(RigcalError, TypeError):
    """A function of the library was given an argument of the wrong type; the message says what it takes."""


class ConvergenceError(RigcalError, RuntimeError):
    """An estimation ran and failed: no finite cost, a singular system, no convergence."""


class OutputExistsError(InputError, FileExistsError):
    """An output file exists and replacing it was not allowed (``overwrite=False``).

    ``path`` is the file; ``message`` says what is wrong (default ``"{path} exists"``).  ``option``
    is ``"overwrite"``, the parameter that allows the replacement: ``str(e)`` then ends with
    ``"; pass overwrite=True to replace it"``, which the CLI replaces by its flag.
    """

    def __init__(self, path: str | PathLike[str], message: str | None = None, *,
                 option: str | None = "overwrite", suggestion: Any = None) -> None:
        self.path = str(path)
        self.message = one_line(message if message is not None else f"{self.path} exists")
        super().__init__(self.message, option=option, suggestion=suggestion)

    def __str__(self) -> str:
        if self.option == "overwrite":
            return f"{self.message}; pass overwrite=True to replace it"
        return self.message

    def __reduce__(self):  # picklable across dask workers despite the extra argument
        return (type(self), (self.path, self.message), self.__dict__)


class FormatError(InputError):
    """A file could not be read or does not follow its format.

    ``str(e)`` is one line: ``"{path}:{line}: {message}"``, or ``"{path}: {message}"`` when the
    problem concerns the file as a whole (``line is None``).  Newlines in ``message`` are folded
    into spaces so the one-line promise holds for any message.

    >>> str(FormatError("shot3.pts", 7, "expected 5 numbers\\n(x y z u v), got 4"))
    'shot3.pts:7: expected 5 numbers (x y z u v), got 4'
    >>> isinstance(FormatError("a.par", None, "empty file"), InputError)
    True
    """

    def __init__(self, path: str | PathLike[str], line: int | None, message: str, *,
                 option: str | None = None, suggestion: Any = None) -> None:
        self.path = str(path)
        self.line = None if line is None else int(line)
        self.message = one_line(message)
        super().__init__(str(self), option=option, suggestion=suggestion)

    def __str__(self) -> str:
        if self.line is None:
            return f"{self.path}: {self.message}"
        return f"{self.path}:{self.line}: {self.message}"

    def __reduce__(self):  # keep pickling (e.g. across dask workers) working with our signature
        return (type(self), (self.path, self.line, self.message), self.__dict__)


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother, _REPR.maxlong = 1, 3, 3, 40, 40, 24


def shown(value: object) -> str:
    """A short ``repr`` of a value read from a file, for a message: a few items of one level, a few
    dozen characters (an aliased YAML structure can be huge, a string or integer thousands long)."""
    return _REPR.repr(value)
