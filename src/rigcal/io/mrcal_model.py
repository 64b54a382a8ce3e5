"""mrcal ``.cameramodel`` files: one camera per file (write and read).

Format (mrcal documentation, "Camera model file formats",
http://mrcal.secretsauce.net/cameramodels.html#cameramodel-file-formats, and the docstring of
``mrcal.cameramodel``): the text of a Python literal dict, ``#`` comments allowed, with

* ``'lensmodel'``: ``'LENSMODEL_PINHOLE'``, ``'LENSMODEL_OPENCV4'`` (k1 k2 p1 p2),
  ``'LENSMODEL_OPENCV5'`` (+ k3), ``'LENSMODEL_OPENCV8'`` (+ k4 k5 k6, rational) or
  ``'LENSMODEL_OPENCV12'`` (+ s1 s2 s3 s4): the same coefficients, in the same order, as OpenCV's
  distortion vector (mrcal.lensmodels: "LENSMODEL_OPENCV... exactly as in OpenCV");
* ``'intrinsics'``: ``[fx, fy, cx, cy, distortion...]`` (no skew);
* ``'extrinsics'``: ``rt_cam_ref`` = rotation vector (rad) then translation, mapping points of the
  reference frame into the camera (mrcal's ``extrinsics_rt_fromref``).  mrcal 3 also spells the key
  ``'rt_cam_ref'``; mrcal 2.x requires ``'extrinsics'`` (and ignores ``'rt_cam_ref'``), so rigcal
  writes both, with the same numbers (and reads either; they must agree);
* ``'imagersize'``: ``[width, height]``.

rigcal writes camera i of a rig with the rig frame ``cam0`` as the reference:
``rt_cam_ref = rt(T_cam_cam0[i])``; a set of files written this way for every camera holds the
whole rig (:func:`read_cameramodels` reads it back).  The lens model is the smallest that holds
the terms used (PINHOLE, OPENCV4, OPENCV5, else OPENCV12; OPENCV8 for rigcal's rational model), and
``LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=.._Ny=.._fov_x_deg=..`` for rigcal's splined model (the
same parameterisation, :mod:`rigcal.camera.splined`: intrinsics ``fx, fy, cx, cy`` then the control
points row by row, x and y interleaved).  mrcal's pixel convention is OpenCV's and rigcal's (integer coordinates at pixel centres).

Reading accepts the legacy key names mrcal itself renames (``'distortion_model'``, ``'lens_model'``,
``DISTORTION_...`` model names) and ignores the keys rigcal has no use for
(``'valid_intrinsics_region'``, ``'optimization_inputs'``, ``'icam_intrinsics'``).  Lens models other
than the ones above (splined of another order, CAHVOR, fisheye, ...) are refused with their name.
The text is parsed with ``ast.literal_eval`` (no code is run).
"""

from __future__ import annotations

import ast
import base64
import io
import re
import warnings
from os import PathLike
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel, lens_model
from rigcal.errors import FormatError, InputError
from rigcal.geometry import invert_transform, rt_from_transform, transform_from_rt
from rigcal.io._distortion import OPENCV_COEFFS, camera_from_opencv
from rigcal.io._yaml import as_floats, as_int
from rigcal.io.textfile import read_text
from rigcal.result import ModelSet

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

#: number of distortion coefficients of the lens models rigcal reads
LENSMODELS: dict[str, int] = {"LENSMODEL_PINHOLE": 0, "LENSMODEL_OPENCV4": 4, "LENSMODEL_OPENCV5": 5,
                              "LENSMODEL_OPENCV8": 8, "LENSMODEL_OPENCV12": 12}
MRCAL_COEFFS = OPENCV_COEFFS


def lensmodel_for(camera: CameraModel) -> str:
    """The smallest mrcal lens model that holds ``camera``'s distortion terms (the rational model:
    LENSMODEL_OPENCV8, or 12 with thin prism)."""
    terms = set(camera.terms)
    if terms & {"thinprism2", "thinprism4"}:
        return "LENSMODEL_OPENCV12"
    if camera.model == "rational":
        return "LENSMODEL_OPENCV8"
    if "radial7" in terms:
        return "LENSMODEL_OPENCV5"
    if terms & {"radial3", "radial5", "decentering2"}:
        return "LENSMODEL_OPENCV4"
    return "LENSMODEL_PINHOLE"


def mrcal_intrinsics(camera: CameraModel) -> tuple[str, list[float]]:
    """``(lensmodel, [fx, fy, cx, cy, distortion...])``; ValueError for skew or p3."""
    d = camera.distortion
    if camera.model == "splined":
        if camera.skew != 0.0:
            raise InputError(f"camera {camera.name!r}: skew cannot be written to mrcal")
        return camera.lens.mrcal_name(), [camera.fx, camera.fy, camera.cx, camera.cy] + [
            float(d.get(n, 0.0)) for n in camera.lens.params_order]
    if camera.model not in ("callab", "rational"):
        raise InputError(f"camera {camera.name!r}: the {camera.model} model has no mrcal equivalent rigcal "
                         f"writes (mrcal's LENSMODEL_OPENCV* are rigcal's callab and rational models)")
    held = MRCAL_COEFFS + (("k4", "k5", "k6") if camera.model == "rational" else ())
    bad = [p for p in d if p not in held and d[p] != 0.0]
    if bad or camera.skew != 0.0:
        what = ", ".join(bad + (["skew"] if camera.skew else []))
        raise InputError(f"camera {camera.name!r}: {what} cannot be written to mrcal")
    model = lensmodel_for(camera)
    g = lambda k: float(d.get(k, 0.0))  # noqa: E731
    full = [g("k1"), g("k2"), g("p1"), g("p2"), g("k3"), g("k4"), g("k5"), g("k6"), g("s1"), g("s2"), g("s3"), g("s4")]
    return model, [camera.fx, camera.fy, camera.cx, camera.cy] + full[:LENSMODELS[model]]


def _lit(x: float) -> str:
    x = float(x)
    if not np.isfinite(x):
        raise InputError(f"cannot write the non-finite value {x!r}")
    return repr(x)


def serialise_optimization_inputs(inputs: dict) -> str:
    """The ``optimization_inputs`` value of a ``.cameramodel``: ``numpy.savez_compressed`` of the dict (None
    stored as the empty string, as mrcal stores it), then base-85 (``base64.b85encode``), as a Python bytes
    literal (mrcal's cameramodel.py reads it so: ``np.load(BytesIO(b85decode(...)))``)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: ("" if v is None else v) for k, v in inputs.items()})
    return repr(base64.b85encode(buf.getvalue()))


def format_cameramodel(camera: CameraModel, T_cam_ref: Array | None = None, comments: Sequence[str] = (),
                       solve: tuple[dict, int] | None = None) -> str:
    """The text of a ``.cameramodel`` file for ``camera`` with extrinsics ``T_cam_ref`` (default identity).

    ``solve = (optimization_inputs, icam)`` (:func:`rigcal.io.mrcal_inputs.optimization_inputs`) adds the
    solve the camera came from, as camera ``icam`` of it: the file's lens model and intrinsics are then the
    solve's (its one lens model for every camera: the same projection, zero coefficients added)."""
    model, intr = mrcal_intrinsics(camera)
    tail = ""
    if solve is not None:
        inputs, icam = solve
        model, intr = str(inputs["lensmodel"]), [float(x) for x in inputs["intrinsics"][icam]]
        tail = (f"\n    # the solve this camera came from (mrcal's optimization_inputs: mrcal-show-projection-"
                f"uncertainty\n    # and mrcal-show-projection-diff use it); the camera is icam_intrinsics of it\n"
                f"    'icam_intrinsics': {int(icam)},\n"
                f"    'optimization_inputs': {serialise_optimization_inputs(inputs)},\n")
    rt = rt_from_transform(np.eye(4) if T_cam_ref is None else np.asarray(T_cam_ref, dtype=float))
    head = "".join(f"# {c}\n" for c in comments)
    return (f"{head}{{\n"
            f"    'lensmodel':  '{model}',\n\n"
            f"    # intrinsics are fx,fy,cx,cy,distortion0,distortion1,....\n"
            f"    'intrinsics': [ {', '.join(map(_lit, intr))} ],\n\n"
            f"    # extrinsics are rt_cam_ref (rt_fromref): rotation vector (rad), then translation\n"
            f"    'extrinsics': [ {', '.join(map(_lit, rt))} ],\n"
            f"    'rt_cam_ref': [ {', '.join(map(_lit, rt))} ],\n\n"
            f"    'imagersize': [ {int(camera.width)}, {int(camera.height)} ],\n"
            f"{tail}}}\n")


def _parse(path: Path, text: str) -> dict:
    try:
        with warnings.catch_warnings():          # the parser's SyntaxWarnings on a broken file: the error says it
            warnings.simplefilter("ignore")
            d = ast.literal_eval(text.lstrip("\ufeff"))
    except SyntaxError as e:
        raise FormatError(path, e.lineno, f"not a mrcal camera model (a Python literal dict): {e.msg}") from None
    except ValueError as e:                      # "malformed node or string on line 7: <ast.Call ...>"
        m = re.search(r"on line (\d+)", str(e))
        raise FormatError(path, int(m.group(1)) if m else None,
                          "not a mrcal camera model: only literals (numbers, strings, lists, dicts) are read, "
                          "not names or calls such as float('nan')") from None
    except (TypeError, MemoryError, RecursionError) as e:
        raise FormatError(path, None, f"not a mrcal camera model (a Python literal dict): {type(e).__name__}") from None
    if not isinstance(d, dict):
        raise FormatError(path, None, f"a mrcal camera model is a dict, found {type(d).__name__}")
    out: dict = {}
    for k, v in d.items():
        if isinstance(k, bytes):
            k = k.decode("utf-8", "replace")
        if isinstance(v, bytes) and k in ("lensmodel", "distortion_model", "lens_model"):
            v = v.decode("utf-8", "replace")
        out[k] = v
    for old in ("distortion_model", "lens_model"):        # mrcal's own legacy renames
        if old in out and "lensmodel" not in out:
            out["lensmodel"] = out.pop(old)
    return out


def _line_of(text: str, key: str) -> int | None:
    for i, ln in enumerate(text.splitlines(), start=1):
        s = ln.split("#", 1)[0]
        if f"'{key}'" in s or f'"{key}"' in s:
            return i
    return None


#: mrcal's splined model names; rigcal reads order 3 (its splined model)
SPLINED_NAME = re.compile(r"LENSMODEL_SPLINED_STEREOGRAPHIC_order=(\d+)_Nx=(\d+)_Ny=(\d+)_fov_x_deg=([0-9.]+)")


def _extrinsics(p: Path, text: str, d: dict) -> Array | None:
    """``rt_cam_ref`` of the file (either key; both must agree)."""
    extr = None
    for key in ("rt_cam_ref", "extrinsics"):
        if key in d:
            v = d[key]
            e = as_floats(list(v) if isinstance(v, tuple) else v, p, _line_of(text, key), key)
            if e.size != 6:
                raise FormatError(p, _line_of(text, key), f"{key} has 6 values (rotation vector, translation), "
                                                          f"found {e.size}")
            if extr is not None and not np.allclose(e, extr, rtol=0, atol=1e-12):
                raise FormatError(p, _line_of(text, key), "rt_cam_ref and extrinsics differ")
            extr = e
    return extr


def _read_splined(p: Path, text: str, d: dict, model: str, m: "re.Match") -> tuple[CameraModel, Array]:
    """A splined stereographic model of order 3 as rigcal's splined model."""
    order, nx, ny, fov = int(m.group(1)), int(m.group(2)), int(m.group(3)), float(m.group(4))
    line_m = _line_of(text, "lensmodel")
    if order != 3:
        raise FormatError(p, line_m, f"lens model {model}: rigcal's splined model is cubic (order=3), "
                                     f"this one has order {order}")
    line_i = _line_of(text, "intrinsics")
    intr = as_floats(list(d["intrinsics"]) if isinstance(d["intrinsics"], tuple) else d["intrinsics"],
                     p, line_i, "intrinsics")
    if intr.size != 4 + 2 * nx * ny:
        raise FormatError(p, line_i, f"{model} has {4 + 2 * nx * ny} intrinsics (fx, fy, cx, cy + 2 x {nx} x {ny} "
                                     f"control points), found {intr.size}")
    size = d["imagersize"]
    line_s = _line_of(text, "imagersize")
    if not isinstance(size, (list, tuple)) or len(size) != 2:
        raise FormatError(p, line_s, f"imagersize must be [width, height], found {size!r}")
    w, h = as_int(size[0], p, line_s, "imagersize width"), as_int(size[1], p, line_s, "imagersize height")
    try:
        lens = lens_model("splined", {"nx": nx, "ny": ny, "fov_deg": fov})
        cam = CameraModel(w, h, float(intr[0]), float(intr[1]), float(intr[2]), float(intr[3]), 0.0, None,
                          dict(zip(lens.params_order, intr[4:].tolist())), p.stem, model="splined",
                          lens_config=lens.config)
    except InputError as e:
        raise FormatError(p, line_m, str(e)) from None
    return cam, transform_from_rt(_extrinsics(p, text, d))


def read_cameramodel_file(path: PathArg, text: str | None = None) -> tuple[CameraModel, Array]:
    """``(camera, T_cam_ref)`` of one ``.cameramodel`` file."""
    p = Path(path)
    if text is None:
        text = read_text(p)
    d = _parse(p, text)
    missing = [k for k in ("lensmodel", "intrinsics", "imagersize") if k not in d]
    if "extrinsics" not in d and "rt_cam_ref" not in d:
        missing.append("extrinsics (or rt_cam_ref)")
    if missing:
        raise FormatError(p, None, f"a mrcal camera model needs the key(s) {', '.join(missing)}")
    model = d["lensmodel"]
    if not isinstance(model, str):
        raise FormatError(p, _line_of(text, "lensmodel"), f"lensmodel must be a string, found {model!r}")
    model = model.replace("DISTORTION", "LENSMODEL")
    spline = SPLINED_NAME.fullmatch(model)
    if spline is not None:
        return _read_splined(p, text, d, model, spline)
    if model not in LENSMODELS:
        raise FormatError(p, _line_of(text, "lensmodel"),
                          f"lens model {model} has no rigcal equivalent (rigcal reads {', '.join(LENSMODELS)})")
    line_i = _line_of(text, "intrinsics")
    intr = as_floats(list(d["intrinsics"]) if isinstance(d["intrinsics"], tuple) else d["intrinsics"],
                     p, line_i, "intrinsics")
    if intr.size != 4 + LENSMODELS[model]:
        raise FormatError(p, line_i, f"{model} has {4 + LENSMODELS[model]} intrinsics "
                                     f"(fx, fy, cx, cy + {LENSMODELS[model]}), found {intr.size}")
    extr = _extrinsics(p, text, d)
    line_s = _line_of(text, "imagersize")
    size = d["imagersize"]
    if not isinstance(size, (list, tuple)) or len(size) != 2:
        raise FormatError(p, line_s, f"imagersize must be [width, height], found {size!r}")
    w = as_int(size[0], p, line_s, "imagersize width")
    h = as_int(size[1], p, line_s, "imagersize height")
    fx, fy, cx, cy = intr[:4]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    cam = camera_from_opencv(K, intr[4:], w, h, p.stem, p, line_i, line_i, f"{model} intrinsics")
    return cam, transform_from_rt(extr)


def read_cameramodel(path: PathArg, text: str | None = None):
    """A one-camera :class:`~rigcal.result.ModelSet` (named after the file) from a ``.cameramodel``."""
    cam, _ = read_cameramodel_file(path, text)
    return ModelSet(cameras=[cam], camera_names=[cam.name], T_cam_cam0=[np.eye(4)], source=str(path),
                    format="mrcal")


def read_cameramodels(paths: Sequence[PathArg]):
    """A rig from several ``.cameramodel`` files with a common reference: camera 0 is the first file,
    ``T_cam_cam0[i] = T_cami_ref @ inv(T_cam0_ref)``."""
    if not paths:
        raise InputError("no camera model files given")
    read = [read_cameramodel_file(p) for p in paths]
    T0_inv = invert_transform(read[0][1])
    cams = [c for c, _ in read]
    names = [c.name for c in cams]
    if len(set(names)) != len(names):
        names = [f"cam{i}" for i in range(len(cams))]
        for c, n in zip(cams, names):
            c.name = n
    return ModelSet(cameras=cams, camera_names=names, T_cam_cam0=[np.eye(4)] + [T @ T0_inv for _, T in read[1:]],
                    source=", ".join(str(p) for p in paths), format="mrcal")


__all__ = ["LENSMODELS", "lensmodel_for", "mrcal_intrinsics", "format_cameramodel", "read_cameramodel", "serialise_optimization_inputs",
           "read_cameramodel_file", "read_cameramodels"]
