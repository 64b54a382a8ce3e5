"""`rigcal calibrate --no-reject` warns when a kept point has a residual no Gaussian noise gives (issue 10)."""

from rich.console import Console

from rigcal import Stage1Options, calibrate, simulate_scene
from rigcal.report.summary import calibration_summary


def summary_text(cal) -> str:
    console = Console(width=400, record=True)
    console.print(calibration_summary(cal))
    return console.export_text()


def test_no_reject_with_a_gross_point_warns_and_names_it():
    ds, _ = simulate_scene(n_stations=8, pixel_sigma=0.2, outlier_fraction=0.005, outlier_range=(8.0, 12.0), seed=3)
    text = summary_text(calibrate(ds, Stage1Options(reject=False)))
    assert "WARNING: without outlier rejection" in text and "sigma: station shot" in text


def test_no_warning_on_clean_points_or_with_rejection():
    clean, _ = simulate_scene(n_stations=8, pixel_sigma=0.2, seed=3)
    assert "WARNING" not in summary_text(calibrate(clean, Stage1Options(reject=False)))
    gross, _ = simulate_scene(n_stations=8, pixel_sigma=0.2, outlier_fraction=0.005, outlier_range=(8.0, 12.0), seed=3)
    assert "without outlier rejection" not in summary_text(calibrate(gross))
