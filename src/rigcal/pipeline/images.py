"""Grouping calibration images into stations and cameras.

:func:`group_images` turns image files and folders into an :class:`ImageSet`: the camera names in
rig order and, per station, one image path (or None) per camera.  Three rules, tried in this order:

1. **Camera globs** (``camera_globs={"left": "left*.jpg", "right": "right*.jpg"}``, the CLI's
   ``--camera NAME=GLOB``): an image belongs to the camera whose glob its name matches (a glob with a
   ``/`` is matched against the end of the path, e.g. ``cams/left/*.png``); matching is
   case-insensitive.  Stations are paired by the last number in the file name (``left07.jpg`` with
   ``right07.jpg``; ``07`` and ``7`` are the same station) and ordered by it.  Images matching no glob
   are left out (:attr:`ImageSet.ignored`).  Cameras are in the order of the globs.
2. **CalLab names** ``<project><i>.<camera>[.<free>].<ext>`` (the CalLab manual's
   ``<alphanumeric#i>.(left|right|upper|lower|0|1|2|...).*png``; png, jpg, jpeg and the other
   common image extensions are accepted), e.g. ``shot0.left.free.png``, ``shot12.1.raw.jpg``.
   Station i is the number at the end of the project part, stations ordered by i; the station key
   is the project part with its number as written (``shot3``).  Camera order:
   ``left``/``upper`` first, then ``right``/``lower`` (with all four: left, upper, right, lower),
   then numeric labels in numeric order; numeric label N is named ``camN``.  The rule applies as
   soon as one image follows it, and then every image must.
3. **One camera**: no globs and no CalLab names: every image is a station of the single camera
   ``cam0``, in natural order of the file names (``img2`` before ``img10``); the station key is the
   file stem (with its folder, ``a/img1``, when two folders hold the same stem).  When the names plainly belong to several cameras (``left01.jpg``, ``right01.jpg``)
   this is refused with a hint to pass the globs.

The keys are the user's own names, never a renumbering: they name the stations in every output.
A station where a camera has no image keeps that slot as None.  Ambiguous input raises
:class:`rigcal.errors.InputError` (a ``ValueError``) with a one-line message: two images for one camera and station, an image that
matches two globs, a glob that matches nothing, an image without a number to pair it by, names that
break the CalLab rule once it applies.

Folders contribute their files in every image format OpenCV reads (:data:`FOLDER_EXTENSIONS`: png,
jpg/jpeg, tif/tiff, bmp, pgm/ppm/pnm/pbm, webp, jp2, exr, hdr, ...; extensions case-insensitive, not
recursive; a file that turns out unreadable is reported by the detection job, one line per image);
files named explicitly are taken whatever their extension; the same file named twice counts once.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path, PurePosixPath
from typing import Iterator, Mapping, Sequence

from rigcal.errors import InputError

PathArg = str | PathLike[str]

#: extensions a folder contributes
#: (the formats of OpenCV's imread: cv2.imread's documentation, "Image file reading and writing"; EXR
#: and some others only where OpenCV's build enables them: an image it cannot read gets its one line)
FOLDER_EXTENSIONS = (".png", ".jpg", ".jpeg", ".jpe", ".tif", ".tiff", ".bmp", ".dib", ".pgm", ".ppm", ".pnm",
                     ".pbm", ".pxm", ".webp", ".jp2", ".exr", ".hdr", ".pic", ".sr", ".ras", ".avif")
_EXT_PATTERN = "|".join(e.lstrip(".") for e in FOLDER_EXTENSIONS)

_CALLAB = re.compile(r"(?P<project>[A-Za-z0-9_\-]*?)(?P<i>[0-9]+)\.(?P<camera>left|right|upper|lower|[0-9]+)"
                     r"(?:\.(?P<free>.+))?\.(?P<ext>" + _EXT_PATTERN + ")", re.IGNORECASE)
_WORD_RANK = {"left": (0, 0), "upper": (0, 1), "right": (1, 0), "lower": (1, 1)}
_CAMERA_WORD = re.compile(r"left|right|upper|lower|cam(era)?[_\-]?[0-9]*")
_NUMBER = re.compile(r"[0-9]+")


@dataclass
class ImageSet:
    """Images grouped into stations: ``stations[k] = (station_key, [path or None per camera])``."""

    camera_names: list[str]
    stations: list[tuple[str, list[Path | None]]]
    rule: str = "single"                              # "globs", "callab" or "single"
    ignored: list[Path] = field(default_factory=list)  # images that matched no camera glob

    @property
    def n_cameras(self) -> int:
        return len(self.camera_names)

    @property
    def n_stations(self) -> int:
        return len(self.stations)

    def images(self) -> Iterator[tuple[int, int, Path]]:
        """``(station index, camera index, path)`` for every image, in station then camera order."""
        for s, (_, paths) in enumerate(self.stations):
            for c, p in enumerate(paths):
                if p is not None:
                    yield s, c, p

    @property
    def n_images(self) -> int:
        return sum(1 for _ in self.images())

    def station_index(self, key: str) -> int | None:
        """Index of the station with ``key`` (None when there is none).

        An exact match first; else keys compare case-insensitively with numbers by value, so that
        ``7`` finds the station ``07``; else, for a key that is only a number (as an older rigcal
        recorded them), the one station whose key ends in that number (``1`` finds ``shot1`` or
        ``left01``).
        """
        for s, (k, _) in enumerate(self.stations):
            if k == key:
                return s
        loose = [s for s, (k, _) in enumerate(self.stations) if _loose_key(k) == _loose_key(key)]
        if len(loose) == 1:
            return loose[0]
        if str(key).strip().isdigit():
            by_number = [s for s, (k, _) in enumerate(self.stations)
                         if (m := re.search(r"([0-9]+)$", k)) and int(m.group(1)) == int(key)]
            if len(by_number) == 1:
                return by_number[0]
        return None


def _loose_key(key: str) -> tuple:
    """A station key for tolerant comparison: lower case, digit runs by their value."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"([0-9]+)", str(key).strip().lower()) if p)


# --------------------------------------------------------------------------------------------
# collecting files
# --------------------------------------------------------------------------------------------

def natural_key(name: str) -> tuple:
    """Sort key that orders the numbers in a name by value (``img2`` before ``img10``)."""
    parts = re.split(r"([0-9]+)", name)
    return tuple((1, int(p), "") if p.isdigit() else (0, 0, p.lower()) for p in parts if p) + (name,)


def collect_images(paths: Sequence[PathArg]) -> list[Path]:
    """The image files named by ``paths`` (files, or folders whose png/jpg/jpeg files count).

    Raises :class:`rigcal.errors.InputError` for a path that does not exist and when no image is found.
    """
    if isinstance(paths, (str, PathLike)):
        paths = [paths]
    if not paths:
        raise InputError("no image file or folder given")
    found: dict[Path, Path] = {}
    for p in map(Path, paths):
        if p.is_dir():
            candidates = sorted((q for q in p.iterdir() if q.suffix.lower() in FOLDER_EXTENSIONS and q.is_file()),
                                key=lambda q: natural_key(q.name))
        elif p.is_file():
            candidates = [p]
        else:
            raise InputError(f"{p}: no such file or folder")
        for q in candidates:
            found.setdefault(q.resolve(), q)
    if not found:
        raise InputError(f"{', '.join(map(str, paths))}: no images found (folders contribute the image formats "
                         f"OpenCV reads: {', '.join(FOLDER_EXTENSIONS)})")
    return list(found.values())


# --------------------------------------------------------------------------------------------
# the rules
# --------------------------------------------------------------------------------------------

def _last_number(path: Path) -> str | None:
    """The last number in the file stem as written (``left07`` -> ``"07"``), None when there is none."""
    numbers = _NUMBER.findall(path.stem)
    return numbers[-1] if numbers else None


def _before_last_number(path: Path) -> str:
    """The file stem up to its last number (``img001`` -> ``img``, ``left07`` -> ``left``)."""
    m = re.search(r"[0-9]+(?=[^0-9]*$)", path.stem)
    return path.stem[:m.start()] if m else path.stem


def _assemble(camera_names: list[str], entries: list[tuple[int, str, int, Path]], rule: str) -> ImageSet:
    """Stations from ``(station number, station key, camera index, path)`` entries, ordered by number.

    A station's key is the key of its image of the first camera in rig order that has one (the
    user's own text: ``07`` stays ``07``); a repeated (number, camera) is an error.
    """
    table: dict[int, list[Path | None]] = {}
    keys: dict[int, dict[int, str]] = {}
    for number, key, c, path in entries:
        slots = table.setdefault(number, [None] * len(camera_names))
        if slots[c] is not None:
            raise InputError(f"two images for camera {camera_names[c]!r} at station {key}: "
                             f"{slots[c]} and {path}")
        slots[c] = path
        keys.setdefault(number, {})[c] = key
    ordered = sorted(table)
    return ImageSet(camera_names, [(keys[k][min(keys[k])], table[k]) for k in ordered], rule)


def _glob_matches(path: Path, glob: str) -> bool:
    glob = glob.replace("\\", "/").lower()
    if "/" not in glob:
        return PurePosixPath(path.name.lower()).match(glob)
    return PurePosixPath(path.as_posix().lower()).match(glob) or \
        PurePosixPath(path.resolve().as_posix().lower()).match(glob)


def _group_by_globs(files: list[Path], camera_globs: Mapping[str, str]) -> ImageSet:
    names = list(camera_globs)
    for n in names:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", n):
            raise InputError(f"camera name {n!r}: use letters, digits, '_' and '-', starting with a letter",
                             option="camera_globs")
    if len({n.lower() for n in names}) != len(names):
        raise InputError(f"camera names repeat: {', '.join(names)}", option="camera_globs")
    entries: list[tuple[int, int, Path]] = []
    ignored: list[Path] = []
    used = [False] * len(names)
    for f in files:
        hits = [c for c, n in enumerate(names) if _glob_matches(f, camera_globs[n])]
        if not hits:
            ignored.append(f)
            continue
        if len(hits) > 1:
            raise InputError(f"{f} matches the globs of cameras {' and '.join(names[c] for c in hits)}",
                             option="camera_globs")
        used[hits[0]] = True
        number = _last_number(f)
        if number is None:
            raise InputError(f"{f}: no number in the file name to pair it with the other cameras' images")
        entries.append((int(number), number, hits[0], f))
    for c, n in enumerate(names):
        if not used[c]:
            raise InputError(f"camera {n!r}: the glob {camera_globs[n]!r} matches none of the images",
                             option="camera_globs")
    # the key is the part the cameras' names share: the number (left07, right07 -> 07), with the
    # text before it when every image has the same (a/img001, b/img001 -> img001)
    prefixes = {_before_last_number(f) for _, _, _, f in entries}
    if len(prefixes) == 1:
        prefix = prefixes.pop()
        entries = [(number, prefix + key, c, f) for number, key, c, f in entries]
    out = _assemble(names, entries, "globs")
    out.ignored = ignored
    return out


def _callab_camera_order(labels: set[str]) -> list[str]:
    words = sorted((lab for lab in labels if not lab.isdigit()), key=lambda w: _WORD_RANK[w])
    numbers = sorted((lab for lab in labels if lab.isdigit()), key=int)
    if len({int(n) for n in numbers}) != len(numbers):
        raise InputError(f"camera labels {', '.join(sorted(numbers))} name the same camera number twice")
    return words + numbers


def _group_callab(files: list[Path], matches: list[re.Match | None]) -> ImageSet:
    for f, m in zip(files, matches):
        if m is None:
            good = next(g for g, mm in zip(files, matches) if mm is not None)
            raise InputError(f"{f}: does not follow the CalLab naming <project><i>.<camera>.<free>.png "
                             f"that {good.name} follows (camera = left|right|upper|lower|0|1|...)")
    labels = [m.group("camera").lower() for m in matches]
    order = _callab_camera_order(set(labels))
    names = [f"cam{int(lab)}" if lab.isdigit() else lab for lab in order]
    entries = [(int(m.group("i")), m.group("project") + m.group("i"), order.index(lab), f)
               for f, m, lab in zip(files, matches, labels)]
    return _assemble(names, entries, "callab")


def _name_prefix(path: Path) -> str:
    """The file stem without its last number and separators, lower-case (``Left_07`` -> ``left``)."""
    return re.sub(r"[0-9]+(?=[^0-9]*$)", "", path.stem).strip("_-. ").lower()


def _group_single(files: list[Path]) -> ImageSet:
    prefixes = {_name_prefix(f) for f in files}
    if len(prefixes) > 1 and all(_CAMERA_WORD.fullmatch(p) for p in prefixes):
        raise InputError(f"the image names look like {len(prefixes)} cameras ({', '.join(sorted(prefixes))}); "
                         "say which images belong to which camera", option="camera_globs",
                         suggestion={p: f"{p}*" for p in sorted(prefixes)})
    ordered = sorted(files, key=lambda f: natural_key(f.name))
    stems = Counter(f.stem for f in ordered)
    # a stem that two folders share is told apart by its folder: ``a/img1`` and ``b/img1``
    keys = [f.stem if stems[f.stem] == 1 else f"{f.parent.name}/{f.stem}" for f in ordered]
    if len(set(keys)) != len(keys):
        keys = [f.as_posix().rsplit(".", 1)[0] for f in ordered]
    return ImageSet(["cam0"], [(k, [f]) for k, f in zip(keys, ordered)], "single")


def group_images(paths: Sequence[PathArg], camera_globs: Mapping[str, str] | None = None) -> ImageSet:
    """Group image files/folders into stations and cameras (rules in the module docstring).

    Raises :class:`rigcal.errors.InputError` (one line) for missing paths, no images, and ambiguous input.
    """
    files = collect_images(paths)
    if camera_globs:
        return _group_by_globs(files, camera_globs)
    matches = [_CALLAB.fullmatch(f.name) for f in files]
    if any(m is not None for m in matches):
        return _group_callab(files, matches)
    return _group_single(files)


def parse_camera_option(values: Sequence[str]) -> dict[str, str]:
    """``["left=left*.jpg", "right=right*.jpg"]`` (the CLI's ``--camera``) -> ``{name: glob}``."""
    out: dict[str, str] = {}
    for v in values:
        name, eq, glob = v.partition("=")
        name, glob = name.strip(), glob.strip()
        if not eq or not name or not glob:
            raise InputError(f"camera glob {v!r}: expected NAME=GLOB, e.g. left='left*.jpg'", option="camera_globs")
        if name in out:
            raise InputError(f"camera {name} is given twice", option="camera_globs")
        out[name] = glob
    return out
