"""The YAML machinery the YAML formats share (OpenCV, Kalibr, ROS camera_info; private).

* Reading: :func:`load_yaml` parses one YAML document with PyYAML's safe composer into dicts
  (:class:`YamlMap`, which keeps the line of every key), lists and scalars; :func:`where` /
  :func:`key_line` find the line of a key (also in JSON text); :func:`as_floats` / :func:`as_int`
  turn values into checked numbers.  Everything malformed raises
  :class:`~rigcal.errors.FormatError` with the file and, where known, the line.
* Writing: :func:`yaml_float` (shortest round-trip float text that every YAML reader takes as a
  float), :func:`quoted` (a string YAML, JSON and OpenCV all read), :func:`flow_list` (``[ a, b ]``
  wrapped as ``cv2.FileStorage`` wraps it).

No format lives here: the formats are :mod:`rigcal.io.opencv_yaml`, :mod:`rigcal.io.kalibr` and
:mod:`rigcal.io.ros_camera_info`.
"""

from __future__ import annotations

import json
import math
import re
from os import PathLike
from typing import Any, Sequence

import numpy as np
import yaml
from numpy.typing import NDArray

from rigcal.errors import FormatError, InputError, shown
from rigcal.io.numbers import NumberError, parse_floats

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

__all__ = ["YamlMap", "load_yaml", "key_line", "where", "as_floats", "as_int", "shown", "yaml_float", "quoted",
           "flow_list"]


# ============================================================================================
# writing: numbers and strings
# ============================================================================================

def yaml_float(x: float) -> str:
    """Shortest round-trip text of ``x`` that every YAML reader takes as a float.

    ``repr`` but with a decimal point in the mantissa (``1.0e-05``, not ``1e-05``: YAML 1.1 readers
    such as PyYAML read the latter as a string).  Non-finite values are refused (:class:`InputError`).
    """
    x = float(x)
    if not math.isfinite(x):
        raise InputError(f"cannot write the non-finite value {x!r}")
    r = repr(x)
    if "e" in r:
        mant, exp = r.split("e")
        if "." not in mant:
            mant += ".0"
        r = f"{mant}e{exp}"
    return r


def quoted(s: str) -> str:
    """``s`` as a double-quoted string that YAML, JSON and OpenCV's YAML reader all take."""
    return json.dumps(str(s), ensure_ascii=False)


def flow_list(values: Sequence[float], indent: int = 7, width: int = 78) -> str:
    """``[ a, b, ... ]`` of floats, wrapped like ``cv2.FileStorage`` does (continuation ``indent``);
    ``width=0``: one line."""
    items = [yaml_float(v) for v in values]
    if width <= 0:
        return "[ " + ", ".join(items) + " ]"
    lines: list[str] = []
    cur = "["
    for i, it in enumerate(items):
        piece = f" {it}" + ("," if i < len(items) - 1 else "")
        if len(cur) + len(piece) > width - indent and cur != "[":
            lines.append(cur)
            cur = " " * (indent - 1)
        cur += piece
    lines.append(cur + " ]")
    return "\n".join(lines)


# ============================================================================================
# reading: YAML with line numbers
# ============================================================================================

class YamlMap(dict):
    """A YAML mapping: a dict plus ``line`` (1-based, of the mapping), ``lines`` (of each key), ``tag``."""

    line: int | None = None
    tag: str = ""

    def __init__(self) -> None:
        super().__init__()
        self.lines: dict[Any, int] = {}

    def line_of(self, key: Any) -> int | None:
        return self.lines.get(key, self.line)


def load_yaml(path: PathArg, text: str, opencv_directive: bool = False) -> Any:
    """Parse one YAML document into dicts (:class:`YamlMap`), lists and scalars, keeping key lines.

    ``opencv_directive``: blank out a first-line ``%YAML:1.0`` / ``%YAML 1.x`` (OpenCV's header, which
    is not valid YAML 1.1) before parsing; line numbers are unchanged.  Tags other than the standard
    ones are kept on mappings (``YamlMap.tag``) and ignored on scalars.  Duplicate keys, recursive
    aliases and syntax errors raise :class:`FormatError` with the line.
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    if opencv_directive:
        lines = text.split("\n")
        for i, ln in enumerate(lines):
            if ln.strip() == "" or ln.lstrip().startswith("#"):
                continue
            if ln.startswith("%YAML"):
                lines[i] = ""
            break
        text = "\n".join(lines)
    try:
        loader = yaml.SafeLoader(text)
    except yaml.reader.ReaderError as e:       # a control character: PyYAML checks the text first
        line = text.count("\n", 0, e.position) + 1 if isinstance(e.position, int) else None
        code = e.character if isinstance(e.character, int) else ord(str(e.character)[:1] or "\0")
        raise FormatError(path, line, f"control character 0x{code:02x} is not allowed in YAML") from None
    try:
        try:
            node = loader.get_single_node()
        except yaml.MarkedYAMLError as e:
            mark = e.problem_mark or e.context_mark
            msg = " ".join(str(x) for x in (e.context, e.problem) if x)
            raise FormatError(path, None if mark is None else mark.line + 1, f"not valid YAML: {msg}") from None
        except yaml.YAMLError as e:
            raise FormatError(path, None, f"not valid YAML: {e}") from None
        except RecursionError:
            raise FormatError(path, None, f"nested deeper than rigcal reads (at most {MAX_DEPTH} levels)") from None
        if node is None:
            raise FormatError(path, None, "the file is empty")
        return _convert(node, loader, path, set(), {}, [0], 0)
    finally:
        loader.dispose()


#: limits that keep a hostile file from exhausting the stack, memory or time: a camera file is a few
#: levels deep and has a few hundred values; an alias bomb (10 levels of 10 aliases) expands to 10^10
MAX_DEPTH = 100
MAX_NODES = 1_000_000


def _convert(node: Any, loader: Any, path: PathArg, active: set[int], done: dict[int, Any],
             count: list[int], depth: int) -> Any:
    """The Python value of ``node``: ``active`` holds the nodes being converted (a recursive alias),
    ``done`` the nodes converted already (an alias is converted once and shared, so that an alias
    bomb costs its size in the file, not its expansion), ``count`` the values made so far."""
    if id(node) in active:
        raise FormatError(path, node.start_mark.line + 1, "recursive YAML alias")
    if id(node) in done:
        return done[id(node)]
    if depth > MAX_DEPTH:
        raise FormatError(path, node.start_mark.line + 1, f"nested deeper than rigcal reads (at most {MAX_DEPTH} levels)")
    count[0] += 1
    if count[0] > MAX_NODES:
        raise FormatError(path, node.start_mark.line + 1, f"more than {MAX_NODES} values: not a camera file")
    if isinstance(node, yaml.MappingNode):
        active.add(id(node))
        out = YamlMap()
        out.line = node.start_mark.line + 1
        out.tag = node.tag or ""
        for knode, vnode in node.value:
            key = _convert(knode, loader, path, active, done, count, depth + 1)
            if isinstance(key, (dict, list)):
                raise FormatError(path, knode.start_mark.line + 1, "a mapping key must be a plain value")
            if key in out:
                raise FormatError(path, knode.start_mark.line + 1,
                                  f"key {key!r} appears twice (first on line {out.lines[key]})")
            out[key] = _convert(vnode, loader, path, active, done, count, depth + 1)
            out.lines[key] = knode.start_mark.line + 1
        active.discard(id(node))
        done[id(node)] = out
        return out
    if isinstance(node, yaml.SequenceNode):
        active.add(id(node))
        seq = [_convert(v, loader, path, active, done, count, depth + 1) for v in node.value]
        active.discard(id(node))
        done[id(node)] = seq
        return seq
    try:
        value = loader.construct_object(node, deep=True)
    except (yaml.YAMLError, ValueError, OverflowError):
        value = str(node.value)
    done[id(node)] = value
    return value


def key_line(text: str, key: str) -> int | None:
    """1-based line where ``key`` first appears as a key (YAML ``key:`` or JSON ``"key":``), else None."""
    pat = re.compile(r'^\s*(?:-\s*)?(?:"' + re.escape(key) + r'"|\'' + re.escape(key) + r'\'|'
                     + re.escape(key) + r')\s*:', re.M)
    m = pat.search(text)
    return None if m is None else text.count("\n", 0, m.start()) + 1


def where(tree: Any, key: Any, text: str) -> int | None:
    """Line of ``key`` in a loaded mapping (kept lines for YAML, a text search for JSON)."""
    if isinstance(tree, YamlMap):
        return tree.line_of(key)
    return key_line(text, str(key))


def as_floats(value: Any, path: PathArg, line: int | None, what: str) -> Array:
    """A flat list of finite numbers (numbers, or number strings such as YAML 1.1's ``1e-05``)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list):
        raise FormatError(path, line, f"{what}: expected a list of numbers, found {type(value).__name__}")
    tokens = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float, str)):
            raise FormatError(path, line, f"{what}: {shown(v)} is not a number")
        if isinstance(v, float) and not math.isfinite(v):
            raise FormatError(path, line, f"{what}: non-finite value {v!r}")
        try:
            tokens.append(repr(float(v)) if isinstance(v, (int, float)) else v.strip())
        except OverflowError:
            raise FormatError(path, line, f"{what}: {shown(v)} is too large for a number") from None
    try:
        return parse_floats(tokens)
    except NumberError as e:
        raise FormatError(path, line, f"{what}: {e.reason}") from None


def as_int(value: Any, path: PathArg, line: int | None, what: str, minimum: int = 1,
           maximum: int = 1_000_000_000) -> int:
    """``value`` as an integer in ``minimum..maximum`` (an integral float is taken); else FormatError."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise FormatError(path, line, f"{what}: expected an integer, found {shown(value)}")
    if value < minimum:
        raise FormatError(path, line, f"{what}: must be at least {minimum}, found {shown(value)}")
    if value > maximum:
        raise FormatError(path, line, f"{what}: must be at most {maximum}, found {shown(value)}")
    return value
