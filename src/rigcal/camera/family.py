"""The lens models rigcal knows, by name (``"model"`` in rigcal JSON, ``--model`` on the command line).

===========  ================================================================  =====================
name         model                                                             module
===========  ================================================================  =====================
callab       pinhole + CalLab polynomial distortion (the default)              :mod:`~rigcal.camera.callab`
rational     pinhole + OpenCV's rational distortion (k1..k6, p1, p2, s1..s4)   :mod:`~rigcal.camera.rational`
kb4          Kannala-Brandt fisheye (OpenCV fisheye, Kalibr pinhole-equi)       :mod:`~rigcal.camera.kb4`
omni         unified omnidirectional + radial-tangential (Kalibr omni-radtan)  :mod:`~rigcal.camera.omni`
splined      stereographic + cubic B-spline correction (mrcal's splined)       :mod:`~rigcal.camera.splined`
===========  ================================================================  =====================

The splined model has a knot layout (``config``: nx, ny, fov_deg); on the command line
``splined:NXxNY:FOV`` (``splined`` alone: 12 x 11 knots over 200 degrees).

>>> lens_model("kb4").params_of_terms(["theta3", "theta5"])
('k1', 'k2')
>>> lens_model("pinhole")
Traceback (most recent call last):
...
rigcal.errors.InputError: camera model 'pinhole' is not one rigcal knows (callab, rational, kb4, omni, splined)
"""

from __future__ import annotations

from typing import Mapping

from rigcal.camera.kb4 import KB4
from rigcal.camera.lens import CALLAB, Lens
from rigcal.camera.omni import OMNI
from rigcal.camera.rational import RATIONAL
from rigcal.camera.splined import SplinedLens, parse_splined_spec
from rigcal.errors import InputError, shown

LENS_MODELS: dict[str, Lens] = {lens.name: lens for lens in (CALLAB, RATIONAL, KB4, OMNI)}
#: the model names, for help texts and messages
MODEL_NAMES: tuple[str, ...] = tuple(LENS_MODELS) + ("splined",)
_SPLINED: dict[tuple, SplinedLens] = {}


def split_model_spec(text: str) -> tuple[str, dict]:
    """``(name, config)`` of a model as the command line writes it: ``kb4``, ``splined:12x9:200``."""
    if isinstance(text, str) and text.split(":")[0] == "splined":
        return "splined", parse_splined_spec(text)
    return text, {}


def lens_model(name: str, config: Mapping | None = None) -> Lens:
    """The lens model called ``name`` (:data:`MODEL_NAMES`, or a spec ``splined:NXxNY:FOV``); InputError
    naming the known ones otherwise.  ``config`` is the layout of a model that has one (the splined
    model's ``nx, ny, fov_deg``; its default layout without); the others take none."""
    if isinstance(name, str) and name.split(":")[0] == "splined":
        cfg = dict(parse_splined_spec(name)) if ":" in name or not config else {}
        if config:
            unknown = set(config) - {"nx", "ny", "fov_deg"}
            if unknown:
                raise InputError(f"splined model: unknown configuration key(s) {', '.join(sorted(map(str, unknown)))} "
                                 f"(nx, ny, fov_deg)")
            cfg.update(config)
        key = (cfg.get("nx"), cfg.get("ny"), cfg.get("fov_deg"))
        if key not in _SPLINED:
            _SPLINED[key] = SplinedLens(**cfg)
        return _SPLINED[key]
    lens = LENS_MODELS.get(name) if isinstance(name, str) else None
    if lens is None:
        raise InputError(f"camera model {shown(name)} is not one rigcal knows ({', '.join(MODEL_NAMES)})")
    if config:
        raise InputError(f"camera model {name} has no configuration, got {shown(dict(config))}")
    return lens
