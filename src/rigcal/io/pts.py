"""CalLab ``.pts`` point files: one file per station, read and written.

Source: the DLR CalLab manual, "OPERATION: INPUT" (K. H. Strobl, W. Sepp, DLR Institute of Robotics
and Mechatronics).  A ``.pts`` file holds, for one imaging station, the detected points of every
camera of the rig in rig order, the image sizes, and the positioning-system reading world->TCP::

    CIP                                                     <- magic word
    #World to TCP
         -158.537      5.19935     -54.5185      350.358      50.6219      325.064
    #
    # LEFT CAMERA                                           <- free label of the camera
    #
    # WIDTH  HEIGHT
             720         576
    #
    # Number of Points
             190
    # GRID Coordinates            PIXEL Coordinates
    # x    y    z                  x          y
         -80.1600     -100.050      0.00000      168.362      513.732
         ...                                                <- 190 lines "x y z u v"
    #
    # RIGHT CAMERA
    ...                                                     <- the same block for each camera

Conventions (DESIGN section 2):

* The world->TCP line is ``rx ry rz tx ty tz``: Euler ZYX angles of the movable frame in degrees,
  ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``, then the translation in mm.  The pose built from it maps TCP
  points into the world frame, i.e. it is ``T_world_tcp``.  When the user needs no TCP poses,
  CalDe writes an arbitrary one; :func:`write_pts` writes the identity for a station without one.
* ``x y z`` are the target points in the object frame (mm), ``u v`` the pixels with (0, 0) the
  centre of the upper-left pixel.
* Files are named ``<project><i>.pts`` with i = 0, 1, ...; :func:`read_pts_folder` orders stations
  by that number.

Reading is by tokens: ``#`` starts a comment anywhere on a line; blank and comment lines may
appear anywhere; fields may be separated by any whitespace (tabs too); line ends may be LF, CRLF
or CR.  The camera label is taken from the full-line comments before a block's ``WIDTH HEIGHT``
line: the first that contains the word "camera", else the first that is not one of the manual's
column headers.  Every malformed input raises
:class:`~rigcal.errors.FormatError` with the file and the 1-based line.

Point ids (a rigcal extension, compatible with the format): the manual's format has no id column, so a
point's id is its index in its camera block (0..N-1).  A view whose ids are not simply 0..N-1 (e.g. a
partial ChArUco view) is written with a trailing comment ``# id N`` on every point line; CalLab and any
reader that treats ``#`` as a comment skip it.  :func:`read_pts` takes the ids back when every point
line of a block carries one; a block where only some lines carry ``# id N`` (or an id is malformed,
negative or repeated) is refused with a :class:`FormatError` naming the line.  Other trailing comments
on point lines are ignored as before.

Header comments (a rigcal extension too): free one-line comments written right after the magic word,
e.g. ``# rigcal images: left07.jpg right07.jpg``; :func:`read_pts_file` returns them.  Two of them
carry meaning when present, so that what rigcal writes reads back as it was:

* ``# rigcal station: KEY`` — the station's key (its name): the user's own name for it, e.g. ``07``
  for the images ``left07.jpg``/``right07.jpg``.  Without it the station is named by the file stem.
* ``# rigcal: no world->TCP reading`` — the station has no robot reading and the world->TCP line
  (which the format requires) is a placeholder: the station is read back with ``T_world_tcp = None``
  instead of the placeholder's identity.  A line that no longer holds the identity (the user wrote
  the robot's reading into it) is read as that reading.
"""

from __future__ import annotations

import os
import re
from collections import Counter
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import MAX_IMAGE_SIDE
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import FormatError, InputError
from rigcal.geometry import check_transform, euler_zyx_from_matrix, matrix_from_euler_zyx
from rigcal.io.numbers import NumberError, format_floats, parse_floats, parse_int
from rigcal.io.textfile import read_lines, write_texts_atomic

PathArg = str | PathLike[str]

#: the header comment that names the station (its key), and the one that marks a placeholder pose
STATION_COMMENT = "rigcal station:"
NO_TCP_COMMENT = "rigcal: no world->TCP reading"

#: a trailing point-line comment that is meant as a point id: "id" and one more token
_ID_COMMENT = re.compile(r"\s*id\b(.*)", re.IGNORECASE)
_ID_FAST = re.compile(r"^[ \t]*id[ \t]+([0-9]{1,10})[ \t]*$", re.IGNORECASE | re.MULTILINE)

MAX_POINT_ID = 2**31 - 1   # ids index a target's points; a larger one is a typo or hostile (and no int64 fits 10^30)
#: comment texts that are the manual's column headers, not camera labels
_HEADER_COMMENT = re.compile(r"(world\s+to\s+tcp|width\b|height\b|number\s+of\s+points|grid\s+coord|x\s+y\s+z\b)",
                             re.IGNORECASE)


@dataclass
class _Record:
    """A line with data: its 1-based number, its tokens and the full-line comments before it."""

    line: int
    tokens: list[str]
    comments: list[str] = field(default_factory=list)
    trailing: str | None = None     # the comment after the data on the same line, if any


def _label(comments: Iterable[str]) -> str:
    """The camera label among a block's leading comments: the first that says 'camera', else the
    first that is not a column header, else ''."""
    texts = [" ".join(t.split()) for t in comments if t.strip() and not _HEADER_COMMENT.match(t.strip())]
    named = [t for t in texts if re.search(r"\bcamera\b", t, re.IGNORECASE)]
    return (named or texts or [""])[0]


@dataclass
class _Points:
    """The point lines of one camera block: their tokens (5 per line) and 1-based line numbers.

    A block read by the vectorised path (:func:`_fast_point_block`) has ``values`` (n, 5) and its
    ``ids`` (or None) instead of tokens and trailing comments."""

    tokens: list[str] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)
    trailing: list[str | None] = field(default_factory=list)   # comment after each point line
    values: NDArray[np.float64] | None = None
    ids: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return len(self.lines)


#: characters a point block may hold for the vectorised path: digits, signs, '.', exponents, blanks
_BLOCK_CHARS = str.maketrans("", "", "0123456789+-.eE \t\n")
#: a point line with a trailing "# id N" comment: (the numbers, the id)
_LINE_WITH_ID = re.compile(r"^([^#\n]*)#[ \t]*id[ \t]+([0-9]{1,10})[ \t]*$", re.IGNORECASE | re.MULTILINE)


def _fast_point_block(chunk: list[str]) -> tuple[NDArray[np.float64], NDArray[np.int64] | None] | None:
    """The n lines ``chunk`` as an (n, 5) array and their ids, in a few C-level passes, or None when
    they are anything but plain point lines (5 finite decimal numbers each, and on every line or none a
    trailing ``# id N`` with distinct N in range): the line-by-line parser then reads them and explains
    what is wrong.  Values are those ``float()`` gives (numpy's loadtxt rounds correctly)."""
    text = "\n".join(chunk)
    ids = None
    if "#" in text:
        found = _LINE_WITH_ID.findall(text)
        if len(found) != len(chunk):
            return None
        text = "\n".join(c for c, _ in found)
        ids = np.array([i for _, i in found], dtype=np.int64)
        if ids.max(initial=0) > MAX_POINT_ID or np.unique(ids).size != ids.size:
            return None
    if text.translate(_BLOCK_CHARS):
        return None                     # nan, inf, '1_0', ',' or another character: the careful path
    try:
        values = np.loadtxt(text.splitlines(), dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        return None
    if values.shape != (len(chunk), 5) or not np.isfinite(values).all():
        return None
    return values, ids


class _Parser:
    """A cursor over the lines of one file that yields data records, plus the error helpers."""

    def __init__(self, path: Path, lines: list[str]) -> None:
        self.path = path
        self.lines = lines
        self.i = 0                      # index of the next unread line
        self.last_line = len(lines)

    def error(self, line: int | None, message: str) -> FormatError:
        return FormatError(self.path, line, message)

    def next(self) -> _Record | None:
        """The next line with data (None at the end), collecting the full-line comments before it."""
        comments: list[str] = []
        while self.i < len(self.lines):
            content, hash_, comment = self.lines[self.i].partition("#")
            self.i += 1
            tokens = content.split()
            if tokens:                  # a trailing comment on a data line belongs to that line
                return _Record(self.i, tokens, comments, comment if hash_ else None)
            if hash_:
                comments.append(comment.strip())
        return None

    def peek(self, ahead: int = 1) -> _Record | None:
        """The ``ahead``-th next record without consuming it."""
        saved = self.i
        try:
            rec = None
            for _ in range(ahead):
                rec = self.next()
            return rec
        finally:
            self.i = saved

    def take(self, what: str) -> _Record:
        rec = self.next()
        if rec is None:
            raise self.error(self.last_line, f"the file ends where {what} was expected")
        return rec

    def ints(self, rec: _Record, n: int, what: str) -> list[int]:
        if len(rec.tokens) != n:
            raise self.error(rec.line, f"{what}: expected {n} integer{'s' if n > 1 else ''}, "
                                       f"found {len(rec.tokens)} field{'s' if len(rec.tokens) != 1 else ''}")
        values = []
        for k, tok in enumerate(rec.tokens):
            try:
                v = parse_int(tok)
            except NumberError as e:
                raise self.error(rec.line, f"{what}: field {k + 1}: {e.reason}") from None
            if v < 0:
                raise self.error(rec.line, f"{what}: field {k + 1} is negative ({v})")
            values.append(v)
        return values

    def floats(self, tokens: list[str], lines: Sequence[int], n_fields: int, what: str) -> NDArray[np.float64]:
        try:
            return parse_floats(tokens).reshape(len(lines), n_fields)
        except NumberError as e:
            raise self.error(lines[e.index // n_fields],
                             f"{what}: field {e.index % n_fields + 1}: {e.reason}") from None

    def points(self, n: int, count_line: int, name: str) -> _Points:
        """The n point lines after a block's count."""
        out = _Points()
        if n == 0:                      # the comments that follow belong to the next block
            return out
        while self.i < len(self.lines) and not self.lines[self.i].partition("#")[0].strip():
            self.i += 1                 # the column-header comments before the points
        # fast paths: the next n lines are exactly the points (no comment or blank line among them)
        chunk = self.lines[self.i:self.i + n]
        if len(chunk) == n:
            fast = _fast_point_block(chunk)
            if fast is not None:
                out.values, out.ids = fast
                out.lines = list(range(self.i + 1, self.i + n + 1))
                out.trailing = [None] * n
                self.i += n
                return out
            if "#" not in "".join(chunk):
                split, trailing = list(map(str.split, chunk)), [None] * n
            else:                       # e.g. point lines with a trailing "# id N"
                parts = [line.partition("#") for line in chunk]
                split = [content.split() for content, _, _ in parts]
                trailing = [comment if hash_ else None for _, hash_, comment in parts]
            if all(len(f) == 5 for f in split):
                out.tokens = [t for f in split for t in f]
                out.lines = list(range(self.i + 1, self.i + n + 1))
                out.trailing = trailing
                self.i += n
                return out
        # general path, line by line, explaining what is wrong
        while len(out) < n:
            rec = self.peek()
            if rec is None:
                raise self.error(count_line, f"{name} declares {n} points, but the file ends "
                                             f"after {len(out)} point lines")
            if len(rec.tokens) != 5:
                if self._block_start_ahead():
                    raise self.error(count_line, f"{name} declares {n} points, but only {len(out)} "
                                                 f"point lines follow (the next block starts at line "
                                                 f"{rec.line})")
                raise self.error(rec.line, f"{name}: a point line needs 5 fields x y z u v, "
                                           f"found {len(rec.tokens)}")
            self.next()
            out.tokens += rec.tokens
            out.lines.append(rec.line)
            out.trailing.append(rec.trailing)
        return out

    def point_ids(self, pts: _Points, name: str) -> NDArray[np.int64] | None:
        """The ids of a block's ``# id N`` comments: None when no line has one; all lines or none."""
        if pts.values is not None:      # read (and checked) by the vectorised path
            return pts.ids
        if all(c is None for c in pts.trailing):
            return None
        # fast path: every comment is exactly "id N" and the ids are distinct and in range (one regex
        # over the block); anything else goes through the line-by-line checks below, which explain it
        found = _ID_FAST.findall("\n".join("" if c is None else c for c in pts.trailing))
        if len(found) == len(pts.trailing):
            ids_fast = np.array(found, dtype=np.int64)
            if ids_fast.max(initial=0) <= MAX_POINT_ID and np.unique(ids_fast).size == ids_fast.size:
                return ids_fast
        ids: list[int | None] = []
        for line, comment in zip(pts.lines, pts.trailing):
            m = _ID_COMMENT.match(comment) if comment is not None else None
            if m is None:
                ids.append(None)
                continue
            value = m.group(1).split()
            if len(value) != 1:
                raise self.error(line, f"{name}: a point id comment must be '# id N', found '#{comment.strip()}'")
            try:
                v = parse_int(value[0])
            except NumberError as e:
                raise self.error(line, f"{name}: point id: {e.reason}") from None
            if v < 0:
                raise self.error(line, f"{name}: point id {v} is negative")
            ids.append(v)
        given = [i is not None for i in ids]
        if not any(given):
            return None
        if not all(given):
            k = given.index(False)
            raise self.error(pts.lines[k], f"{name}: this point line has no '# id N' comment, but other point "
                                           f"lines of the block have one (give ids on every line or on none)")
        seen: dict[int, int] = {}
        for line, v in zip(pts.lines, ids):
            if not 0 <= v <= MAX_POINT_ID:
                raise self.error(line, f"{name}: point id {str(v)[:24]}{'...' if len(str(v)) > 24 else ''} is "
                                       f"outside 0..{MAX_POINT_ID}")
            if v in seen:
                raise self.error(line, f"{name}: point id {v} repeats the id of line {seen[v]}")
            seen[v] = line
        return np.asarray(ids, dtype=np.int64)

    def _block_start_ahead(self) -> bool:
        """True when the next records are 'WIDTH HEIGHT' and a point count (a new camera block)."""
        size, count = self.peek(1), self.peek(2)
        return (size is not None and count is not None and len(size.tokens) == 2
                and all(t.isdigit() for t in size.tokens) and len(count.tokens) == 1
                and count.tokens[0].isdigit())


@dataclass
class PtsFile:
    """Everything a ``.pts`` file holds: the station, the camera labels, the magic word and the
    header comments (full-line comments before the world->TCP line, except its ``World to TCP``
    header, e.g. ``["station 7: left07.jpg right07.jpg"]``)."""

    station: Station
    labels: list[str]
    magic: str = "CIP"
    comments: list[str] = field(default_factory=list)


def _parse(path: Path) -> PtsFile:
    parser = _Parser(path, read_lines(path))
    if parser.peek() is None:
        raise parser.error(None, "the file has only comments: expected a magic word (e.g. CIP), "
                                 "the world->TCP line and the camera blocks")
    magic = parser.take("the magic word")
    if len(magic.tokens) != 1 or magic.tokens[0][0] in "+-.0123456789":
        raise parser.error(magic.line, f"expected the magic word (e.g. CIP) as the first line, "
                                       f"found {' '.join(magic.tokens)[:40]!r}")

    tcp = parser.take("the world->TCP line (rx ry rz tx ty tz)")
    header = [c for c in magic.comments + tcp.comments
              if c and not re.fullmatch(r"world\s+to\s+tcp", c.strip(), re.IGNORECASE)]
    if len(tcp.tokens) != 6:
        raise parser.error(tcp.line, f"expected the world->TCP line: 6 numbers rx ry rz (degrees) "
                                     f"tx ty tz (mm), found {len(tcp.tokens)} field(s)")
    rx, ry, rz, tx, ty, tz = parser.floats(tcp.tokens, [tcp.line], 6, "world->TCP line")[0]
    T_world_tcp = np.eye(4)
    T_world_tcp[:3, :3] = matrix_from_euler_zyx(*np.deg2rad([rx, ry, rz]))
    T_world_tcp[:3, 3] = (tx, ty, tz)

    labels: list[str] = []
    blocks: list[tuple[tuple[int, int], _Points]] = []
    while parser.peek() is not None:
        c = len(blocks) + 1
        size_rec = parser.take("a camera block")
        label = _label(size_rec.comments)
        name = f"camera block {c}" + (f" ({label})" if label else "")
        if blocks and len(size_rec.tokens) == 5:
            raise parser.error(size_rec.line, f"extra point line: camera block {c - 1}"
                                              f"{f' ({labels[-1]})' if labels[-1] else ''} declares "
                                              f"{len(blocks[-1][1])} points, but more point lines follow")
        width, height = parser.ints(size_rec, 2, f"{name}: image size WIDTH HEIGHT")
        if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE):
            raise parser.error(size_rec.line, f"{name}: image size {width}x{height}: both must be in "
                                              f"1..{MAX_IMAGE_SIDE} pixels")
        count_rec = parser.take(f"the number of points of {name}")
        (n,) = parser.ints(count_rec, 1, f"{name}: number of points")
        pts = parser.points(n, count_rec.line, name)
        blocks.append(((width, height), pts, parser.point_ids(pts, name)))
        labels.append(label)

    if not blocks:
        raise parser.error(parser.last_line, "no camera block after the world->TCP line")
    # one vectorised conversion for the points of all cameras the fast path did not read
    slow = [p for _, p, _ in blocks if p.values is None]
    values = parser.floats([t for p in slow for t in p.tokens], [ln for p in slow for ln in p.lines], 5,
                           "point line")
    views: list[View] = []
    offset = 0
    for size, pts, ids in blocks:
        if pts.values is not None:
            block = pts.values
        else:
            block = values[offset:offset + len(pts)]
            offset += len(pts)
        views.append(View(object_points=block[:, :3], image_points=block[:, 3:], image_size=size, point_ids=ids))
    keys = [c[len(STATION_COMMENT):].strip() for c in header if c.startswith(STATION_COMMENT)]
    name = keys[0] if keys and keys[0] else path.stem
    # the mark names a placeholder: a line the user has since filled with a reading is that reading
    if any(c.strip() == NO_TCP_COMMENT for c in header) and np.array_equal(T_world_tcp, np.eye(4)):
        T_world_tcp = None
    station = Station(views=views, T_world_tcp=T_world_tcp, name=name)
    return PtsFile(station, labels, magic.tokens[0], header)


def read_pts_file(path: PathArg) -> PtsFile:
    """Read a CalLab ``.pts`` file with its labels, magic word and header comments (:class:`PtsFile`).

    Raises :class:`FormatError` (file, line, reason) for anything malformed.
    """
    return _parse(Path(path))


def read_pts_with_labels(path: PathArg) -> tuple[Station, list[str]]:
    """Read a CalLab ``.pts`` file: the :class:`Station` and the camera labels of its comments.

    ``labels[i]`` is the label of camera block i as written (e.g. ``"LEFT CAMERA"``), or ``""``
    when the block has none.  ``Station.name`` is the key of a ``# rigcal station:`` header comment,
    else the file stem; ``Station.T_world_tcp`` the pose of the world->TCP line (see the module
    docstring), None when a ``# rigcal: no world->TCP reading`` comment marks it a placeholder; point ids are those of the ``# id N`` comments
    when a block has them, else 0..N-1.
    Raises :class:`FormatError` (file, line, reason) for anything malformed.
    """
    f = _parse(Path(path))
    return f.station, f.labels


def read_pts(path: PathArg) -> Station:
    """Read a CalLab ``.pts`` file into a :class:`Station` (see :func:`read_pts_with_labels`)."""
    return _parse(Path(path)).station


# --------------------------------------------------------------------------------------------
# folders of stations
# --------------------------------------------------------------------------------------------

def _natural_key(path: Path) -> tuple:
    parts = re.split(r"([0-9]+)", path.stem)
    return tuple((1, int(p), "") if p.isdigit() else (0, 0, p.lower()) for p in parts if p) + (str(path),)


def find_pts_files(paths: PathArg | Sequence[PathArg]) -> list[Path]:
    """The ``.pts`` files named by ``paths`` (files, or folders whose ``*.pts`` files count), in
    natural order of their names (``shot2`` before ``shot10``), duplicates removed.

    A path that does not exist raises :class:`FormatError`; so does finding no file at all, and an
    entry ``*.pts`` of a folder that is not a readable file (a folder, a dangling link).
    """
    if isinstance(paths, (str, PathLike)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise FormatError("<no path>", None, "no .pts file or folder given")
    found: dict[Path, Path] = {}
    real_parents: dict[Path, Path] = {}

    def real_path(q: Path) -> Path:
        """``q.resolve()``, with one resolve per folder: a file that is no link is its folder's real
        path plus its name (a thousand files need one realpath, not a thousand)."""
        if q.is_symlink():
            return q.resolve()
        if q.parent not in real_parents:
            real_parents[q.parent] = q.parent.resolve()
        return real_parents[q.parent] / q.name

    for p in paths:
        if p.is_dir():
            # one scan of the folder: its entries know whether they are files or links without a stat each
            real_folder = p.resolve()
            with os.scandir(p) as entries:
                for e in sorted(entries, key=lambda e: e.name):
                    if not e.name.lower().endswith(".pts") or e.name.lower() == ".pts":
                        continue
                    q = p / e.name
                    if not e.is_file():     # a folder, a dangling link or a link loop named *.pts
                        raise FormatError(q, None, "named like a point file but not a readable file "
                                                   "(a folder, or a link to nothing)")
                    # a link is known by its target (two names of one file are one station)
                    found.setdefault(q.resolve() if e.is_symlink() else real_folder / e.name, q)
        elif p.is_file():
            found.setdefault(real_path(p), p)
        else:
            raise FormatError(p, None, "no such file or folder")
    if not found:
        n_images = _count_images(paths)
        if n_images:
            raise FormatError(", ".join(map(str, paths)), None,
                              f"no .pts files found, but {n_images} image(s): detect the calibration target in them "
                              f"(give its pattern)", option="images_need_pattern")
        raise FormatError(", ".join(map(str, paths)), None, "no .pts files found")
    return sorted(found.values(), key=_natural_key)


#: file name endings of the images a folder given for .pts files may hold instead (said, not read)
_IMAGE_ENDINGS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp")


def _count_images(paths: Sequence[Path]) -> int:
    """How many of ``paths`` (and the entries of its folders) are named like images."""
    n = 0
    for p in paths:
        names = [e.name for e in os.scandir(p)] if p.is_dir() else [p.name]
        n += sum(1 for name in names if name.lower().endswith(_IMAGE_ENDINGS))
    return n


def camera_names_from_labels(labels: Sequence[str]) -> list[str]:
    """Camera names from .pts labels: the first word, lower-cased (``"LEFT CAMERA"`` -> ``"left"``).

    When a label is empty or two names coincide, all cameras are named ``cam0, cam1, ...``.
    """
    names = [lab.split()[0].lower() if lab.split() else "" for lab in labels]
    if any(not n for n in names) or len(set(names)) != len(names):
        return [f"cam{i}" for i in range(len(labels))]
    return names


def read_pts_folder(paths: PathArg | Sequence[PathArg]) -> Dataset:
    """Read the stations of ``.pts`` files and/or folders into a :class:`Dataset`.

    Stations are ordered by the station number i of ``<project><i>.pts`` (natural sort, see
    :func:`find_pts_files`); camera names come from the labels of the first file
    (:func:`camera_names_from_labels`).  Every station must have the first file's number of
    cameras with the same image sizes, else :class:`FormatError` names the offending file.
    """
    files = find_pts_files(paths)
    stations: list[Station] = []
    first_labels: list[str] = []
    for f in files:
        station, labels = read_pts_with_labels(f)
        if not stations:
            first_labels = labels
        elif len(station.views) != len(stations[0].views):
            raise FormatError(f, None, f"{len(station.views)} cameras, but {files[0]} has "
                                       f"{len(stations[0].views)}")
        else:
            for c, (view, first) in enumerate(zip(station.views, stations[0].views)):
                if tuple(view.image_size) != tuple(first.image_size):
                    raise FormatError(f, None, f"camera {c + 1} ({labels[c]}) has images of "
                                               f"{view.image_size[0]}x{view.image_size[1]} pixels, but "
                                               f"{first.image_size[0]}x{first.image_size[1]} in {files[0]}")
        stations.append(station)
    # a name that two files give (shot0.pts in two folders) is told apart by the file's folder
    count = Counter(s.name for s in stations)
    for f, s in zip(files, stations):
        if count[s.name] > 1:
            s.name = f"{f.parent.name}/{s.name}"
    return Dataset(stations=stations, camera_names=camera_names_from_labels(first_labels))


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------

def default_labels(n_cameras: int) -> list[str]:
    """Labels written when none are given: the manual's LEFT/RIGHT for two cameras, else CAM<i>."""
    if n_cameras == 2:
        return ["LEFT CAMERA", "RIGHT CAMERA"]
    return [f"CAM{i} CAMERA" for i in range(n_cameras)]


def _row(fields: Sequence[str], width: int) -> str:
    return "".join(f" {f:>{width - 1}}" for f in fields) + "\n"


def _id_suffixes(view: View, station: Station, c: int) -> list[str] | None:
    """The ``  # id N`` trailing comments of a view's point lines, None when its ids are 0..N-1."""
    ids = np.asarray(view.point_ids, dtype=np.int64)
    if np.array_equal(ids, np.arange(len(ids))):
        return None
    if ids.size and ids.min() < 0:
        raise InputError(f"station {station.name!r}: camera {c} has a negative point id")
    if len(np.unique(ids)) != len(ids):
        raise InputError(f"station {station.name!r}: camera {c} has repeated point ids")
    return [f"  # id {i}" for i in ids.tolist()]


def format_pts(station: Station, labels: Sequence[str] | None = None, magic: str = "CIP",
               comments: Sequence[str] = ()) -> str:
    """The text of a ``.pts`` file for ``station`` in the manual's layout (see module docstring).

    Numbers are written with the shortest representation that re-reads exactly.  A station without
    ``T_world_tcp`` gets the identity as the placeholder the format needs, marked by the header comment
    ``# rigcal: no world->TCP reading`` (read back as None).  ``comments`` are written as ``# text`` lines right after the
    magic word (one line each; newlines are folded).  A view whose point ids are not 0..N-1 gets a
    trailing ``# id N`` on every point line.  Raises :class:`ValueError` for data the format cannot
    hold (non-finite values, a non-rigid pose, a wrong number of labels, a magic that is not one
    word, negative or repeated point ids).
    """
    n_cams = len(station.views)
    labels = default_labels(n_cams) if labels is None else [" ".join(str(s).split()) for s in labels]
    if len(labels) != n_cams:
        raise InputError(f"{len(labels)} labels for {n_cams} cameras")
    if not re.fullmatch(r"[A-Za-z_][^\s#]*", magic):
        raise InputError(f"the magic word must be one word starting with a letter, got {magic!r}")
    T = np.eye(4) if station.T_world_tcp is None else np.asarray(station.T_world_tcp, dtype=float)
    if not np.all(np.isfinite(T)):
        raise InputError(f"station {station.name!r}: T_world_tcp has non-finite values")
    try:
        check_transform(T)
    except ValueError as e:
        raise InputError(f"station {station.name!r}: T_world_tcp: {e}") from None
    angles = np.rad2deg(euler_zyx_from_matrix(T[:3, :3])) + 0.0   # + 0.0 turns -0.0 into 0.0
    if station.T_world_tcp is None and NO_TCP_COMMENT not in comments:
        comments = [*comments, NO_TCP_COMMENT]
    out = [f"{magic}\n", *(f"# {' '.join(str(c).split())}\n" for c in comments), "#World to TCP\n",
           _row(format_floats(np.concatenate([angles, T[:3, 3]])), 13)]
    for c, (view, label) in enumerate(zip(station.views, labels)):
        data = np.hstack([view.object_points, view.image_points])
        if not np.all(np.isfinite(data)):
            raise InputError(f"station {station.name!r}: camera {c} has non-finite point coordinates")
        w, h = view.image_size
        if w < 0 or h < 0:
            raise InputError(f"station {station.name!r}: camera {c} has a negative image size {view.image_size}")
        out += ["#\n", f"# {label}\n" if label else "#\n", "#\n", "# WIDTH  HEIGHT\n",
                f" {w:>11d} {h:>11d}\n", "# \n", "# Number of Points\n", f" {len(data):>11d}\n",
                "# GRID Coordinates            PIXEL Coordinates\n",
                "# x    y    z                  x          y\n"]
        suffixes = _id_suffixes(view, station, c)
        if suffixes is None:            # one format operation for the whole block
            out.append((" %12s %12s %12s %12s %12s\n" * len(data)) % tuple(format_floats(data)))
        else:
            fields = format_floats(data)
            out += [(" %12s %12s %12s %12s %12s" % tuple(fields[5 * k:5 * k + 5])) + suffixes[k] + "\n"
                    for k in range(len(data))]
    return "".join(out)


def write_pts(path: PathArg, station: Station, labels: Sequence[str] | None = None, magic: str = "CIP",
              overwrite: bool = False, comments: Sequence[str] = ()) -> Path:
    """Write ``station`` as a CalLab ``.pts`` file (atomically; see :func:`format_pts`).

    An existing file is replaced only with ``overwrite=True`` (else :class:`FileExistsError`);
    on any failure nothing is left behind.
    """
    return write_texts_atomic([(path, format_pts(station, labels, magic, comments))], overwrite)[0]


def _with_key(station: Station, stem: str, comments: Sequence[str]) -> list[str]:
    """The header comments of a station, with its key recorded when the file name would not give it."""
    comments = list(comments)
    if station.name and station.name != stem and not any(str(c).startswith(STATION_COMMENT) for c in comments):
        comments.insert(0, f"{STATION_COMMENT} {station.name}")
    return comments


def write_pts_folder(dataset: Dataset, folder: PathArg, project: str = "shot",
                     labels: Sequence[str] | None = None, magic: str = "CIP",
                     overwrite: bool = False, comments: Sequence[Sequence[str]] | None = None) -> list[Path]:
    """Write every station of ``dataset`` as ``<folder>/<project><i>.pts`` (i = 0, 1, ...).

    ``comments[i]``, when given, are the header comments of station i (see :func:`format_pts`).  A
    station whose name is not the file's stem gets its name recorded (``# rigcal station: NAME``), so
    that :func:`read_pts_folder` gives the same names back.

    Labels default to ``"<NAME> CAMERA"`` from the dataset's camera names, so that
    :func:`read_pts_folder` gives the names back.  All files are written or none: existing files
    are checked first (:class:`FileExistsError` unless ``overwrite``), and a failure removes what
    this call wrote.  The folder is created when missing.
    """
    if not re.fullmatch(r"[A-Za-z0-9_\-.]*[A-Za-z_\-.]", project):
        raise InputError(f"project {project!r}: use letters, digits, '_', '-', '.', not ending in a "
                         "digit (the station number follows it)")
    if labels is None:
        labels = [f"{name.upper()} CAMERA" for name in dataset.camera_names]
    if comments is not None and len(comments) != dataset.n_stations:
        raise InputError(f"{len(comments)} comment lists for {dataset.n_stations} stations")
    texts = [format_pts(s, labels, magic, _with_key(s, f"{project}{i}", () if comments is None else comments[i]))
             for i, s in enumerate(dataset.stations)]
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return write_texts_atomic([(folder / f"{project}{i}.pts", t) for i, t in enumerate(texts)], overwrite)
