"""Reading text files into :class:`FormatError`-clean lines, and writing them atomically.

* :func:`read_lines` returns the lines of a text file (any of LF, CRLF, CR line ends) and turns
  every way a file can fail to open into a :class:`~rigcal.errors.FormatError` (it and
  :func:`read_text`, :func:`read_bytes` live in :mod:`rigcal.textread`, re-exported here).
* :func:`write_texts_atomic` writes one or more files so that either all of them end up complete
  or none is touched: every text goes to a temporary file beside its target first, and only when
  all are written are they moved into place.  Existing targets are never replaced unless
  ``overwrite=True``; that check is made for all targets before anything is written.
"""

from __future__ import annotations

import os
import secrets
from os import PathLike
from pathlib import Path
from typing import Sequence

from rigcal.errors import InputError, OutputExistsError
from rigcal.textread import read_bytes, read_lines, read_text

__all__ = ["read_bytes", "read_lines", "read_text", "write_text_atomic", "write_texts_atomic"]

PathArg = str | PathLike[str]


def _temp_name(target: Path) -> Path:
    return target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def _place(tmp: Path, target: Path, overwrite: bool) -> None:
    """Move a finished temporary file onto ``target`` (no-clobber unless ``overwrite``)."""
    if overwrite:
        os.replace(tmp, target)
        return
    try:
        os.link(tmp, target)            # atomic and fails if target appeared meanwhile
    except FileExistsError:
        raise OutputExistsError(target) from None
    except OSError:                     # file system without hard links: check, then rename
        if target.exists():
            raise OutputExistsError(target) from None
        os.replace(tmp, target)
        return
    os.unlink(tmp)


def write_texts_atomic(files: Sequence[tuple[PathArg, str]], overwrite: bool = False) -> list[Path]:
    """Write ``(path, text)`` pairs all-or-nothing; return the paths written.

    Raises :class:`~rigcal.errors.OutputExistsError` (a FileExistsError naming the file) before writing
    anything when a target exists and ``overwrite`` is False.  On any failure the temporary files are
    removed; targets that were already moved into place by this call are removed again when they did
    not exist before.
    """
    targets = [Path(p) for p, _ in files]
    resolved = [t.resolve() for t in targets]
    if len(set(resolved)) != len(resolved):
        twice = next(t for k, t in enumerate(targets) if resolved[k] in resolved[:k])
        raise InputError(f"{twice}: the same file is named twice")
    existed = [t.exists() for t in targets]
    if not overwrite:
        for t, e in zip(targets, existed):
            if e:
                raise OutputExistsError(t)
    for t in targets:
        if t.is_dir():
            raise InputError(f"{t} is a folder")
    temps: list[Path] = []
    placed: list[Path] = []
    try:
        for t, (_, text) in zip(targets, files):
            tmp = _temp_name(t)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # umask applies
            temps.append(tmp)
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        for t, tmp, e in zip(targets, temps, existed):
            _place(tmp, t, overwrite)
            if not e:
                placed.append(t)
    except BaseException:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
        for t in placed:
            t.unlink(missing_ok=True)
        raise
    return targets


def write_text_atomic(path: PathArg, text: str, overwrite: bool = False) -> Path:
    """Write one text file atomically (see :func:`write_texts_atomic`)."""
    return write_texts_atomic([(path, text)], overwrite)[0]
