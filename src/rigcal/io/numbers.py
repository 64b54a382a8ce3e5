"""Number tokens of the text formats: strict, vectorised parsing and loss-free formatting.

Parsing accepts plain decimal numbers only (``-12``, ``3.5``, ``.5``, ``1e-3``): no NaN, no
infinity, no ``1_000``, no non-ASCII digits, even though Python's ``float`` takes them.  A whole
list of tokens is checked and converted at once; only when that fails is the list walked to find and
explain the first bad token.

Formatting uses Python's ``repr`` of a float: the shortest decimal string that reads back as exactly
the same double, so every file written by :mod:`rigcal.io` re-reads without loss.
"""

from __future__ import annotations

import math
import re
from typing import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_INTEGER = re.compile(r"[+-]?[0-9]+")
_NUMBER_CHARS = str.maketrans("", "", "0123456789+-.eE")


class NumberError(ValueError):
    """Token ``index`` of a list is not an acceptable number; ``reason`` says why (one line)."""

    def __init__(self, index: int, reason: str) -> None:
        self.index = index
        self.reason = reason
        super().__init__(reason)


def _explain(index: int, token: str) -> NumberError:
    shown_token = token if len(token) <= 40 else token[:20] + "..." + token[-8:]
    if _NUMBER.fullmatch(token):            # well-formed but out of range, e.g. 1e999
        return NumberError(index, f"{shown_token!r} is out of the range of a double")
    try:
        value = float(token)
    except ValueError:
        return NumberError(index, f"{shown_token!r} is not a number")
    if math.isnan(value):
        return NumberError(index, f"{token!r}: NaN values are not allowed")
    if math.isinf(value):
        return NumberError(index, f"{token!r}: infinite values are not allowed")
    return NumberError(index, f"{token!r} is not a plain decimal number")


def parse_floats(tokens: Sequence[str]) -> NDArray[np.float64]:
    """Finite doubles of ``tokens`` (1-D array); :class:`NumberError` names the first bad token."""
    if not tokens:
        return np.empty(0)
    # the character check rules out nan, inf, '1_0' and non-ASCII digits, which float() would take
    if "".join(tokens).translate(_NUMBER_CHARS) == "":
        try:
            values = np.fromiter(map(float, tokens), dtype=np.float64, count=len(tokens))
        except ValueError:
            pass
        else:
            if np.isfinite(values).all():
                return values
    for i, t in enumerate(tokens):
        if not _NUMBER.fullmatch(t) or not math.isfinite(float(t)):
            raise _explain(i, t)
    raise AssertionError("unreachable: a token failed conversion but none is bad")  # pragma: no cover


def parse_int(token: str) -> int:
    """An integer token (``720``, not ``720.0``); :class:`NumberError` (index 0) otherwise."""
    if not _INTEGER.fullmatch(token):
        raise NumberError(0, f"{token!r} is not an integer")
    return int(token)


def format_float(x: float) -> str:
    """Shortest decimal text that reads back as exactly ``x`` (``repr`` of the double)."""
    return repr(float(x))


def format_floats(values: ArrayLike | Iterable[float]) -> list[str]:
    """:func:`format_float` of every element of ``values`` (flattened, C order)."""
    return list(map(repr, np.asarray(values, dtype=float).ravel().tolist()))
