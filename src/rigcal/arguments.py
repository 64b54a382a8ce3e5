"""Validators of the public functions' arguments, at the boundary (``check_*``, as pytransform3d's).

A Python caller who passes a path where a :class:`~rigcal.dataset.Dataset` is taken, or a dict where a
:class:`~rigcal.calib.stage1.Stage1Options` is, gets an :class:`~rigcal.errors.ArgumentTypeError` (a
RigcalError and a TypeError) that says what the function takes and how to get it::

    >>> import rigcal
    >>> rigcal.calibrate("sim/")
    Traceback (most recent call last):
    ...
    rigcal.errors.ArgumentTypeError: calibrate takes a Dataset; read files with rigcal.read_dataset('sim/')

The checks are by type only (cheap; the values are checked where they are used).  This module sits on the
floor of :mod:`rigcal.errors` (it imports nothing else of rigcal): the checks of rigcal's own types live beside
them (:func:`rigcal.dataset.check_dataset`, :func:`rigcal.result.check_models`,
:func:`rigcal.result.check_calibration`).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from rigcal.errors import ArgumentTypeError, InputError, shown

__all__ = ["check_options", "check_path", "check_paths", "check_distance", "check_count", "check_instances", "is_path",
           "paths_text", "kind_of"]


def is_path(value: Any) -> bool:
    """A file or folder name: ``str`` or ``os.PathLike``."""
    return isinstance(value, (str, os.PathLike))


def paths_text(value: Any) -> str:
    if is_path(value):
        return repr(os.fspath(value))
    return repr([os.fspath(v) for v in value])


def _all_paths(value: Any) -> bool:
    return isinstance(value, (list, tuple)) and len(value) > 0 and all(is_path(v) for v in value)


def kind_of(value: Any) -> str:
    return f"{type(value).__name__} {shown(value)}"


def check_options(value: Any, cls: type, fn: str, example: str) -> Any:
    """``value`` when it is an instance of the options class ``cls`` or None, else ArgumentTypeError."""
    if value is None or isinstance(value, cls):
        return value
    hint = f"rigcal.{cls.__name__}(**options)" if isinstance(value, dict) else example
    raise ArgumentTypeError(f"{fn} takes its options as a {cls.__name__} (or None), not {kind_of(value)}: {hint}",
                            option="options")


def check_path(value: Any, fn: str, name: str = "path") -> Any:
    """``value`` when it is a file name (str or os.PathLike), else ArgumentTypeError."""
    if is_path(value):
        return value
    if hasattr(value, "cameras") and hasattr(value, "camera_names"):     # a Calibration or ModelSet
        raise ArgumentTypeError(f"{fn} takes a file name as {name}; this is a {type(value).__name__} already",
                                option=name)
    raise ArgumentTypeError(f"{fn} takes a file name (str or pathlib.Path) as {name}, not {kind_of(value)}",
                            option=name)


def check_paths(value: Any, fn: str, name: str = "paths") -> list:
    """A list of file or folder names from one name or a sequence of them, else ArgumentTypeError."""
    if is_path(value):
        return [value]
    if hasattr(value, "stations") and hasattr(value, "camera_names"):    # a Dataset
        raise ArgumentTypeError(f"{fn} takes file or folder names as {name}; this is a {type(value).__name__} "
                                f"already", option=name)
    if isinstance(value, (list, tuple)) and all(is_path(v) for v in value):
        return list(value)
    raise ArgumentTypeError(f"{fn} takes a file or folder name, or a list of them, as {name}, not {kind_of(value)}",
                            option=name)


def check_distance(value: Any, fn: str, name: str = "distance") -> float | None:
    """A depth: a positive number, or None / inf for points at infinity; else ArgumentTypeError / InputError."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ArgumentTypeError(f"{fn} takes {name} as a number (the depth, camera z, in the target's units) or None "
                                f"for points at infinity, not {kind_of(value)}", option=name)
    v = float(value)
    if np.isinf(v) and v > 0:
        return None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{fn}: {name} must be a positive depth or None (infinity), got {value!r}", option=name)
    return v


def check_count(value: Any, fn: str, name: str, minimum: int = 1) -> int:
    """A whole number >= ``minimum``; ArgumentTypeError for another type, InputError below the minimum."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ArgumentTypeError(f"{fn} takes {name} as a whole number, not {kind_of(value)}", option=name)
    if value < minimum:
        raise InputError(f"{fn}: {name} must be at least {minimum}, got {value}", option=name)
    return int(value)


def check_instances(values: Any, cls: type, fn: str, name: str) -> list:
    """``values`` as a list when it is a list or tuple of ``cls``, else ArgumentTypeError naming the first wrong one."""
    if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple)):
        raise ArgumentTypeError(f"{fn} takes {name} as a list of {cls.__name__}, not {kind_of(values)}", option=name)
    for i, v in enumerate(values):
        if not isinstance(v, cls):
            raise ArgumentTypeError(f"{fn} takes {name} as a list of {cls.__name__}; item {i} is {kind_of(v)}",
                                    option=name)
    return list(values)
