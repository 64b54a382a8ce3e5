"""The lens models rigcal knows, by name (``"model"`` in rigcal JSON, ``--model`` on the command line).

===========  ================================================================  =====================
name         model                                                             module
===========  ================================================================  =====================
callab       pinhole + CalLab polynomial distortion (the default)              :mod:`~rigcal.camera.callab`
rational     pinhole + OpenCV's rational distortion (k1..k6, p1, p2, s1..s4)   :mod:`~rigcal.camera.rational`
kb4          Kannala-Brandt fisheye (OpenCV fisheye, Kalibr pinhole-equi)       :mod:`~rigcal.camera.kb4`
omni         unified omnidirectional + radial-tangential (Kalibr omni-radtan)  :mod:`~rigcal.camera.omni`
===========  ================================================================  =====================

>>> lens_model("kb4").params_of_terms(["theta3", "theta5"])
('k1', 'k2')
>>> lens_model("pinhole")
Traceback (most recent call last):
...
rigcal.errors.InputError: camera model 'pinhole' is not one rigcal knows (callab, rational, kb4, omni)
"""

from __future__ import annotations

from typing import Mapping

from rigcal.camera.kb4 import KB4
from rigcal.camera.lens import CALLAB, Lens
from rigcal.camera.omni import OMNI
from rigcal.camera.rational import RATIONAL
from rigcal.errors import InputError, shown

LENS_MODELS: dict[str, Lens] = {lens.name: lens for lens in (CALLAB, RATIONAL, KB4, OMNI)}
#: the model names, for help texts and messages
MODEL_NAMES: tuple[str, ...] = tuple(LENS_MODELS)


def lens_model(name: str, config: Mapping | None = None) -> Lens:
    """The lens model called ``name`` (:data:`LENS_MODELS`); InputError naming the known ones otherwise.
    ``config`` is the layout of a model that has one (none of these do: it must be empty)."""
    lens = LENS_MODELS.get(name) if isinstance(name, str) else None
    if lens is None:
        raise InputError(f"camera model {shown(name)} is not one rigcal knows ({', '.join(MODEL_NAMES)})")
    if config:
        raise InputError(f"camera model {name} has no configuration, got {shown(dict(config))}")
    return lens
