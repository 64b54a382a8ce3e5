"""Cross-validation: calibrate two halves of a data set and difference the two models.

:func:`crossvalidate` calibrates the even- and the odd-indexed stations separately with the same Stage 1
options and differences them (:func:`rigcal.analysis.diff.diff_models`): with a model rich enough for
the lens, the difference is consistent with the predicted ``sigma_predicted``; a difference well beyond
it points at a model error (distortion terms missing) or at a data problem.
"""

from __future__ import annotations

from rigcal.analysis.diff import DiffResult, diff_models
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.dataset import Dataset
from rigcal.errors import DegenerateDataError
from rigcal.result import Calibration, ModelSet

__all__ = ["split_dataset", "crossvalidate"]


# --------------------------------------------------------------------------------------------

def split_dataset(dataset: Dataset) -> tuple[Dataset, Dataset]:
    """The even- and the odd-indexed stations as two data sets (station names kept)."""
    if dataset.n_stations < 2:
        raise DegenerateDataError(f"cross-validation needs at least 2 stations (one per half), got {dataset.n_stations}")
    return (Dataset(dataset.stations[0::2], list(dataset.camera_names)),
            Dataset(dataset.stations[1::2], list(dataset.camera_names)))


def crossvalidate(dataset: Dataset, options: Stage1Options | None = None, camera: int = 0,
                  distance: float | None = None, grid: tuple[int, int] = (20, 15),
                  fit_rotation: bool = True) -> tuple[Calibration, Calibration, DiffResult]:
    """Calibrate the even and the odd stations separately (same Stage 1 options) and diff ``camera``.

    Returns ``(cal_even, cal_odd, diff)``; diff further cameras with
    ``diff_models(ModelSet.from_calibration(cal_even), ModelSet.from_calibration(cal_odd), c)``.
    Raises what :func:`rigcal.calib.stage1.calibrate_stage1` raises when a half cannot be calibrated
    (e.g. a camera that sees nothing in one half).
    """
    even, odd = split_dataset(dataset)
    cal_a = calibrate_stage1(even, options)
    cal_b = calibrate_stage1(odd, options)
    d = diff_models(ModelSet.from_calibration(cal_a, "even stations"), ModelSet.from_calibration(cal_b, "odd stations"),
                    camera, camera, distance, grid, fit_rotation)
    d.names = ("even", "odd")
    return cal_a, cal_b, d
