"""JSON text read safely: one reader for every JSON file rigcal takes (result JSON, OpenCV JSON).

:func:`parse_json` is ``json.loads`` with what a file from elsewhere needs (RFC 8259 has no NaN or
infinities, yet Python's and other tools' writers emit ``NaN``, ``Infinity`` and numbers such as
``1e400`` that overflow to infinity):

* a non-finite number (``NaN``, ``Infinity``, ``-Infinity``, a float that overflows) is refused, and
  the message names where it is in the document, e.g. ``cameras[0].fx: NaN is not a finite number``;
* an integer of more than :data:`MAX_INT_DIGITS` digits is refused the same way when the document
  goes through the standard parser (orjson, the fast path, reads it as a float; the readers' range
  checks then refuse it: no field of a calibration needs such a number);
* nesting too deep for the parser and malformed JSON give one :class:`FormatError` with the file
  and, for a syntax error, the line.

``null`` is left as ``None``: rigcal's own writer uses it for "not known" (a pose of a camera that did
not see the target), and the readers decide where it is allowed.
"""

from __future__ import annotations

import json
import math
from os import PathLike
from typing import Any

import orjson

from rigcal.errors import FormatError

__all__ = ["parse_json", "MAX_INT_DIGITS"]

#: the longest integer (digits, sign not counted) a JSON file may hold
MAX_INT_DIGITS = 30


class _Refused:
    """Stands in for a number :func:`parse_json` refuses until its place in the document is found."""

    __slots__ = ("text", "why")

    def __init__(self, text: str, why: str) -> None:
        self.text, self.why = text, why


def _where(obj: Any) -> tuple[str, _Refused] | None:
    """The path (``a.b[2].c``) and marker of the first refused number, depth first in document order."""
    stack: list[tuple[str, Any]] = [("", obj)]
    while stack:
        path, node = stack.pop()
        if isinstance(node, _Refused):
            return path or "the document", node
        if isinstance(node, dict):
            items = [(f"{path}.{k}" if path else str(k), v) for k, v in node.items()]
        elif isinstance(node, list):
            items = [(f"{path}[{i}]", v) for i, v in enumerate(node)]
        else:
            continue
        stack.extend(reversed(items))
    return None


def parse_json(path: str | PathLike[str], text: str, what: str = "file") -> Any:
    """The JSON document ``text`` (read from ``path``), or :class:`FormatError` (module docstring).

    ``what`` names the kind of file in the nesting message ("nested deeper than a {what} can be").
    A valid document is parsed by orjson (several times faster on the large arrays of a result file);
    anything orjson refuses (NaN, infinities, overflow, bad syntax, deep nesting) is parsed again by the
    standard library with the hooks below, which say what and where.
    """
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        pass
    refused: list[_Refused] = []

    def constant(name: str) -> _Refused:
        refused.append(_Refused(name, "is not a finite number"))
        return refused[-1]

    def number(s: str) -> float | _Refused:
        v = float(s)
        if math.isfinite(v):
            return v
        refused.append(_Refused(s, "is not a finite number (too large for a double)"))
        return refused[-1]

    def integer(s: str) -> int | _Refused:
        if len(s.lstrip("-")) > MAX_INT_DIGITS:
            refused.append(_Refused(s, f"is too large (more than {MAX_INT_DIGITS} digits)"))
            return refused[-1]
        return int(s)

    try:
        obj = json.loads(text, parse_constant=constant, parse_float=number, parse_int=integer)
    except RecursionError:
        raise FormatError(path, None, f"nested deeper than a {what} can be") from None
    except json.JSONDecodeError as e:
        raise FormatError(path, e.lineno, f"not valid JSON: {e.msg}") from None
    if refused:
        found = _where(obj)
        where, marker = found if found is not None else ("a number", refused[0])
        shown = marker.text if len(marker.text) <= 24 else marker.text[:12] + "..." + marker.text[-6:]
        raise FormatError(path, None, f"{where}: {shown} {marker.why}")
    return obj
