"""Kalibr camera-chain YAML (``camchain.yaml``): a rig of pinhole-radtan, pinhole-equi and omni-radtan
cameras (write and read).

Format (Kalibr wiki, "YAML formats", https://github.com/ethz-asl/kalibr/wiki/yaml-formats): one
mapping per camera, ``cam0``, ``cam1``, ... in chain order, each with

* ``camera_model: pinhole`` and ``intrinsics: [fu, fv, pu, pv]`` (no skew);
* ``distortion_model: radtan`` and ``distortion_coeffs: [k1, k2, r1, r2]``: radial k1 (r^2),
  k2 (r^4) and tangential r1, r2, which are OpenCV's and rigcal's k1, k2, p1, p2 (the same formula);
* ``resolution: [width, height]``, ``rostopic`` (the image topic; rigcal writes ``/camN/image_raw``
  with rigcal's camera name in a comment);
* for N >= 1 ``T_cn_cnm1``: 4x4, maps points of camera N-1 into camera N
  (``T_cn_cnm1 = T_camN_cam0 @ inv(T_camN-1_cam0)`` in rigcal's terms);
* ``cam_overlaps``: the cameras whose views this one shares; written when the calibration's
  observations tell (cameras that saw the target at the same station), otherwise left out.

Kalibr's lengths are metres; rigcal's are the target's units (often mm): use the exporter's
``translation_scale`` (``--translation-scale 0.001``) to convert.  Only k1, k2, p1, p2 can be
written; k3, p3, thin prism and skew are refused by :mod:`rigcal.io.exporters` unless approximated.

The other models (Kalibr's ``camera_model`` / ``distortion_model`` pairs):

* rigcal's ``kb4``: ``pinhole`` + ``equidistant`` with ``distortion_coeffs: [k1, k2, k3, k4]``
  (Kannala-Brandt, the same formula as OpenCV's fisheye);
* rigcal's ``omni``: ``omni`` with ``intrinsics: [xi, fu, fv, pu, pv]`` + ``radtan`` (Mei's unified
  model, :mod:`rigcal.camera.omni`).

Reading: these and ``pinhole`` + ``none``; other camera models (ds, eucm) and distortion models (fov)
are refused by name.  ``T_cam_imu`` and the other
IMU keys are ignored.  Lines of malformed entries are reported.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel
from rigcal.errors import FormatError, InputError
from rigcal.geometry import check_transform, invert_transform
from rigcal.io._distortion import camera_from_coefficients
from rigcal.io._yaml import YamlMap, as_floats, as_int, flow_list, load_yaml, shown
from rigcal.io.textfile import read_text
from rigcal.result import ModelSet

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

#: rigcal coefficients a Kalibr radtan camera holds
KALIBR_COEFFS: tuple[str, ...] = ("k1", "k2", "p1", "p2")


#: rigcal model -> (Kalibr camera_model, distortion_model, the coefficients in Kalibr's order)
KALIBR_MODELS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "callab": ("pinhole", "radtan", KALIBR_COEFFS),
    "kb4": ("pinhole", "equidistant", ("k1", "k2", "k3", "k4")),
    "omni": ("omni", "radtan", KALIBR_COEFFS),
}


def kalibr_coefficients(camera: CameraModel) -> list[float]:
    """The ``distortion_coeffs`` of ``camera`` (radtan's ``[k1, k2, p1, p2]``, equidistant's
    ``[k1, k2, k3, k4]``); ValueError when the model holds more (k3, p3, thin prism, skew) or has no
    Kalibr equivalent."""
    if camera.model not in KALIBR_MODELS:
        raise InputError(f"camera {camera.name!r}: the {camera.model} model has no Kalibr equivalent")
    held = KALIBR_MODELS[camera.model][2]
    d = camera.distortion
    bad = [p for p in d if p not in held and p != "xi" and d[p] != 0.0] + (["skew"] if camera.skew else [])
    if bad:
        raise InputError(f"camera {camera.name!r}: {', '.join(bad)} cannot be written to Kalibr")
    return [float(d.get(p, 0.0)) for p in held]


def format_camchain(cameras: Sequence[CameraModel], names: Sequence[str], T_cam_cam0: Sequence[Array],
                    overlaps: Sequence[Sequence[int]] | None = None, comments: Sequence[str] = ()) -> str:
    """The text of a Kalibr camchain file for ``cameras`` (rig frame ``cam0``; module docstring)."""
    if len(cameras) != len(T_cam_cam0):
        raise InputError("one T_cam_cam0 per camera is needed")
    out = [f"# {c}\n" for c in comments]
    for n, cam in enumerate(cameras):
        coeffs = kalibr_coefficients(cam)
        out.append(f"cam{n}:\n")
        out.append(f"  # rigcal camera {names[n]!r}\n")
        if n >= 1:
            T = np.asarray(T_cam_cam0[n], float) @ invert_transform(np.asarray(T_cam_cam0[n - 1], float))
            out.append("  T_cn_cnm1:\n")
            for row in T:
                out.append(f"  - {flow_list(row.tolist(), width=0)}\n")
        if overlaps is not None:
            out.append(f"  cam_overlaps: [{', '.join(str(int(i)) for i in overlaps[n])}]\n")
        cmodel, dmodel, _ = KALIBR_MODELS[cam.model]
        intr = [cam.fx, cam.fy, cam.cx, cam.cy]
        if cmodel == "omni":
            intr = [float(cam.distortion["xi"])] + intr
        out.append(f"  camera_model: {cmodel}\n")
        out.append(f"  intrinsics: {flow_list(intr, width=0)}\n")
        out.append(f"  distortion_model: {dmodel}\n")
        out.append(f"  distortion_coeffs: {flow_list(coeffs, width=0)}\n")
        out.append(f"  resolution: [{int(cam.width)}, {int(cam.height)}]\n")
        out.append(f"  rostopic: /cam{n}/image_raw\n")
    return "".join(out)


_CAM_KEY = re.compile(r"cam(\d+)")


def read_camchain(path: PathArg, text: str | None = None):
    """A :class:`~rigcal.result.ModelSet` from a Kalibr camchain file (cameras named ``cam0``...)."""
    p = Path(path)
    if text is None:
        text = read_text(p)
    tree = load_yaml(p, text)
    if not isinstance(tree, YamlMap):
        raise FormatError(p, None, "a Kalibr camera chain is a mapping cam0, cam1, ...")
    keys = [k for k in tree if isinstance(k, str) and _CAM_KEY.fullmatch(k)]
    if not keys:
        raise FormatError(p, None, "no cam0 entry: not a Kalibr camera chain")
    idx = sorted(int(_CAM_KEY.fullmatch(k).group(1)) for k in keys)
    if idx != list(range(len(idx))):
        raise FormatError(p, None, f"the cameras must be cam0..cam{len(idx) - 1} without gaps, found "
                                   f"{', '.join(f'cam{i}' for i in idx)}")
    cams: list[CameraModel] = []
    Ts: list[Array] = []
    for n in idx:
        key = f"cam{n}"
        c = tree[key]
        line = tree.line_of(key)
        if not isinstance(c, YamlMap):
            raise FormatError(p, line, f"{key} must be a mapping")
        for need in ("camera_model", "intrinsics", "distortion_model", "resolution"):
            if need not in c:
                raise FormatError(p, line, f"{key} has no {need}")
        model = str(c["camera_model"])
        if model not in ("pinhole", "omni"):
            raise FormatError(p, c.line_of("camera_model"), f"{key}: camera model {model!r} has no rigcal "
                                                            f"equivalent (rigcal reads pinhole, omni)")
        intr = as_floats(c["intrinsics"], p, c.line_of("intrinsics"), f"{key}.intrinsics")
        n_intr, names_intr = (5, "[xi, fu, fv, pu, pv]") if model == "omni" else (4, "[fu, fv, pu, pv]")
        if intr.size != n_intr:
            raise FormatError(p, c.line_of("intrinsics"), f"{key}: {model} intrinsics are {names_intr}, "
                                                          f"found {intr.size} values")
        xi = None
        if model == "omni":
            xi, intr = float(intr[0]), intr[1:]
            if not xi > -1:
                raise FormatError(p, c.line_of("intrinsics"), f"{key}: omni's xi must be > -1, found {xi!r}")
        dmodel = str(c["distortion_model"])
        coeffs = (as_floats(c.get("distortion_coeffs", []), p, c.line_of("distortion_coeffs"),
                            f"{key}.distortion_coeffs") if c.get("distortion_coeffs") is not None else np.zeros(0))
        if dmodel == "radtan":
            if coeffs.size != 4:
                raise FormatError(p, c.line_of("distortion_coeffs"),
                                  f"{key}: radtan has 4 coefficients [k1, k2, r1, r2], found {coeffs.size}")
        elif dmodel == "equidistant" and model == "pinhole":
            if coeffs.size != 4:
                raise FormatError(p, c.line_of("distortion_coeffs"),
                                  f"{key}: equidistant has 4 coefficients [k1, k2, k3, k4], found {coeffs.size}")
        elif dmodel == "none":
            if coeffs.size and np.any(coeffs != 0):
                raise FormatError(p, c.line_of("distortion_coeffs"), f"{key}: distortion model none with "
                                                                     f"nonzero coefficients")
            coeffs = np.zeros(4)
        else:
            raise FormatError(p, c.line_of("distortion_model"), f"{key}: distortion model {dmodel!r} has no "
                                                                f"rigcal equivalent (rigcal reads radtan, "
                                                                f"{'none' if model == 'omni' else 'equidistant, none'}"
                                                                f"{' with omni' if model == 'omni' else ''})")
        res = c["resolution"]
        line_r = c.line_of("resolution")
        if not isinstance(res, list) or len(res) != 2:
            raise FormatError(p, line_r, f"{key}: resolution must be [width, height], found {shown(res)}")
        w = as_int(res[0], p, line_r, f"{key}.resolution width")
        h = as_int(res[1], p, line_r, f"{key}.resolution height")
        fu, fv, pu, pv = intr.tolist()
        if not (fu > 0 and fv > 0):
            raise FormatError(p, c.line_of("intrinsics"), f"{key}: focal lengths must be positive")
        if dmodel == "equidistant":
            cams.append(CameraModel(w, h, fu, fv, pu, pv, 0.0, None, dict(zip(("k1", "k2", "k3", "k4"),
                                                                              coeffs.tolist())), key, model="kb4"))
        elif model == "omni":
            cams.append(CameraModel(w, h, fu, fv, pu, pv, 0.0, None,
                                    {"xi": xi, **dict(zip(KALIBR_COEFFS, coeffs.tolist()))}, key, model="omni"))
        else:
            cams.append(camera_from_coefficients(w, h, fu, fv, pu, pv, 0.0,
                                                 dict(zip(KALIBR_COEFFS, coeffs.tolist())), key))
        if n == 0:
            Ts.append(np.eye(4))
            continue
        if "T_cn_cnm1" not in c:
            raise FormatError(p, line, f"{key} has no T_cn_cnm1 (its pose w.r.t. cam{n - 1})")
        line_t = c.line_of("T_cn_cnm1")
        rows = c["T_cn_cnm1"]
        if not isinstance(rows, list) or len(rows) != 4:
            raise FormatError(p, line_t, f"{key}: T_cn_cnm1 must be 4 rows of 4 numbers")
        T = np.array([as_floats(r, p, line_t, f"{key}.T_cn_cnm1") for r in rows], dtype=object)
        if any(np.asarray(r).size != 4 for r in T):
            raise FormatError(p, line_t, f"{key}: T_cn_cnm1 must be 4 rows of 4 numbers")
        T = np.array([np.asarray(r, float) for r in T])
        try:
            check_transform(T, name="T_cn_cnm1")
        except ValueError as e:
            raise FormatError(p, line_t, f"{key}: {e}") from None
        Ts.append(T @ Ts[-1])
    names = [f"cam{n}" for n in idx]
    return ModelSet(cameras=cams, camera_names=names, T_cam_cam0=Ts, source=str(p), format="kalibr", length_unit="m")


__all__ = ["KALIBR_COEFFS", "KALIBR_MODELS", "kalibr_coefficients", "format_camchain", "read_camchain"]
