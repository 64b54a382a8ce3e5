"""The analysis commands: ``rigcal uncertainty``, ``rigcal diff``, ``rigcal crossvalidate``,
``rigcal compare-models``.

Each parses its arguments, calls one library function (:mod:`rigcal.analysis.uncertainty`, :mod:`rigcal.analysis.diff`)
and prints rich tables.  Models are read with :func:`rigcal.io.importers.load_models` (any supported
format) and, where that module is absent, from rigcal JSON.  Bad input exits with 2 and one line.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional

import numpy as np
import typer
from rich import box
from rich.table import Table

from rigcal.cli import options as opt
from rigcal.cli._common import (
    EXIT_FAILED,
    check_outputs,
    console,
    exit_on_error,
    fail,
    message_for,
    parse_pair,
    warn,
)
from rigcal.errors import RigcalError

__all__ = ["register", "load_model_set", "diff_table", "uncertainty_table", "uncertainty_tables"]

FRAME_HELP = ("camera: the point held fixed in the camera frame (any model with a covariance); boards: "
              "held fixed relative to the observed targets, as mrcal does (rigcal calibrations only).")


def load_model_set(path: Path):
    """A :class:`rigcal.result.ModelSet` from any supported file (:func:`rigcal.io.importers.load_models`)."""
    from rigcal.io.importers import load_models

    return load_models(path)


MODEL_IMAGE_SIZE = typer.Option(None, "--image-size", help="WxH, for a model file that has none (OpenCV's "
                                                             "stereo_calib sample writes none).")
MODEL_EXTRINSICS = typer.Option(None, "--extrinsics", help="The R, T file of an OpenCV stereo_calib sample "
                                                           "(extrinsics.yml) whose intrinsics file has M1..D2.")


def _models(path: Path, image_size: str | None = None, extrinsics: Path | None = None):

    if not Path(path).exists():
        raise fail(f"{path}: no such file")
    try:
        if image_size is None and extrinsics is None:
            return load_model_set(path)
        from rigcal.io.importers import load_models
        size = None if image_size is None else parse_pair(image_size, "--image-size")
        return load_models(path, image_size=size, extrinsics=extrinsics)
    except (ValueError, KeyError, TypeError, OSError) as e:
        text = message_for(e) if isinstance(e, RigcalError) else str(e)
        raise fail(f"{path}: cannot read the models: {text}" if str(path) not in text else text) from None


def _camera(models, name: Optional[str], what: str = "--camera") -> int:

    with exit_on_error(f"{what}: "):
        return models.camera_index(name)


def _distance(value: Optional[float]) -> Optional[float]:

    if value is None or math.isinf(value):
        return None if value is None else math.inf
    if not value > 0:
        raise fail(f"--distance must be positive (or inf), got {value}")
    return value


def _fmt_distance(d: Optional[float]) -> str:
    return "infinity" if d is None or math.isinf(d) else f"{d:g}"


# --------------------------------------------------------------------------------------------
# renderables
# --------------------------------------------------------------------------------------------

def uncertainty_table(u, v, std, title: str | None = None, columns: slice = slice(None)) -> Table:
    """Rows v, columns u (those of ``columns``), cells the std in pixels."""
    t = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    t.add_column("v\\u", justify="right", style="bold", no_wrap=True)
    for x in np.asarray(u)[columns]:
        t.add_column(f"{x:.0f}", justify="right", no_wrap=True)
    for y, row in zip(v, np.asarray(std)[:, columns]):
        t.add_row(f"{y:.0f}", *[("-" if not np.isfinite(s) else f"{s:.3g}") for s in row])
    return t


def uncertainty_tables(u, v, std, width: int) -> list[Table]:
    """:func:`uncertainty_table` split into blocks of columns that fit ``width`` characters."""
    per = max(1, (width - 6) // 8)
    return [uncertainty_table(u, v, std, columns=slice(k, k + per)) for k in range(0, len(u), per)]


def diff_table(d) -> Table:
    """The nine test points: difference, the models' combined sigma, the diff's predicted sigma, ratios."""
    t = Table(box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("u", "v", "du", "dv", "|d|"):
        t.add_column(col, justify="right")
    sc, sp = d.sigma_combined, d.sigma_predicted
    if sc is not None:
        for col in ("σ comb", "|d|/σ comb", "σ diff", "|d|/σ diff"):  # see the note under the table
            t.add_column(col, justify="right")
    for k, (q, vec, n) in enumerate(zip(d.nine, d.nine_vectors, d.nine_norms)):
        row = [f"{q[0]:.1f}", f"{q[1]:.1f}", f"{vec[0]:+.3g}", f"{vec[1]:+.3g}", f"{n:.3g}"]
        if sc is not None:
            row += [f"{sc[k]:.3g}", f"{n / sc[k]:.3g}", f"{sp[k]:.3g}", f"{n / sp[k]:.3g}" if sp[k] > 0 else "-"]
        t.add_row(*row)
    return t


def _print_diff(console, d) -> None:
    fit = (f"fitted rotation {d.rotation_deg:.4f} deg" if d.fit_rotation else "no rotation fitted")
    console.print(f"{d.names[0]} vs {d.names[1]}: {fit}; distance {_fmt_distance(d.distance)}; "
                  f"grid {len(d.u)}x{len(d.v)}", highlight=False, soft_wrap=True)
    console.print(f"RMS difference {d.rms:.4f} px, max {d.max:.4f} px", highlight=False)
    if d.fit and not d.fit.get("converged", True):
        warn(f"the rotation fit stopped without converging ({d.fit.get('termination')})")
    console.print(f"Difference at the nine points ({d.names[0]} -> {d.names[1]}, pixels):", highlight=False,
                  soft_wrap=True)
    console.print(diff_table(d))
    if d.sigma_combined is not None:
        console.print("σ comb = sqrt(σ_A² + σ_B²), the camera-frame projection std (RMS per axis) of the two "
                      "models; σ diff = the predicted std (RMS per axis) of the difference itself, "
                      + ("the rotation fit included." if d.fit_rotation else "(equal without the rotation fit)."),
                      style="dim", highlight=False, soft_wrap=True)
    else:
        console.print("(the models do not both have a covariance: no predicted sigma)", style="dim", highlight=False)


# --------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------

def uncertainty_command(
    result: Path = typer.Argument(..., help="Camera models: rigcal JSON (or another supported format)."),
    distance: Optional[float] = typer.Option(None, "--distance", help="Depth (camera z, target units) of the "
                                                                       "points; inf for points at infinity. Needed "
                                                                       "in the boards frame only (in the camera "
                                                                       "frame a point's projection does not depend on "
                                                                       "its depth)."),
    camera: Optional[str] = typer.Option(None, "--camera", help="Camera name or index (default: the first)."),
    grid: str = typer.Option("8x6", "--grid", help="Pixels over the image, columns x rows."),
    frame: str = typer.Option("camera", "--frame", help=FRAME_HELP),
    worst: bool = typer.Option(False, "--worst", help="Show the worst-direction std instead of the RMS per axis."),
    image_size: Optional[str] = MODEL_IMAGE_SIZE, extrinsics: Optional[Path] = MODEL_EXTRINSICS,
) -> None:
    """Projection uncertainty: the std (pixels) of the projection of fixed points over the image."""
    from rigcal.analysis.uncertainty import NoCovarianceError, projection_std_map

    models = _models(result, image_size, extrinsics)
    c = _camera(models, camera)
    nu, nv = parse_pair(grid, "--grid", maximum=1000)
    if frame not in ("camera", "boards"):
        raise fail(f"--frame must be camera or boards, got {frame!r}")
    if frame == "boards" and distance is None:
        raise fail("--frame boards needs --distance (the depth of the points, camera z in the target's units; inf "
                   "for points at infinity): relative to the boards a point's projection depends on its depth")
    d = _distance(distance)
    with exit_on_error(), exit_on_error(f"{result}: ", kinds=(NoCovarianceError,)):
        u, v, std = projection_std_map(models, c, d, (nu, nv), frame=frame, kind="worst" if worst else "rms")
    what = "worst-direction std" if worst else "std (RMS per axis)"
    depth = "any distance" if frame == "camera" else f"distance {_fmt_distance(d)}"
    title = f"Projection {what}, pixels — camera {models.camera_names[c]}, {depth}, {frame} frame"
    console.print(title, highlight=False, soft_wrap=True)
    for table in uncertainty_tables(u, v, std, console.width):   # every cell in full on any terminal
        console.print(table)
    ok = std[np.isfinite(std)]
    if ok.size:
        console.print(f"min {ok.min():.4g} px, median {np.median(ok):.4g} px, max {ok.max():.4g} px",
                      highlight=False)
    _print_model_check(models, c)


def _print_model_check(models, c: int) -> None:
    """Beside a projection std: the calibration's cross-validation difference against what the noise
    predicts, and a warning when its model check failed (docs/model-check.md)."""
    cal = getattr(models, "calibration", None)
    entry = (cal.model_check or {}).get(models.camera_names[c]) if cal is not None else None
    if not isinstance(entry, dict):
        console.print("(no model check in this file: the std hold if the lens model fits the data; "
                      "`rigcal calibrate` checks it)", style="dim", highlight=False, soft_wrap=True)
        return
    cv = entry.get("cross_validation") or {}
    if cv.get("p") is not None:
        console.print(f"cross-validation (even vs odd stations, where the observations are): the halves differ "
                      f"by {cv['rms_px']:.3g} px RMS per axis against {cv['predicted_px']:.3g} px predicted by the "
                      f"noise (p {cv['p']:.2g})", highlight=False, soft_wrap=True)
    else:
        console.print(f"cross-validation: not run ({cv.get('reason', 'no data')})", style="dim", highlight=False,
                      soft_wrap=True)
    if not entry.get("adequate", True):
        warn(f"camera {models.camera_names[c]}: its model check failed (missing: "
             f"{', '.join(entry.get('missing') or []) or 'none'}): these std hold only if the model were right, "
             "and the data say it is not; they are not to be trusted")


def diff_command(
    a: Path = typer.Argument(..., help="Models A (rigcal JSON or another supported format)."),
    b: Path = typer.Argument(..., help="Models B."),
    camera: Optional[str] = typer.Option(None, "--camera", help="Camera of A (name or index; default: the first)."),
    camera_b: Optional[str] = typer.Option(None, "--camera-b", help="Camera of B (default: A's camera's name, "
                                                                     "else the same index)."),
    distance: Optional[float] = typer.Option(None, "--distance", help="Depth of the points (default: infinity)."),
    no_fit_rotation: bool = typer.Option(False, "--no-fit-rotation", help="Compare in the same camera frame "
                                                                           "(no implied rotation fitted)."),
    grid: str = typer.Option("20x15", "--grid", help="Pixels over A's image, columns x rows."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Write a PNG map of the difference here."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing plot file."),
    image_size: Optional[str] = typer.Option(None, "--image-size", help="WxH, for a model file that has none "
                                                                        "(OpenCV's stereo_calib sample writes none)."),
) -> None:
    """Difference of two models of one camera over the image (mrcal-style differencing)."""
    from rigcal.analysis.diff import diff_models

    check_outputs([("--plot", plot)], [a, b], overwrite)
    ma, mb = _models(a, image_size), _models(b, image_size)
    ca = _camera(ma, camera, "--camera")
    cb = None if camera_b is None else _camera(mb, camera_b, "--camera-b")
    nu, nv = parse_pair(grid, "--grid", maximum=1000)
    with exit_on_error():
        d = diff_models(ma, mb, ca, cb, _distance(distance), (nu, nv), not no_fit_rotation)
    d.names = (f"{a.name}:{d.names[0]}", f"{b.name}:{d.names[1]}")
    _print_diff(console, d)
    if plot is not None:
        try:
            from rigcal.report.figures import plot_difference  # matplotlib: only when a plot is asked for
            console.print(f"wrote {plot_difference(d, plot, overwrite=True)}")
        except OSError as e:
            raise fail(f"{plot}: {e}") from None


def crossvalidate_command(
    paths: List[Path] = typer.Argument(..., help="CalLab .pts files or folders of them."),
    distortion: Optional[str] = opt.STAGE1_DISTORTION, model: str = opt.MODEL, skew: bool = opt.SKEW,
    no_reject: bool = opt.NO_REJECT,
    reject_k: float = opt.REJECT_K, fix_principal_point: bool = opt.FIX_PRINCIPAL_POINT,
    fix_aspect_ratio: bool = opt.FIX_ASPECT_RATIO, fix: List[str] = opt.FIX,
    max_iterations: int = opt.MAX_ITERATIONS,
    distance: Optional[float] = typer.Option(None, "--distance", help="Depth of the points (default: infinity)."),
    no_fit_rotation: bool = typer.Option(False, "--no-fit-rotation", help="No implied rotation fitted."),
    grid: str = typer.Option("20x15", "--grid", help="Pixels over the image, columns x rows."),
) -> None:
    """Calibrate the even and the odd stations separately and difference the two models of each camera."""
    from rigcal.analysis.crossvalidate import crossvalidate
    from rigcal.analysis.diff import diff_models
    from rigcal.io.pts import find_pts_files, read_pts_folder
    from rigcal.pipeline.jobs import stage1_options
    from rigcal.result import ModelSet

    with exit_on_error():
        options = stage1_options(distortion, skew, not no_reject, reject_k, fix_principal_point,
                                 fix_aspect_ratio, fix, max_iterations, model)
    nu, nv = parse_pair(grid, "--grid", maximum=1000)
    if nu < 2 or nv < 2:
        raise fail(f"--grid needs at least 2x2 pixels, got {grid!r}")
    d = _distance(distance)
    with exit_on_error():
        dataset = read_pts_folder(find_pts_files(list(paths)))
    if dataset.n_stations < 2:
        raise fail(f"cross-validation needs at least 2 stations (one per half), got {dataset.n_stations}")
    with exit_on_error("a half could not be calibrated: "), console.status("calibrating the two halves..."):
        cal_a, cal_b, d0 = crossvalidate(dataset, options, 0, d, (nu, nv), not no_fit_rotation)
    console.print(f"{dataset.n_stations} stations: even half {len(dataset.stations[0::2])} "
                  f"(RMS {cal_a.rms:.4f} px), odd half {len(dataset.stations[1::2])} (RMS {cal_b.rms:.4f} px)",
                  highlight=False)
    ma, mb = ModelSet.from_calibration(cal_a, "even"), ModelSet.from_calibration(cal_b, "odd")
    for c in range(len(cal_a.cameras)):
        with exit_on_error(f"camera {cal_a.camera_names[c]}: "):
            res = d0 if c == 0 else diff_models(ma, mb, c, c, d, (nu, nv), not no_fit_rotation)
        res.names = (f"{cal_a.camera_names[c]} (even)", f"{cal_b.camera_names[c]} (odd)")
        console.rule(f"camera {cal_a.camera_names[c]}")
        _print_diff(console, res)
    if not (cal_a.solver.converged and cal_b.solver.converged):
        raise typer.Exit(EXIT_FAILED)


def compare_models_command(
    paths: List[Path] = typer.Argument(..., help="CalLab .pts files or folders of them."),
    models: str = typer.Option("callab,rational,kb4,omni", "--models",
                               help="Comma list of lens models to fit (each with its terms chosen from the "
                                    "data), e.g. "
                                    "callab,kb4,splined:12x11:200."),
    camera: str = typer.Option("0", "--camera", help="The camera compared (name or index)."),
    no_crossvalidation: bool = typer.Option(False, "--no-crossvalidation",
                                            help="Skip the even/odd cross-validation of the model check."),
    distortion: str = typer.Option("auto", "--distortion",
                                   help="auto (the default): each model's terms chosen from the data; or a comma "
                                        "list of terms, used by every model whose family has them all (the others "
                                        "choose theirs)."),
    skew: bool = opt.SKEW, fix_principal_point: bool = opt.FIX_PRINCIPAL_POINT,
    fix_aspect_ratio: bool = opt.FIX_ASPECT_RATIO, board_warp: str = opt.BOARD_WARP,
    no_reject: bool = opt.NO_REJECT, reject_k: float = opt.REJECT_K, max_iterations: int = opt.MAX_ITERATIONS,
    out: Optional[Path] = typer.Option(None, "--out", help="Write the comparison here (JSON)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out file."),
) -> None:
    """Fit several lens models to the same data: residuals, fit check, model check (omitted terms, residual
    structure, cross-validation), projection uncertainty; recommends the simplest model that passes.  The
    Stage 1 options are those of calibrate."""
    from rigcal.analysis.compare_models import compare_models
    from rigcal.calib.bundle import IntrinsicsOptions
    from rigcal.calib.stage1 import Stage1Options
    from rigcal.io.pts import find_pts_files, read_pts_folder
    from rigcal.result import write_json_atomic

    check_outputs([("--out", out)], list(paths), overwrite)
    names = [m.strip() for m in models.split(",") if m.strip()]
    with exit_on_error():
        options = Stage1Options(reject=not no_reject, reject_k=reject_k, max_iterations=max_iterations,
                                board_warp=board_warp,
                                intrinsics=IntrinsicsOptions(estimate_skew=skew, fix_principal_point=fix_principal_point,
                                                             fix_aspect_ratio=fix_aspect_ratio))
        text = distortion.strip().lower()
        terms = "auto" if text == "auto" else (() if text in ("none", "pinhole") else
                                               tuple(t for t in distortion.replace(" ", "").split(",") if t))
        dataset = read_pts_folder(find_pts_files(list(paths)))
        c = dataset.camera_names.index(camera) if camera in dataset.camera_names else None
        if c is None:
            if not camera.isdigit() or int(camera) >= dataset.n_cameras:
                raise fail(f"--camera {camera!r} is not one of the cameras ({', '.join(dataset.camera_names)})")
            c = int(camera)
        with console.status("fitting...") as status:
            result = compare_models(dataset, names, options, c, not no_crossvalidation,
                                    progress=lambda text: status.update(text), terms=terms)
    how = "terms chosen from the data" if terms == "auto" else f"terms {distortion} where the family has them"
    table = Table(title=f"Lens models of camera {dataset.camera_names[c]} ({how}; figures where the observations "
                        "are)", box=box.SIMPLE_HEAD)
    for col in ("model", "terms", "free intrinsics", "RMS [px]", "sigma [px]", "one-to-one", "proj. std [px]",
                "cross-val. [px]", "expected [px]", "decided by"):
        table.add_column(col, justify="left" if col in ("model", "terms", "decided by", "one-to-one") else "right")

    def num(x, fmt=".4f"):
        return "—" if x is None or not np.isfinite(x) else format(x, fmt)

    for f in result.fits:
        table.add_row(f.model, ",".join(f.terms) or ("none" if not f.error else "—"),
                      str(f.n_intrinsics) if not f.error or f.n_intrinsics else "—", num(f.rms_px),
                      num(f.sigma_px), "yes" if f.fit_ok else ("—" if not np.isfinite(f.sigma_px) else "NO"),
                      num(f.projection_std_px, ".3g"), num(f.crossvalidation_rms_px, ".3g"),
                      num(f.crossvalidation_predicted_px, ".3g"),
                      f.error or f.decided)
    console.print(table)
    if result.recommended is None:
        warn(f"no model recommended: {result.reason}")
    else:
        console.print(f"Recommended: {result.recommended} ({result.reason})", highlight=False)
    if out is not None:
        with exit_on_error():
            console.print(f"wrote {write_json_atomic(out, result.to_dict(), overwrite)}", highlight=False)
    if result.recommended is None:
        raise typer.Exit(EXIT_FAILED)


def register(app) -> None:
    """Add this module's commands to the Typer app: ``uncertainty``, ``diff``, ``crossvalidate``,
    ``compare-models``."""
    app.command("uncertainty")(uncertainty_command)
    app.command("diff")(diff_command)
    app.command("crossvalidate")(crossvalidate_command)
    app.command("compare-models")(compare_models_command)
