"""The corpus cases (see the package docstring): :data:`CASES`, built from small edit helpers.

Names in ``argv`` and edits are relative to the case folder, ``{d}`` in ``argv`` is that folder.
An edit is ``(relpath, op)`` where ``op(path)`` changes the file (or makes a folder, a link...).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

Op = Callable[[Path], None]
Edit = tuple[str, Op]


@dataclass(frozen=True)
class Case:
    group: str
    name: str
    argv: tuple[str, ...]
    edits: tuple[Edit, ...] = ()
    code: int = 2
    says: tuple[str, ...] = ()
    names: str | None = None            # default: the base name of the first edited file
    writes: tuple[str, ...] = ()        # outputs an accepted case (code 0) must write
    warns: tuple[str, ...] = ()         # substrings of warning lines an accepted case must print

    @property
    def id(self) -> str:
        return f"{self.group}: {self.name}"

    @property
    def named(self) -> str | None:
        if self.names is not None:
            return self.names or None
        return Path(self.edits[0][0]).name if self.edits else None


# ---------------------------------------------------------------------------------------- edits

def replace(rel: str, old: str, new: str, count: int = 1, regex: bool = False) -> Edit:
    """Replace the first ``count`` occurrences of ``old`` (must be present) in a text file."""
    def op(p: Path) -> None:
        text = p.read_text(encoding="utf-8")
        if regex:
            out, n = re.subn(old, new, text, count=count)
        else:
            n = text.count(old)
            out = text.replace(old, new, count)
        assert n, f"corpus edit: {old!r} not in {rel}"
        p.write_text(out, encoding="utf-8")
    return rel, op


def set_line(rel: str, number: int, new: str | None) -> Edit:
    """Replace (or, with None, delete) the 1-based line ``number``."""
    def op(p: Path) -> None:
        lines = p.read_text(encoding="utf-8").split("\n")
        if new is None:
            del lines[number - 1]
        else:
            lines[number - 1] = new
        p.write_text("\n".join(lines), encoding="utf-8")
    return rel, op


def field_of_line(rel: str, number: int, index: int, value: str) -> Edit:
    """Replace the whitespace-separated field ``index`` of line ``number``."""
    def op(p: Path) -> None:
        lines = p.read_text(encoding="utf-8").split("\n")
        fields = lines[number - 1].split()
        fields[index] = value
        lines[number - 1] = "  ".join(fields)
        p.write_text("\n".join(lines), encoding="utf-8")
    return rel, op


def write(rel: str, content: str | bytes) -> Edit:
    def op(p: Path) -> None:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content.encode("utf-8") if isinstance(content, str) else content)
    return rel, op


def transform(rel: str, fn: Callable[[bytes], bytes]) -> Edit:
    def op(p: Path) -> None:
        p.write_bytes(fn(p.read_bytes()))
    return rel, op


def delete(rel: str) -> Edit:
    def op(p: Path) -> None:
        if p.is_dir():
            import shutil
            shutil.rmtree(p)
        else:
            p.unlink()
    return rel, op


def mkdir(rel: str) -> Edit:
    return rel, lambda p: p.mkdir(parents=True)


def symlink(rel: str, target: str) -> Edit:
    return rel, lambda p: os.symlink(target, p)


NAN, INF = "__NAN__", "__INF__"


def json_edit(rel: str, fn: Callable[[dict], object]) -> Edit:
    """Load the JSON file, let ``fn`` change it in place, write it back; the strings ``__NAN__`` and
    ``__INF__`` become the tokens ``NaN`` and ``1e400``."""
    def op(p: Path) -> None:
        data = json.loads(p.read_text(encoding="utf-8"))
        fn(data)
        text = json.dumps(data)
        p.write_text(text.replace(f'"{NAN}"', "NaN").replace(f'"{INF}"', "1e400"), encoding="utf-8")
    return rel, op


def _deep(n: int, open_: str = "[", close: str = "]") -> str:
    return open_ * n + close * n


def alias_bomb(levels: int = 9, fan: int = 10) -> str:
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * fan) + "]")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------- groups

CASES: list[Case] = []


def add(group: str, name: str, argv: Iterable[str], *edits: Edit, **kw) -> None:
    CASES.append(Case(group, name, tuple(argv), tuple(edits), **kw))


# ---- the .pts reader, through calibrate ------------------------------------------------------
# sim/shot2.pts: 1 CIP, 2 "#World to TCP", 3 the pose, 5 "# LEFT CAMERA", 8 "W H", 11 the count,
# 14.. the point lines "x y z u v"

PTS = "sim/shot2.pts"
CAL = ("calibrate", "{d}/sim", "--out", "{d}/out.json")

for name, edit, says in [
    ("magic word a number", set_line(PTS, 1, "123"), "magic word"),
    ("empty file", write(PTS, ""), "empty"),
    ("only the magic word", write(PTS, "CIP\n"), ""),
    ("pose with 5 numbers", set_line(PTS, 3, "1 2 3 4 5"), "6"),
    ("pose with 7 numbers", set_line(PTS, 3, "1 2 3 4 5 6 7"), "6"),
    ("pose nan", field_of_line(PTS, 3, 0, "nan"), "NaN"),
    ("pose inf", field_of_line(PTS, 3, 4, "inf"), "finite"),
    ("pose 1e400", field_of_line(PTS, 3, 5, "1e400"), ""),
    ("pose not a number", field_of_line(PTS, 3, 2, "abc"), "abc"),
    ("pose hex float", field_of_line(PTS, 3, 2, "0x1p3"), "0x1p3"),
    ("width 0", set_line(PTS, 8, "0 960"), "1..100000"),
    ("height negative", set_line(PTS, 8, "1280 -960"), "negative"),
    ("width fractional", set_line(PTS, 8, "1280.5 960"), "1280.5"),
    ("width huge", set_line(PTS, 8, "1000000000 960"), "1..100000"),
    ("width 10^30", set_line(PTS, 8, "1" + "0" * 30 + " 960"), "1..100000"),
    ("width not a number", set_line(PTS, 8, "wide 960"), "wide"),
    ("height missing", set_line(PTS, 8, "1280"), ""),
    ("size with a third number", set_line(PTS, 8, "1280 960 3"), ""),
    ("count larger than the lines", set_line(PTS, 11, "200"), ""),
    ("count smaller than the lines", set_line(PTS, 11, "10"), ""),
    ("count negative", set_line(PTS, 11, "-3"), ""),
    ("count not a number", set_line(PTS, 11, "many"), "many"),
    ("count 10^30", set_line(PTS, 11, "1" + "0" * 30), ""),
    ("count 10^9", set_line(PTS, 11, "1000000000"), ""),
    ("count fractional", set_line(PTS, 11, "69.5"), "69.5"),
    ("point line with 4 fields", set_line(PTS, 20, "1 2 3 4"), "5"),
    ("point line with 6 fields", set_line(PTS, 20, "1 2 3 4 5 6"), "5"),
    ("point x nan", field_of_line(PTS, 20, 0, "nan"), "NaN"),
    ("point y inf", field_of_line(PTS, 21, 1, "inf"), "finite"),
    ("point z 1e400", field_of_line(PTS, 22, 2, "1e400"), ""),
    ("pixel u nan", field_of_line(PTS, 23, 3, "nan"), "NaN"),
    ("pixel v -inf", field_of_line(PTS, 24, 4, "-inf"), "finite"),
    ("pixel with a decimal comma", field_of_line(PTS, 25, 3, "1,5"), "1,5"),
    ("pixel as text", field_of_line(PTS, 26, 4, "left"), "left"),
    ("point id negative", replace(PTS, "# id 0\n", "# id -1\n"), "negative"),
    ("point id 10^30", replace(PTS, "# id 0\n", "# id 1" + "0" * 30 + "\n"), "outside 0.."),
    ("a repeated point id", replace(PTS, r"# id 1\b", "# id 0", regex=True), "0"),
    ("point id on some lines only", replace(PTS, "  # id 0\n", "\n"), ""),
    ("point id as text", replace(PTS, r"# id 3\b", "# id seven", regex=True), "seven"),
    ("control character 0x02 in a line", set_line(PTS, 20, "\x02"), "5 fields"),
    ("NUL bytes", transform(PTS, lambda b: b[:200] + b"\x00" * 16 + b[200:]), "NUL"),
    ("UTF-16", transform(PTS, lambda b: b.decode("utf-8").encode("utf-16")), "UTF-16"),
    ("random bytes", write(PTS, bytes(range(256)) * 40), "not UTF-8 text"),
    ("cut in the middle of a line", transform(PTS, lambda b: b[: len(b) // 2]), ""),
    ("cut after the header", transform(PTS, lambda b: b"\n".join(b.split(b"\n")[:12])), ""),
    ("a 200 000-character line", set_line(PTS, 20, "1 " * 100_000), ""),
    ("a second camera block in one station", transform(PTS, lambda b: b + b"\n" + b[b.index(b"#\n# LEFT"):]),
     "camera"),
    ("another image size for the same camera", set_line(PTS, 8, "640 480"), "1280x960"),
    ("the same point twice", transform(PTS, lambda b: b), ""),
]:
    if name == "the same point twice":
        continue
    add("pts", name, CAL, edit, says=tuple(s for s in [says] if s))

add("pts", "a folder without .pts files", ("calibrate", "{d}/empty", "--out", "{d}/out.json"), mkdir("empty"),
    says=("no .pts",), names="empty")
add("pts", "a folder that does not exist", ("calibrate", "{d}/nowhere", "--out", "{d}/out.json"), names="nowhere")
add("pts", "a folder named .pts", CAL, mkdir("sim/shot9.pts"), names="shot9.pts")
add("pts", "a .pts symlink loop", CAL, symlink("sim/shot9.pts", "shot9.pts"), names="shot9.pts")
add("pts", "a dangling .pts symlink", CAL, symlink("sim/shot9.pts", "gone.pts"), names="shot9.pts")
add("pts", "two files for one station number", CAL, transform("sim/shot1.pts", lambda b: b),
    write("sim/shot01.pts", ""), names="shot01.pts")
add("pts", "every station the same file", CAL,
    *[(f"sim/shot{i}.pts", lambda p: p.write_bytes((p.parent / "shot0.pts").read_bytes())) for i in range(1, 5)],
    names="shot1", says=("holds exactly the points of station shot0",))

# accepted: a label in Latin-1 (a stray byte in a comment is shown as U+FFFD), a station too small to solve
add("pts", "a Latin-1 label is read", CAL, transform(PTS, lambda b: b.replace(b"LEFT", b"GR\xd6\xdfE")), code=0,
    writes=("out.json",))
add("pts", "a station of 3 points is not solved and said", CAL,
    transform(PTS, lambda b: b"\n".join(b.split(b"\n")[:10] + [b"3"] + b.split(b"\n")[11:16])), code=0,
    writes=("out.json",), warns=("shot2 (not solved)",))
add("pts", "a station whose points lie on one line is not solved and said", CAL,
    replace(PTS, r"(?m)^(\s*[-0-9.]+\s+)[-0-9.]+(\s+[-0-9.]+\s+[-0-9.e]+\s+[-0-9.e]+)", r"\g<1>0.0\2", regex=True,
            count=0), code=0, writes=("out.json",), warns=("shot2 (not solved)",))

# accepted with a warning: absurd pixels and a station outside the image are dropped and said
add("pts", "one absurd pixel (u = 6e9) is dropped and said", CAL, field_of_line(PTS, 30, 3, "6e9"), code=0,
    writes=("out.json",), warns=("shot2", "outside the 1280x960 image"))
add("pts", "a station outside the image is dropped and said", CAL,
    replace(PTS, r"(?m)^(\s*[-0-9.]+\s+[-0-9.]+\s+[-0-9.]+\s+)([0-9])", r"\g<1>5000\2", regex=True, count=0),
    code=0, writes=("out.json",), warns=("shot2", "outside the 1280x960 image"))

# the example: a zero image size in the *first* file (a division by zero before)
add("pts", "image size 0x0 in the first file", CAL, set_line("sim/shot0.pts", 8, "0 0"), says=("1..100000",))

# ---- rigcal result JSON, through every command that reads one --------------------------------

JSON_COMMANDS = [
    ("export", "{d}/cal.json", "--format", "opencv", "--out", "{d}/x.yml"),
    ("uncertainty", "{d}/cal.json", "--distance", "1000"),
    ("diff", "{d}/cal.json", "{d}/o.yml"),
    ("report", "{d}/cal.json", "--out", "{d}/x.html"),
    ("handeye", "{d}/cal.json", "--poses", "{d}/poses.csv", "--out", "{d}/he.json"),
]


def _cam(d: dict) -> dict:
    return d["cameras"][0]


def _set(path: str, value: object) -> Callable[[dict], None]:
    def fn(d: dict) -> None:
        keys = path.split(".")
        node = d
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        last = keys[-1]
        if isinstance(node, list):
            node[int(last)] = value
        elif value is _DELETE:
            del node[last]
        else:
            node[last] = value
    return fn


_DELETE = object()

JSON_CASES: list[tuple[str, Callable[[dict], object] | str | bytes, str]] = [
    ("not JSON", "{cameras: [", "JSON"),
    ("empty file", "", ""),
    ("a list at the top", "[1, 2]", "list"),
    ("format of another tool", _set("format", "kalibr"), "format"),
    ("a version from the future", _set("version", 99), "version"),
    ("version as text", _set("version", "1"), "version"),
    ("version 1e400", _set("version", INF), "version"),
    ("cameras missing", _set("cameras", _DELETE), "cameras"),
    ("cameras empty", _set("cameras", []), "cameras"),
    ("cameras a mapping", _set("cameras", {"a": 1}), "cameras"),
    ("camera a number", _set("cameras.0", 5), "camera"),
    ("fx missing", _set("cameras.0.fx", _DELETE), "fx"),
    ("fx zero", _set("cameras.0.fx", 0.0), "fx"),
    ("fx negative", _set("cameras.0.fx", -1400.0), "fx"),
    ("fx NaN", _set("cameras.0.fx", NAN), "fx"),
    ("fx 1e400", _set("cameras.0.fx", INF), "fx"),
    ("fx true", _set("cameras.0.fx", True), "fx"),
    ("fx the string nan", _set("cameras.0.fx", "nan"), "fx"),
    ("fx a list", _set("cameras.0.fx", [1400.0]), "fx"),
    ("fy negative", _set("cameras.0.fy", -3.0), "fy"),
    ("cx NaN", _set("cameras.0.cx", NAN), "cx"),
    ("cy 1e400", _set("cameras.0.cy", INF), "cy"),
    ("skew NaN", _set("cameras.0.skew", NAN), "skew"),
    ("width zero", _set("cameras.0.width", 0), "width"),
    ("width negative", _set("cameras.0.width", -640), "width"),
    ("width fractional", _set("cameras.0.width", 640.5), "width"),
    ("width a string", _set("cameras.0.width", "640"), "width"),
    ("height 10^9", _set("cameras.0.height", 10 ** 9), "height"),
    ("height a 400-digit integer", _set("cameras.0.height", 10 ** 400), "height"),
    ("model unknown", _set("cameras.0.model", "fisheye-ultra"), "model"),
    ("unknown distortion term", _set("cameras.0.terms", ["radial3", "warp9"]), "warp9"),
    ("distortion NaN", _set("cameras.0.distortion.k1", NAN), "k1"),
    ("distortion 1e400", _set("cameras.0.distortion.k2", INF), "k2"),
    ("distortion a string", _set("cameras.0.distortion.k1", "big"), "k1"),
    ("distortion for a term not in terms", _set("cameras.0.distortion.p1", 0.01), "p1"),
    ("std negative", _set("cameras.0.std.fx", -1.0), "std"),
    ("camera_names longer", lambda d: d["camera_names"].append("extra"), "camera_names"),
    ("camera_names shorter", lambda d: d["camera_names"].clear(), "camera_names"),
    ("camera_names missing", _set("camera_names", _DELETE), "camera_names"),
    ("rig missing", _set("rig", _DELETE), "rig"),
    ("rig transform 3x3", lambda d: d["rig"][0].__setitem__("T_cam_cam0", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]),
     "T_cam_cam0"),
    ("rig transform not rigid", lambda d: d["rig"][0]["T_cam_cam0"][0].__setitem__(0, 2.0), "T_cam_cam0"),
    ("rig transform NaN", lambda d: d["rig"][0]["T_cam_cam0"][1].__setitem__(3, NAN), "T_cam_cam0"),
    ("station transform not rigid", lambda d: d["stations"][0]["T_cam0_object"][0].__setitem__(0, 3.0),
     "T_cam0_object"),
    ("station transform with a NaN", lambda d: d["stations"][1]["T_cam0_object"][2].__setitem__(3, NAN),
     "T_cam0_object"),
    ("station transform bottom row wrong", lambda d: d["stations"][1]["T_cam0_object"][3].__setitem__(0, 1.0),
     "T_cam0_object"),
    ("stations a string", _set("stations", "all"), "stations"),
    ("covariance not square", lambda d: d["covariance"]["matrix"].pop(), "covariance"),
    ("covariance negative variance", lambda d: d["covariance"]["matrix"][0].__setitem__(0, -1.0), "variance"),
    ("covariance not symmetric", lambda d: d["covariance"]["matrix"][0].__setitem__(1, 1e6), "covariance"),
    ("covariance not positive semi-definite",
     lambda d: (d["covariance"]["matrix"][0].__setitem__(1, 1e3), d["covariance"]["matrix"][1].__setitem__(0, 1e3)),
     "covariance"),
    ("covariance NaN", lambda d: d["covariance"]["matrix"][2].__setitem__(2, NAN), "covariance"),
    ("covariance names shorter", lambda d: d["covariance"]["names"].pop(), "covariance"),
    ("sigma2 negative", _set("covariance.sigma2", -1.0), "sigma2"),
    ("observation camera index out of range", lambda d: d["observations"]["camera"].__setitem__(3, 7), "camera"),
    ("observation station index negative", lambda d: d["observations"]["station"].__setitem__(0, -2), "station"),
    ("observation arrays of different lengths", lambda d: d["observations"]["camera"].pop(), "observations"),
    ("observation pixel NaN", lambda d: d["observations"]["image_u"].__setitem__(4, NAN), "image_u"),
    ("observation pixel a string", lambda d: d["observations"]["image_v"].__setitem__(4, "x"), "image_v"),
    ("observation id fractional", lambda d: d["observations"]["point_id"].__setitem__(4, 2.5), "point_id"),
    ("observation column missing", lambda d: d["observations"].pop("object_z"), "object_z"),
    ("observations a number", _set("observations", 3), "observations"),
    ("handeye a string", _set("handeye", "xyz"), "hand-eye"),
    ("handeye with a broken transform", _set("handeye", {"T_tcp_cam": [[1, 2], [3, 4]]}), "hand-eye"),
    ("100 000-deep nesting", '{"cameras": ' + _deep(100_000) + "}", "nested"),
    ("UTF-16", "__UTF16__", "UTF-16"),
    ("trailing garbage", "__TRAIL__", "JSON"),
]

for k, (name, how, says) in enumerate(JSON_CASES):
    argv = JSON_COMMANDS[k % len(JSON_COMMANDS)]
    if how == "__UTF16__":
        edit = transform("cal.json", lambda b: b.decode("utf-8").encode("utf-16"))
    elif how == "__TRAIL__":
        edit = transform("cal.json", lambda b: b + b"\n}}]]garbage")
    elif isinstance(how, str):
        edit = write("cal.json", how)
    else:
        edit = json_edit("cal.json", how)
    add("result json", f"{name} ({argv[0]})", argv, edit, says=tuple(s for s in [says] if s))


# ---- camera model files of the other tools, through export / diff / report --------------------

MODEL_COMMANDS = [
    lambda f: ("export", f"{{d}}/{f}", "--format", "opencv-json", "--out", "{d}/x.json"),
    lambda f: ("diff", "{d}/cal.json", f"{{d}}/{f}"),
    lambda f: ("report", f"{{d}}/{f}", "--out", "{d}/x.html"),
]

OPENCV_YML = [
    ("camera matrix 2x2", replace("o.yml", "rows: 3\n   cols: 3", "rows: 2\n   cols: 2"), "camera_matrix"),
    ("rows and data disagree", replace("o.yml", "rows: 3", "rows: 4"), "camera_matrix"),
    ("fx negative", replace("o.yml", "data: [ ", "data: [ -", 1), "fx"),
    ("fx zero", replace("o.yml", r"data: \[ [0-9.e+-]+,", "data: [ 0.0,", regex=True), "fx"),
    ("fx .nan", replace("o.yml", r"data: \[ [0-9.e+-]+,", "data: [ .nan,", regex=True), "camera_matrix"),
    ("fx .inf", replace("o.yml", r"data: \[ [0-9.e+-]+,", "data: [ .inf,", regex=True), "camera_matrix"),
    ("fx a string", replace("o.yml", r"data: \[ [0-9.e+-]+,", "data: [ big,", regex=True), "camera_matrix"),
    ("a 400-digit integer", replace("o.yml", r"data: \[ [0-9.e+-]+,", "data: [ " + "9" * 400 + ",", regex=True),
     "too large"),
    ("distortion NaN", replace("o.yml", "data: [ -", "data: [ .nan, -", 1) if False else
     replace("o.yml", r"(distortion_coefficients[^\]]*data: \[ )", r"\1.nan, ", regex=True), "distortion"),
    ("distortion 7 numbers", replace("o.yml", r"cols: 5(\s+dt: d\s+data: \[)", r"cols: 7\1 0.0, 0.0,", regex=True),
     "distortion"),
    ("image width zero", replace("o.yml", "image_width: 1280", "image_width: 0"), "image_width"),
    ("image width fractional", replace("o.yml", "image_width: 1280", "image_width: 1280.5"), "image_width"),
    ("image height negative", replace("o.yml", "image_height: 960", "image_height: -960"), "image_height"),
    ("image width a string", replace("o.yml", "image_width: 1280", "image_width: wide"), "image_width"),
    ("no camera matrix", replace("o.yml", "camera_matrix:", "kamera_matrix:"), "camera_matrix"),
    ("control character", replace("o.yml", "camera_name", "\x02camera_name"), "control character"),
    ("form feed", replace("o.yml", "---\n", "---\n\x0c\n"), "control character"),
    ("100 000-deep list", replace("o.yml", "---\n", "---\nx: " + _deep(100_000) + "\n"), "nested"),
    ("tab indentation", replace("o.yml", "   rows: 3", "\trows: 3"), ""),
    ("not YAML at all", write("o.yml", "%YAML:1.0\n---\n: : : [\n"), ""),
    ("empty after the header", write("o.yml", "%YAML:1.0\n---\n"), ""),
]

OPENCV_JSON = [
    ("not JSON", write("o.json", '{"camera_matrix": '), "JSON"),
    ("fx negative", replace("o.json", '"data": [ ', '"data": [ -', 1), "fx"),
    ("fx NaN token", replace("o.json", r'"data": \[ [0-9.e+-]+,', '"data": [ NaN,', regex=True), "camera_matrix"),
    ("fx 1e400", replace("o.json", r'"data": \[ [0-9.e+-]+,', '"data": [ 1e400,', regex=True), "camera_matrix"),
    ("rows 4", replace("o.json", '"rows": 3', '"rows": 4'), "camera_matrix"),
    ("image width zero", replace("o.json", '"image_width": 1280', '"image_width": 0'), "image_width"),
    ("image width true", replace("o.json", '"image_width": 1280', '"image_width": true'), "image_width"),
    ("data a string", replace("o.json", r'"data": \[[^\]]*\]', '"data": "x"', regex=True), "camera_matrix"),
    ("100 000-deep nesting", write("o.json", '{"camera_matrix": ' + _deep(100_000) + "}"), "nested"),
    ("a list at the top", write("o.json", "[1, 2, 3]"), ""),
    ("distortion 1e400", replace("o.json", r'("distortion_coefficients"[^\]]*"data": \[ )', r"\g<1>1e400, ",
                                 regex=True), "distortion"),
    ("UTF-16", transform("o.json", lambda b: b.decode("utf-8").encode("utf-16")), "UTF-16"),
]

MRCAL = [
    ("not a Python literal", write("m.cameramodel", "{'lensmodel': 'LENSMODEL_OPENCV4', 'intrinsics': [1, 2"), ""),
    ("unknown lens model", replace("m.cameramodel", "LENSMODEL_OPENCV4", "LENSMODEL_WARP9"), "LENSMODEL_WARP9"),
    ("fx negative", replace("m.cameramodel", "'intrinsics': [ ", "'intrinsics': [ -"), "fx"),
    ("fx zero", replace("m.cameramodel", r"'intrinsics': \[ [0-9.e+-]+,", "'intrinsics': [ 0,", regex=True), "fx"),
    ("fx nan", replace("m.cameramodel", r"'intrinsics': \[ [0-9.e+-]+,", "'intrinsics': [ float('nan'),",
                       regex=True), "only literals"),
    ("fx 1e400", replace("m.cameramodel", r"'intrinsics': \[ [0-9.e+-]+,", "'intrinsics': [ 1e400,", regex=True),
     "fx"),
    ("fx a string", replace("m.cameramodel", r"'intrinsics': \[ [0-9.e+-]+,", "'intrinsics': [ 'big',", regex=True),
     "intrinsics"),
    ("too few intrinsics", replace("m.cameramodel", r"'intrinsics': \[ [0-9.e+-]+,", "'intrinsics': [", regex=True),
     "intrinsics"),
    ("imagersize zero", replace("m.cameramodel", "'imagersize': [ 1280, 960 ]", "'imagersize': [ 0, 960 ]"),
     "imagersize"),
    ("imagersize fractional", replace("m.cameramodel", "'imagersize': [ 1280, 960 ]", "'imagersize': [ 1280.5, 960 ]"),
     "imagersize"),
    ("imagersize one number", replace("m.cameramodel", "'imagersize': [ 1280, 960 ]", "'imagersize': [ 1280 ]"),
     "imagersize"),
    ("extrinsics 5 numbers", replace("m.cameramodel", "'extrinsics': [ 0.0, ", "'extrinsics': [ "), "extrinsics"),
    ("extrinsics NaN", replace("m.cameramodel", "'extrinsics': [ 0.0, ", "'extrinsics': [ 1e400, "), "extrinsics"),
    ("a function call", write("m.cameramodel", "__import__('os').system('echo pwned')"), ""),
    ("100 000-deep nesting", write("m.cameramodel", "{'intrinsics': " + _deep(100_000) + "}"), ""),
    ("a list at the top", write("m.cameramodel", "[1, 2, 3]"), ""),
    ("lensmodel missing", replace("m.cameramodel", "'lensmodel':", "'lenzmodel':"), "lensmodel"),
    ("a 400-digit integer", replace("m.cameramodel", "'imagersize': [ 1280,", "'imagersize': [ " + "9" * 400 + ","),
     "imagersize"),
]

KALIBR = [
    ("fx negative", replace("k.yaml", "intrinsics: [ ", "intrinsics: [ -"), "focal"),
    ("fx zero", replace("k.yaml", r"intrinsics: \[ [0-9.e+-]+,", "intrinsics: [ 0,", regex=True), "focal"),
    ("fx .nan", replace("k.yaml", r"intrinsics: \[ [0-9.e+-]+,", "intrinsics: [ .nan,", regex=True), "intrinsics"),
    ("fx .inf", replace("k.yaml", r"intrinsics: \[ [0-9.e+-]+,", "intrinsics: [ .inf,", regex=True), "intrinsics"),
    ("three intrinsics", replace("k.yaml", r"intrinsics: \[ [0-9.e+-]+,", "intrinsics: [", regex=True), "intrinsics"),
    ("intrinsics a string", replace("k.yaml", r"intrinsics: \[[^\]]*\]", "intrinsics: many", regex=True),
     "intrinsics"),
    ("unknown camera model", replace("k.yaml", "camera_model: pinhole", "camera_model: warp9"), "warp9"),
    ("unknown distortion model", replace("k.yaml", "distortion_model: radtan", "distortion_model: warp9"), "warp9"),
    ("distortion 3 numbers", replace("k.yaml", "distortion_coeffs: [ ", "distortion_coeffs: [ 0.0, 0.0, 0.0 ]#"),
     "radtan"),
    ("distortion NaN", replace("k.yaml", "distortion_coeffs: [ ", "distortion_coeffs: [ .nan, 0.0, 0.0, 0.0 ]#"),
     "distortion_coeffs"),
    ("resolution zero", replace("k.yaml", "resolution: [1280, 960]", "resolution: [0, 960]"), "resolution"),
    ("resolution fractional", replace("k.yaml", "resolution: [1280, 960]", "resolution: [1280.5, 960]"), "resolution"),
    ("resolution missing", replace("k.yaml", "resolution: [1280, 960]", "resolutions: [1280, 960]"), "resolution"),
    ("a top-level list", write("k.yaml", "- 1\n- 2\n"), ""),
    ("no camera", write("k.yaml", "# nothing\n{}\n"), ""),
    ("T_cn_cnm1 not rigid", replace("k.yaml", "  rostopic: /cam0/image_raw",
                                    "  rostopic: /cam0/image_raw\ncam1:\n  camera_model: pinhole\n"
                                    "  intrinsics: [500, 500, 320, 240]\n  distortion_model: radtan\n"
                                    "  distortion_coeffs: [0, 0, 0, 0]\n  resolution: [640, 480]\n"
                                    "  T_cn_cnm1:\n  - [2, 0, 0, 0]\n  - [0, 1, 0, 0]\n  - [0, 0, 1, 0]\n"
                                    "  - [0, 0, 0, 1]\n"), "T_cn_cnm1"),
    ("control character", replace("k.yaml", "cam0:", "cam0:\x07"), "control character"),
    ("100 000-deep list", replace("k.yaml", "  rostopic: /cam0/image_raw", "  rostopic: " + _deep(100_000)), "nested"),
]

ROS = [
    ("fx negative", replace("r.yaml", "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [ ",
                            "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [ -"), "fx"),
    ("fx .nan", replace("r.yaml", r"(camera_matrix:\n  rows: 3\n  cols: 3\n  data: \[ )[0-9.e+-]+", r"\1.nan",
                        regex=True), "fx"),
    ("camera matrix 8 numbers", replace("r.yaml", r"(camera_matrix:\n  rows: 3\n  cols: 3\n  data: \[ )[0-9.e+-]+, ",
                                        r"\1", regex=True), "camera_matrix"),
    ("image width zero", replace("r.yaml", "image_width: 1280", "image_width: 0"), "image_width"),
    ("image height fractional", replace("r.yaml", "image_height: 960", "image_height: 960.5"), "image_height"),
    ("image width missing", replace("r.yaml", "image_width: 1280\n", ""), "image_width"),
    ("unknown distortion model", replace("r.yaml", "plumb_bob", "warp9"), "warp9"),
    ("distortion .inf", replace("r.yaml", r"(distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: \[ )", r"\1.inf, ",
                                regex=True), "distortion"),
    ("distortion 3 numbers", replace("r.yaml", r"(distortion_coefficients:\n  rows: 1\n  cols: )5(\n  data: \[ )"
                                     r"[^\]]*\]", r"\g<1>3\g<2>0.0, 0.0, 0.0 ]", regex=True), "plumb_bob"),
    ("rectification not a rotation", replace("r.yaml", "data: [ 1.0, 0.0, 0.0, 0.0, 1.0,", "data: [ 2.0, 0.0, 0.0, 0.0, 1.0,"),
     "rectification_matrix"),
    ("projection NaN", replace("r.yaml", r"(projection_matrix:\n  rows: 3\n  cols: 4\n  data: \[ )", r"\1.nan, ",
                               regex=True), "projection_matrix"),
    ("100 000-deep list", write("r.yaml", "image_width: " + _deep(100_000) + "\n"), "nested"),
    ("a scalar document", write("r.yaml", "42\n"), ""),
    ("camera_name a mapping", replace("r.yaml", 'camera_name: "left"', "camera_name: {a: 1}"), "camera_name"),
]

PAR = [
    ("a line without =", set_line("cal.par", 6, "left.k2 0.15"), "key=value"),
    ("a key twice", transform("cal.par", lambda b: b + b"video.width=1280\n"), "twice"),
    ("A 2x2", replace("cal.par", r"left\.A=\[[^\]]*\]", "left.A=[1 0; 0 1]", regex=True), "left.A"),
    ("fx negative", replace("cal.par", "left.A=[", "left.A=[-"), "fx"),
    ("fx zero", replace("cal.par", r"left\.A=\[[0-9.e+-]+", "left.A=[0", regex=True), "fx"),
    ("fx nan", replace("cal.par", r"left\.A=\[[0-9.e+-]+", "left.A=[nan", regex=True), ""),
    ("fx inf", replace("cal.par", r"left\.A=\[[0-9.e+-]+", "left.A=[inf", regex=True), ""),
    ("fx 1e400", replace("cal.par", r"left\.A=\[[0-9.e+-]+", "left.A=[1e400", regex=True), ""),
    ("k1 not a number", replace("cal.par", r"left\.k1=[0-9.e+-]+", "left.k1=small", regex=True), "small"),
    ("k2 nan", replace("cal.par", r"left\.k2=[0-9.e+-]+", "left.k2=nan", regex=True), ""),
    ("width zero", replace("cal.par", "video.width=1280", "video.width=0"), "width"),
    ("width fractional", replace("cal.par", "video.width=1280", "video.width=1280.5"), "width"),
    ("height negative", replace("cal.par", "video.height=960", "video.height=-960"), "height"),
    ("width 10^30", replace("cal.par", "video.width=1280", "video.width=1" + "0" * 30), "width"),
    ("no left.A", replace("cal.par", "left.A=", "left.B="), "left.A"),
    ("R not a rotation", transform("cal.par", lambda b: b + b"R=[2 0 0; 0 1 0; 0 0 1]\nT=[100 0 0]\n"
                                   b"right.A=[1400 0 640; 0 1400 480; 0 0 1]\n"), "R"),
    ("R without T", transform("cal.par", lambda b: b + b"R=[1 0 0; 0 1 0; 0 0 1]\n"
                              b"right.A=[1400 0 640; 0 1400 480; 0 0 1]\n"), "T"),
    ("Tc with NaN", transform("cal.par", lambda b: b + b"Rc=[1 0 0; 0 1 0; 0 0 1]\nTc=[nan 0 0]\n"), "Tc"),
    ("control character", replace("cal.par", "video.width", "video.\x01width"), "key=value"),
    ("UTF-16", transform("cal.par", lambda b: b.decode("utf-8").encode("utf-16")), "UTF-16"),
]

BOUGUET = [
    ("fc one number", replace("cal.m", r"fc = \[[^\]]*\];", "fc = [ 1400 ];", regex=True), "fc"),
    ("fc negative", replace("cal.m", "fc = [ ", "fc = [ -"), "fc"),
    ("fc NaN", replace("cal.m", "fc = [ ", "fc = [ NaN ; 0*"), "fc"),
    ("fc Inf", replace("cal.m", r"fc = \[ [0-9.e+-]+", "fc = [ Inf", regex=True), "fc"),
    ("fc a string", replace("cal.m", r"fc = \[[^\]]*\];", "fc = 'big';", regex=True), "fc"),
    ("no fc", replace("cal.m", "fc = [", "fcx = ["), "fc"),
    ("kc NaN", replace("cal.m", "kc = [ ", "kc = [ NaN ; 0*"), "kc"),
    ("kc 3 numbers", replace("cal.m", r"kc = \[[^\]]*\];", "kc = [ 0 ; 0 ; 0 ];", regex=True), "kc"),
    ("nx zero", replace("cal.m", "nx = 1280;", "nx = 0;"), "nx"),
    ("nx fractional", replace("cal.m", "nx = 1280;", "nx = 1280.5;"), "nx"),
    ("ny negative", replace("cal.m", "ny = 960;", "ny = -960;"), "ny"),
    ("Rc_1 not a rotation", replace("cal.m", r"Rc_1 = \[ [0-9.e+-]+", "Rc_1 = [ 5", regex=True), "Rc_1"),
    ("Tc_1 two numbers", replace("cal.m", r"Tc_1 = \[ [0-9.e+-]+ ;", "Tc_1 = [", regex=True), "Tc_1"),
    ("an unterminated matrix", replace("cal.m", "fc = [ ", "fc = [ [ "), ""),
    ("fc_error negative", replace("cal.m", "fc_error = [ ", "fc_error = [ -"), "fc_error"),
    ("a 400-digit integer", replace("cal.m", "nx = 1280;", "nx = " + "9" * 400 + ";"), "nx"),
]

for group, table, file in [("opencv yaml", OPENCV_YML, "o.yml"), ("opencv json", OPENCV_JSON, "o.json"),
                           ("mrcal", MRCAL, "m.cameramodel"), ("kalibr", KALIBR, "k.yaml"),
                           ("ros", ROS, "r.yaml"), ("par", PAR, "cal.par"), ("bouguet", BOUGUET, "cal.m")]:
    for k, (name, edit, says) in enumerate(table):
        argv = MODEL_COMMANDS[k % len(MODEL_COMMANDS)](file)
        add(group, f"{name} ({argv[0]})", argv, edit, says=tuple(s for s in [says] if s))


# accepted, fast: anchors and aliases are YAML; an alias bomb beside the camera costs no time (each alias
# is expanded once) and the camera is read
for file, edit in [("o.yml", replace("o.yml", "---\n", "---\n" + alias_bomb())),
                   ("k.yaml", replace("k.yaml", "cam0:\n", "".join(ln + "\n" for ln in alias_bomb().splitlines())
                                      + "cam0:\n")),
                   ("r.yaml", replace("r.yaml", "image_width", alias_bomb() + "image_width"))]:
    add("yaml", f"an unused alias bomb in {file} is read fast", ("export", f"{{d}}/{file}", "--format", "opencv-json",
                                                                "--out", "{d}/x.json"), edit, code=0,
        writes=("x.json",))


# accepted: an HH .par file is a model source for every command that takes one (docs/formats.md)
for argv, writes in [(("export", "{d}/cal.par", "--format", "opencv", "--out", "{d}/x.yml"), ("x.yml",)),
                     (("diff", "{d}/cal.json", "{d}/cal.par"), ()),
                     (("report", "{d}/cal.par", "--out", "{d}/x.html"), ("x.html",))]:
    add("par", f"a .par file is read by {argv[0]}", argv, code=0, writes=writes)

# user text that looks like rich markup is printed as it is
add("outputs", "a file name with brackets that is no model", ("export", "{d}/[fx, s, cx].yml", "--format", "ros",
                                                              "--out", "{d}/x.yaml"),
    write("[fx, s, cx].yml", "%YAML:1.0\n---\ncamera_matrix: [fx, s, cx\n"), says=("[fx, s, cx].yml",))
add("outputs", "a missing file named like markup", ("export", "{d}/[foo]nothere.yml", "--format", "ros", "--out",
                                                    "{d}/x.yaml"), names="[foo]nothere.yml")


# ---- robot pose files, through handeye ---------------------------------------------------------

HE = ("handeye", "{d}/cal.json", "--poses", "{d}/poses.csv", "--out", "{d}/he.json")
HEY = ("handeye", "{d}/cal.json", "--poses", "{d}/poses_yaml", "--out", "{d}/he.json")
POSES = "poses.csv"
for name, edit, says in [
    ("empty file", write(POSES, ""), ""),
    ("header only", write(POSES, "station, x, y, z, qw, qx, qy, qz\n"), ""),
    ("unknown column", replace(POSES, "station, x, y, z, qw, qx, qy, qz", "station, x, y, z, qw, qx, qy, qz, extra"),
     "extra"),
    ("a column missing", replace(POSES, "station, x, y, z, qw, qx, qy, qz", "station, x, y, z, qw, qx, qy"), ""),
    ("a line with one field too few", replace(POSES, r"(?m)^(shot2(, [^,\n]+){6}), [^,\n]+$", r"\1", regex=True), ""),
    ("x nan", replace(POSES, r"(?m)^shot2, [^,]+,", "shot2, nan,", regex=True), "NaN"),
    ("x inf", replace(POSES, r"(?m)^shot2, [^,]+,", "shot2, inf,", regex=True), "finite"),
    ("x 1e400", replace(POSES, r"(?m)^shot2, [^,]+,", "shot2, 1e400,", regex=True), ""),
    ("x text", replace(POSES, r"(?m)^shot2, [^,]+,", "shot2, far,", regex=True), "far"),
    ("quaternion zero", replace(POSES, r"(?m)^(shot2(, [^,\n]+){3})(, [^,\n]+){4}$", r"\1, 0, 0, 0, 0", regex=True),
     "quaternion"),
    ("quaternion norm 2", replace(POSES, r"(?m)^(shot2(, [^,\n]+){3})(, [^,\n]+){4}$", r"\1, 2, 0, 0, 0", regex=True),
     "quaternion"),
    ("a station twice", replace(POSES, "shot3,", "shot2,"), "shot2"),
    ("an empty station name", replace(POSES, "shot3,", ","), ""),
    ("only one pose", transform(POSES, lambda b: b"\n".join(b.split(b"\n")[:3]) + b"\n"), ""),
    ("Euler layout with a nan angle", write(POSES, "station, rx, ry, rz, tx, ty, tz\n" + "".join(
        f"shot{i}, {'nan' if i == 2 else 10}, 20, 30, 1, 2, 3\n" for i in range(5))), "NaN"),
    ("NUL bytes", transform(POSES, lambda b: b[:60] + b"\x00\x00" + b[60:]), "NUL"),
    ("UTF-16", transform(POSES, lambda b: b.decode("utf-8").encode("utf-16")), "UTF-16"),
    ("a 400-digit number", replace(POSES, r"(?m)^shot2, [^,]+,", "shot2, " + "9" * 400 + ",", regex=True), ""),
    ("tab separated", transform(POSES, lambda b: b.replace(b", ", b"\t")), ""),
]:
    add("poses", name, HE, edit, says=tuple(s for s in [says] if s))

add("poses", "a pose of a station the calibration lacks is said", HE, replace(POSES, "shot4,", "shot9,"), code=0,
    writes=("he.json",), warns=("match no station",))
add("options", "calibrate --distortion '' is the pinhole (documented)", ("calibrate", "{d}/sim", "--distortion", ""),
    code=0)

for name, edit, says in [
    ("a key missing", replace("poses_yaml/2.yaml", "qw:", "qv:"), "qw"),
    ("a value nan", replace("poses_yaml/2.yaml", r"(?m)^x: .*$", "x: .nan", regex=True), ""),
    ("a value text", replace("poses_yaml/2.yaml", r"(?m)^x: .*$", "x: far", regex=True), "far"),
    ("nested mapping", replace("poses_yaml/2.yaml", r"(?m)^x: .*$", "x:\n  a: 1", regex=True), ""),
    ("empty file", write("poses_yaml/2.yaml", ""), ""),
    ("quaternion zero", replace("poses_yaml/2.yaml", r"(?m)^qw: .*$", "qw: 0", regex=True), "quaternion"),
    ("a folder without pose files", delete("poses_yaml"), ""),
]:
    add("poses yaml", name, HEY, edit, says=tuple(s for s in [says] if s),
        names=None if name != "a folder without pose files" else "poses_yaml")
add("poses yaml", "a folder without pose files (empty folder)", HEY,
    *[delete(f"poses_yaml/{i}.yaml") for i in range(5)], names="poses_yaml")


# ---- images and pattern specs, through detect and calibrate --pattern -------------------------

DET = ("detect", "{d}/images", "--pattern", "chessboard:9x6:30", "--out", "{d}/det2")
IMG = "images/left02.jpg"
# accepted: the other images are detected; the bad one is one warning line naming it
for name, edit, bad in [
    ("an empty image file", write(IMG, b""), "left02.jpg"),
    ("a text file named .jpg", write(IMG, "not an image\n"), "left02.jpg"),
    ("a truncated JPEG", transform(IMG, lambda b: b[: len(b) // 3]), "left02.jpg"),
    ("a PNG header and nothing else", write("images/left04.png", b"\x89PNG\r\n\x1a\n"), "left04.png"),
    ("a PNG declaring 100000x100000 pixels",
     write("images/left09.png", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x01\x86\xa0\x00\x01\x86\xa0\x08\x00\x00\x00\x00"
           b"\x00\x00\x00\x00\x00\x00\x00\x00IEND\xaeB`\x82"), "left09.png"),
    ("a BMP with a broken header", write("images/left05.bmp", b"BM" + b"\xff" * 60), "left05.bmp"),
]:
    add("images", name, DET, edit, code=0, writes=("det2", "det2/*"), warns=(bad,))
add("images", "an image folder that is empty", DET, delete("images"), mkdir("images"), names="images")
add("images", "every image unreadable", DET, *[write(f"images/left0{i}.jpg", b"\xff\xd8junk") for i in (1, 2, 3)],
    names="", says=("nothing written",))

for spec, says in [("chessboard:0x6:30", "chessboard"), ("chessboard:9x6:-30", "30"), ("chessboard:9x6:nan", "nan"),
                   ("chessboard:9x6:inf", "inf"), ("chessboard:9x6", ""), ("chessboard:9x6:30:7", ""),
                   ("chessboard:axb:30", "axb"), ("chessboard:100000x100000:30", "at most 1000"), ("warp:9x6:30", "warp"),
                   ("circles:4x11:20:bogus", ""), ("charuco:5x7:36:18:DICT_NOPE", "DICT_NOPE"),
                   ("charuco:5x7:18:36:DICT_6X6_250", ""), ("", ""), ("[/b]:9x6:30", "[/b]")]:
    add("pattern", f"detect {spec!r}", ("detect", "{d}/images", "--pattern", spec, "--out", "{d}/det2"),
        says=tuple(s for s in [says] if s), names="")
    if spec in ("chessboard:0x6:30", "chessboard:9x6:nan", "warp:9x6:30"):
        add("pattern", f"calibrate --pattern {spec!r}", ("calibrate", "{d}/images", "--pattern", spec, "--out",
                                                         "{d}/out.json"), says=tuple(s for s in [says] if s), names="")

add("images", "the wrong pattern size: no board found", ("calibrate", "{d}/images", "--pattern", "chessboard:7x5:30",
                                                         "--out", "{d}/out.json"), names="")
add("images", "refine without images", ("refine", "{d}/sim", "--pattern", "chessboard:9x6:30", "--out", "{d}/ref"),
    names="")
add("images", "refine --window 0", ("refine", "{d}/det", "--images", "{d}/images", "--pattern", "chessboard:9x6:30",
                                    "--window", "0", "--out", "{d}/ref"), names="", says=("window",))
add("images", "refine --window -3", ("refine", "{d}/det", "--images", "{d}/images", "--pattern", "chessboard:9x6:30",
                                     "--window", "-3", "--out", "{d}/ref"), names="", says=("window",))
add("images", "refine --kind bogus", ("refine", "{d}/det", "--images", "{d}/images", "--kind", "bogus", "--out",
                                      "{d}/ref"), names="", says=("bogus",))


# ---- option values, every command ------------------------------------------------------------

OPTIONS: list[tuple[tuple[str, ...], str]] = [
    (("calibrate", "{d}/sim", "--distortion", "radial9"), "radial9"),
    (("calibrate", "{d}/sim", "--fix", "focal"), "cannot fix focal: camera left has the parameters fx, fy"),
    (("calibrate", "{d}/sim", "--fix", "[/b]"), "[/b]"),
    (("calibrate", "{d}/sim", "--max-iterations", "-1"), "max_iterations"),
    (("calibrate", "{d}/sim", "--max-iterations", "0"), "max_iterations"),
    (("calibrate", "{d}/sim", "--max-iterations", "many"), "--max-iterations"),
    (("calibrate", "{d}/sim", "--no-such-option"), "--no-such-option"),
    (("calibrate",), "paths"),
    (("nosuch", "{d}/sim"), "nosuch"),
    (("calibrate", "{d}/sim", "--reject-k", "nan"), "reject_k"),
    (("calibrate", "{d}/sim", "--reject-k", "inf"), "reject_k"),
    (("calibrate", "{d}/sim", "--reject-k", "-2"), "reject_k"),
    (("calibrate", "{d}/sim", "--reject-k", "0.5"), "reject_k"),
    (("calibrate", "{d}/sim", "--workers", "0", "--pattern", "chessboard:9x6:30"), "workers"),
    (("calibrate", "{d}/sim", "--handeye", "--method", "bogus"), "bogus"),
    (("calibrate", "{d}/sim", "--handeye", "--solver", "bogus"), "bogus"),
    (("calibrate", "{d}/sim", "--handeye", "--pose-units", "furlong"), "furlong"),
    (("calibrate", "{d}/sim", "--handeye", "--length-unit", "km"), "km"),
    (("calibrate", "{d}/sim", "--handeye", "--angle-units", "grad", "--poses", "{d}/poses.csv"), "grad"),
    (("calibrate", "{d}/sim", "--camera", "left=*.jpg"), "--pattern"),
    (("calibrate", "{d}/sim", "--pattern", "chessboard:9x6:30", "--camera", "broken"), "broken"),
    (("handeye", "{d}/cal.json", "--method", "bogus", "--poses", "{d}/poses.csv"), "bogus"),
    (("handeye", "{d}/cal.json", "--poses", "{d}/nowhere.csv"), "nowhere.csv"),
    (("handeye", "{d}/cal.json", "--poses", "{d}/poses.csv", "--pose-units", "ft"), "ft"),
    (("simulate", "{d}/s2", "--stations", "0"), "stations"),
    (("simulate", "{d}/s2", "--stations", "-4"), "stations"),
    (("simulate", "{d}/s2", "--cameras", "0"), "cameras"),
    (("simulate", "{d}/s2", "--grid", "1x1"), "grid"),
    (("simulate", "{d}/s2", "--grid", "axb"), "axb"),
    (("simulate", "{d}/s2", "--grid", "0x7"), "grid"),
    (("simulate", "{d}/s2", "--pitch", "inf"), "pitch"),
    (("simulate", "{d}/s2", "--pitch", "-20"), "pitch"),
    (("simulate", "{d}/s2", "--sigma", "nan"), "sigma"),
    (("simulate", "{d}/s2", "--sigma", "-1"), "sigma"),
    (("simulate", "{d}/s2", "--skew", "nan"), "skew"),
    (("simulate", "{d}/s2", "--outliers", "2"), "outliers"),
    (("simulate", "{d}/s2", "--outliers", "nan"), "outliers"),
    (("simulate", "{d}/s2", "--image-size", "0x0"), "image"),
    (("simulate", "{d}/s2", "--image-size", "1280"), "image"),
    (("simulate", "{d}/s2", "--tcp-sigma-mm", "nan", "--robot"), "tcp"),
    (("simulate", "{d}/s2", "--tcp-sigma-deg", "-1", "--robot"), "tcp"),
    (("simulate", "{d}/s2", "--distortion", "radial9"), "radial9"),
    (("simulate", "{d}/s2", "--project", "a/b"), "a/b"),
    (("export", "{d}/cal.json", "--format", "nope", "--out", "{d}/x.yml"), "nope"),
    (("export", "{d}/cal.json", "--format", "opencv", "--out", "{d}/x.yml", "--camera", "7"), "7"),
    (("export", "{d}/cal.json", "--format", "opencv", "--out", "{d}/x.yml", "--camera", "nosuch"), "nosuch"),
    (("export", "{d}/cal.json", "--format", "kalibr", "--out", "{d}/x.yaml", "--translation-scale", "nan"), "scale"),
    (("export", "{d}/cal.json", "--format", "kalibr", "--out", "{d}/x.yaml", "--translation-scale", "0"), "scale"),
    (("export", "{d}/o.yml", "--format", "ros", "--out", "{d}/x.yaml", "--image-size", "0x0"), "image"),
    (("uncertainty", "{d}/cal.json", "--distance", "nan"), "distance"),
    (("uncertainty", "{d}/cal.json", "--distance", "-5"), "distance"),
    (("uncertainty", "{d}/cal.json", "--distance", "0"), "distance"),
    (("uncertainty", "{d}/cal.json", "--distance", "1000", "--grid", "0x5"), "grid"),
    (("uncertainty", "{d}/cal.json", "--distance", "1000", "--grid", "abc"), "abc"),
    (("uncertainty", "{d}/cal.json", "--distance", "1000", "--camera", "3"), "3"),
    (("uncertainty", "{d}/cal.json", "--distance", "1000", "--frame", "moon"), "moon"),
    (("diff", "{d}/cal.json", "{d}/o.yml", "--distance", "nan"), "distance"),
    (("diff", "{d}/cal.json", "{d}/o.yml", "--distance", "-1"), "distance"),
    (("diff", "{d}/cal.json", "{d}/o.yml", "--grid", "1x0"), "grid"),
    (("diff", "{d}/cal.json", "{d}/o.yml", "--camera-b", "nosuch"), "nosuch"),
    (("crossvalidate", "{d}/sim", "--reject-k", "nan"), "reject_k"),
    (("crossvalidate", "{d}/sim", "--distance", "-3"), "distance"),
    (("crossvalidate", "{d}/sim", "--grid", "0x0"), "grid"),
    (("report", "{d}/cal.json", "--out", "{d}/x.html", "--distance", "nan"), "distance"),
    (("report", "{d}/cal.json", "--out", "{d}/x.html", "--distance", "-10"), "distance"),
    (("detect", "{d}/images", "--pattern", "chessboard:9x6:30", "--out", "{d}/det", "--workers", "-1"), "workers"),
    (("detect", "{d}/images", "--pattern", "chessboard:9x6:30", "--out", "{d}/det", "--project", "../up"), "project"),
    (("detect", "{d}/images", "--pattern", "chessboard:9x6:30", "--out", "{d}/det", "--camera", "=*.jpg"), "camera"),
    (("detect", "{d}/images", "--pattern", "chessboard:9x6:30", "--out", "{d}/det", "--camera", "left=nomatch*.jpg"),
     "nomatch"),
]
for argv, says in OPTIONS:
    flag = next((a for a in argv if a.startswith("--") and a not in ("--out", "--poses", "--pattern", "--handeye")),
                argv[0])
    add("options", " ".join(a.replace("{d}/", "") for a in argv), argv, says=tuple(s for s in [says] if s), names="")


# ---- output paths: clashes, inputs, folders, links -------------------------------------------

OUTPUTS = [
    ("calibrate --out on an input .pts", ("calibrate", "{d}/sim", "--out", "{d}/sim/shot0.pts", "--overwrite"),
     (), "input"),
    ("calibrate --par on an input .pts", ("calibrate", "{d}/sim", "--out", "{d}/o1.json", "--par", "{d}/sim/shot1.pts",
                                          "--overwrite"), (), "input"),
    ("calibrate --out and --par one file", ("calibrate", "{d}/sim", "--out", "{d}/o1.json", "--par", "{d}/o1.json",
                                            "--overwrite"), (), "same file"),
    ("calibrate --out and --matlab one file", ("calibrate", "{d}/sim", "--out", "{d}/o1.json", "--matlab",
                                               "{d}/o1.json"), (), "same file"),
    ("calibrate --report on --out", ("calibrate", "{d}/sim", "--out", "{d}/o1.json", "--report", "{d}/o1.json"), (),
     "same file"),
    ("calibrate --out exists", ("calibrate", "{d}/sim", "--out", "{d}/cal.json"), (), "--overwrite"),
    ("calibrate --par exists, --out new", ("calibrate", "{d}/sim", "--out", "{d}/new.json", "--par", "{d}/cal.par"),
     (), "--overwrite"),
    ("calibrate --out is a folder", ("calibrate", "{d}/sim", "--out", "{d}/images"), (), ""),
    ("calibrate --out in a missing folder", ("calibrate", "{d}/sim", "--out", "{d}/no/such/o.json"), (), ""),
    ("calibrate --out under a file", ("calibrate", "{d}/sim", "--out", "{d}/cal.par/o.json"), (), ""),
    ("calibrate --out a symlink loop", ("calibrate", "{d}/sim", "--out", "{d}/loop"), (symlink("loop", "loop2"),
                                                                                      symlink("loop2", "loop")), "loop"),
    ("calibrate --out a link to an input", ("calibrate", "{d}/sim", "--out", "{d}/link.pts", "--overwrite"),
     (symlink("link.pts", "sim/shot3.pts"),), "input"),
    ("calibrate --detections on the input .pts folder", ("calibrate", "{d}/images", "--pattern", "chessboard:9x6:30",
                                                         "--detections", "{d}/images/left01.jpg", "--out",
                                                         "{d}/o1.json"), (), ""),
    ("handeye --out on its input", ("handeye", "{d}/cal.json", "--poses", "{d}/poses.csv", "--out", "{d}/cal.json",
                                    "--overwrite"), (), "input"),
    ("handeye --out on the poses", ("handeye", "{d}/cal.json", "--poses", "{d}/poses.csv", "--out", "{d}/poses.csv",
                                    "--overwrite"), (), "input"),
    ("handeye --out and --par one file", ("handeye", "{d}/cal.json", "--poses", "{d}/poses.csv", "--out", "{d}/h.json",
                                          "--par", "{d}/h.json"), (), "same file"),
    ("export --out on its input", ("export", "{d}/cal.json", "--format", "mrcal", "--out", "{d}/cal.json",
                                   "--overwrite"), (), "input"),
    ("export --out exists", ("export", "{d}/cal.json", "--format", "opencv", "--out", "{d}/o.yml"), (), "--overwrite"),
    ("export --out a folder", ("export", "{d}/cal.json", "--format", "opencv", "--out", "{d}/images"), (), ""),
    ("export --out a symlink loop", ("export", "{d}/cal.json", "--format", "opencv", "--out", "{d}/loop"),
     (symlink("loop", "loop2"), symlink("loop2", "loop")), "loop"),
    ("export --extrinsics missing", ("export", "{d}/o.yml", "--format", "kalibr", "--out", "{d}/x.yaml",
                                     "--extrinsics", "{d}/nowhere.yml"), (), "nowhere.yml"),
    ("report --out on its input", ("report", "{d}/cal.json", "--out", "{d}/cal.json", "--overwrite"), (), "input"),
    ("report --out exists", ("report", "{d}/cal.json", "--out", "{d}/cal.par"), (), "--overwrite"),
    ("diff --plot on an input", ("diff", "{d}/cal.json", "{d}/o.yml", "--plot", "{d}/o.yml", "--overwrite"), (),
     "input"),
    ("diff --plot exists", ("diff", "{d}/cal.json", "{d}/o.yml", "--plot", "{d}/cal.par"), (), "--overwrite"),
    ("detect --out is a file", ("detect", "{d}/images", "--pattern", "chessboard:9x6:30", "--out", "{d}/cal.json"), (),
     ""),
    ("detect --out holds .pts already", ("detect", "{d}/images", "--pattern", "chessboard:9x6:30", "--out", "{d}/sim"),
     (transform("sim/shot1.pts", lambda b: b),), "--overwrite"),
    ("detect --overlays on the images", ("detect", "{d}/images", "--pattern", "chessboard:9x6:30", "--out", "{d}/det",
                                         "--overlays", "{d}/images", "--overwrite"), (), "input"),
    ("simulate into a folder with a scene", ("simulate", "{d}/sim"), (), "--overwrite"),
    ("simulate onto a file", ("simulate", "{d}/cal.json"), (), "is a file, not a folder"),
    ("refine --out onto its input", ("refine", "{d}/det", "--images", "{d}/images", "--pattern", "chessboard:9x6:30",
                                     "--out", "{d}/det", "--overwrite"), (), "input"),
    ("refine --out onto the images", ("refine", "{d}/det", "--images", "{d}/images", "--pattern", "chessboard:9x6:30",
                                      "--out", "{d}/images", "--overwrite"), (), "input"),
    ("an output path in markup brackets exists", ("export", "{d}/cal.json", "--format", "opencv", "--out",
                                                  "{d}/[b]x[/b].yml"), (write("[b]x[/b].yml", "keep\n"),),
     "[b]x[/b].yml"),
]
for name, argv, edits, says in OUTPUTS:
    add("outputs", name, argv, *edits, says=tuple(s for s in [says] if s), names="")
