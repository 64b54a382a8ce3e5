"""Reading text files that come from elsewhere: non-empty, UTF-8, with one clear error otherwise.

:func:`read_lines` (for line-based formats: a few stray non-UTF-8 bytes in comments are tolerated)
and :func:`read_text` (strict UTF-8) refuse a missing, unreadable or empty file, UTF-16 text and NUL
bytes with a :class:`~rigcal.errors.FormatError` naming the file (and the line where it applies); a
UTF-8 byte-order mark is dropped.  (Top level, not in :mod:`rigcal.io`, so that :mod:`rigcal.result`
can read its JSON without importing the format readers; :mod:`rigcal.io.textfile` re-exports them.)
"""

from __future__ import annotations

import tomllib
from os import PathLike
from pathlib import Path

from rigcal.errors import FormatError

__all__ = ["read_bytes", "read_lines", "read_text"]

PathArg = str | PathLike[str]


def read_lines(path: PathArg) -> list[str]:
    """Lines of a text file without their line ends.

    A few bytes that are not UTF-8 are replaced (they can only matter inside comments; a number that
    contains one is then reported as not a number); a UTF-8 byte-order mark is dropped.  A missing,
    unreadable or empty file, a UTF-16 file, one with NUL bytes or mostly not UTF-8 raises
    :class:`FormatError`.
    """
    data = _text_bytes(path)
    text = data.decode("utf-8", errors="replace")
    if text.count("\ufffd") > max(16, len(text) // 20):       # mostly not UTF-8: binary, or another encoding
        line = text[:text.index("\ufffd")].count("\n") + 1
        raise FormatError(Path(path), line, "not UTF-8 text")
    return text.removeprefix("\ufeff").splitlines()            # a UTF-8 byte-order mark is no content


def read_bytes(path: PathArg) -> bytes:
    """The bytes of a non-empty file; a missing, unreadable or empty file raises :class:`FormatError`."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise FormatError(p, None, "no such file") from None
    except IsADirectoryError:
        raise FormatError(p, None, "is a folder, not a file") from None
    except OSError as e:
        raise FormatError(p, None, f"cannot read: {e.strerror or e}") from None
    if not data.strip():
        raise FormatError(p, None, "the file is empty")
    return data


def _text_bytes(path: PathArg) -> bytes:
    """The bytes of a non-empty file that can be UTF-8 text: UTF-16 and NUL bytes refused."""
    data = read_bytes(path)
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise FormatError(Path(path), None, "not UTF-8 text (UTF-16: save it as UTF-8)")
    if b"\x00" in data:
        line = data[:data.index(b"\x00")].count(b"\n") + 1
        raise FormatError(Path(path), line, "not UTF-8 text (a NUL byte: a binary file?)")
    return data


def read_text(path: PathArg) -> str:
    """A non-empty UTF-8 text file without its byte-order mark; bytes that are not UTF-8, UTF-16 and
    NUL bytes raise :class:`FormatError` with their line."""
    data = _text_bytes(path)
    try:
        return data.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise FormatError(Path(path), line, "not UTF-8 text") from None


def read_toml(path: PathArg) -> dict:
    """The TOML document of a text file (:func:`read_text`); bad TOML raises :class:`FormatError` with
    the parser's line and column."""
    try:
        return tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as e:
        raise FormatError(Path(path), None, f"not a TOML file: {e}") from None
