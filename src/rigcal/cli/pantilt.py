"""``rigcal pantilt plan | calibrate | triangulate | simulate``: pan-tilt camera heads calibrated from a
single unknown point (seed 004; docs/pantilt.md)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich import box
from rich.table import Table

from rigcal.cli._common import EXIT_FAILED, check_outputs, check_workers, console, exit_on_error, fail, say, warn

pantilt_app = typer.Typer(no_args_is_help=True, add_completion=False,
                          help="Pan-tilt camera heads (Denavit-Hartenberg) calibrated from one unknown point.")


def _point(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise fail(f"--point must be X,Y,Z (three numbers, mm), got {text!r}")
    return vals  # type: ignore[return-value]


def _check_n(n: int) -> None:
    if n < 1:
        raise fail(f"--n must be at least 1, got {n}")


@pantilt_app.command("plan")
def plan_command(
    design: Path = typer.Option(..., "--design", help="design.toml: the head 'as designed' (docs/pantilt.md)."),
    point: Optional[str] = typer.Option(None, "--point", help="X,Y,Z of the point (mm, robot base; default: the "
                                                              "design's [point])."),
    n: int = typer.Option(60, "--n", help="Number of configurations."),
    out: Path = typer.Option(..., "--out", help="plan.csv: config,camera,x,y,z,yaw,pitch,roll,pan,tilt and the "
                                                "pixels the design expects (u_expected, v_expected)."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Random robot/PTU configurations where every camera sees the point, well spread."""
    from rigcal.io.pantilt import PLAN_COLUMNS, format_observations, read_design
    from rigcal.io.textfile import write_texts_atomic
    from rigcal.pantilt.plan import plan_configurations

    _check_n(n)
    X = _point(point) if point is not None else None
    check_outputs([("--out", out)], [design], overwrite)
    with exit_on_error():
        d = read_design(design)
        plan = plan_configurations(d, X, n, seed)
        write_texts_atomic([(out, format_observations(plan.observations, PLAN_COLUMNS))], overwrite=overwrite)
    say(f"{n} configurations chosen from {plan.kept} of {plan.draws} random draws where every camera sees the point")
    say(f"condition number of the expected Jacobian (column-scaled, identifiable parameters): {plan.condition:.3g}")
    say(f"wrote {out}")


@pantilt_app.command("calibrate")
def calibrate_command(
    obs: Path = typer.Argument(..., help="OBS.csv: config,camera,x,y,z,yaw,pitch,roll,pan,tilt,u,v [,point]."),
    design: Path = typer.Option(..., "--design", help="design.toml: the initial values 'as designed'."),
    out: Optional[Path] = typer.Option(None, "--out", help="ptu.json: the parameters, their std, the point(s)."),
    report: Optional[Path] = typer.Option(None, "--report", help="Also write the HTML report (projection-error "
                                                                 "histograms)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
) -> None:
    """Calibrate every camera's 19 parameters and the unknown point(s) in one solve."""
    from rigcal.io.pantilt import read_design, read_observations
    from rigcal.pantilt.calibrate import calibrate_pantilt
    from rigcal.result import write_json_atomic

    check_outputs([("--out", out), ("--report", report)], [obs, design], overwrite)
    with exit_on_error():
        d = read_design(design)
        o = read_observations(obs, list(d.cameras))
        cal = calibrate_pantilt(d, o)
    table = Table(box=box.SIMPLE_HEAVY, title="pan-tilt calibration (mm, degrees, px, px/mm)")
    table.add_column("parameter")
    for c in cal.cameras:
        table.add_column(c, justify="right")
    for k in next(iter(cal.cameras.values())):
        table.add_row(k, *[f"{cal.cameras[c][k]:.6g}" + (f" ± {cal.std[c][k]:.2g}" if cal.std[c].get(k) is not None
                                                           else " (held)") for c in cal.cameras])
    console.print(table)
    for label, X in cal.points.items():
        s = cal.point_std[label]
        say(f"point {label or ''}: X {X[0]:.2f} ± {s[0]:.2g}, Y {X[1]:.2f} ± {s[1]:.2g}, Z {X[2]:.2f} ± {s[2]:.2g} mm")
    say(f"{cal.solver.termination}; projection error RMS {cal.rms_px:.3g} px over {len(cal.residuals)} "
        f"observations; held: {', '.join(cal.held)}")
    with exit_on_error():
        if out is not None:
            write_json_atomic(out, cal.to_json(), overwrite)
            say(f"wrote {out}")
        if report is not None:
            from rigcal.pantilt.report import write_pantilt_report  # matplotlib: only for a report
            say(f"wrote {write_pantilt_report(cal, o.camera, report, overwrite)}")
    if not cal.solver.converged:
        raise typer.Exit(EXIT_FAILED)


@pantilt_app.command("detect")
def detect_command(
    plan: Path = typer.Argument(..., help="plan.csv of `rigcal pantilt plan` (or an OBS.csv): the configurations."),
    images: Path = typer.Argument(..., help="Folder with one subfolder per camera, images named by config number "
                                            "(000012.png)."),
    design: Path = typer.Option(..., "--design", help="design.toml (its camera names)."),
    out: Path = typer.Option(..., "--out", help="OBS.csv: the plan's rows with the detected laser spot as u, v."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local detection worker processes."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Address of a running Dask scheduler."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Find the laser spot (sub-pixel centroid) in every image of a plan; write the observations."""
    from rigcal.io.pantilt import format_observations, read_design, read_observations
    from rigcal.io.textfile import write_texts_atomic
    from rigcal.pipeline.tracking import detect_plan_spots

    check_workers(workers, scheduler)
    check_outputs([("--out", out)], [plan, images, design], overwrite)
    with exit_on_error():
        d = read_design(design)
        p = read_observations(plan, list(d.cameras), pixels=False)
        obs, problems = detect_plan_spots(p, images, scheduler, workers)
    for line in problems[:20]:
        warn(line)
    if len(problems) > 20:
        warn(f"... and {len(problems) - 20} more rows without a spot")
    if not obs.config:
        raise fail("no image gave a spot; nothing written")
    with exit_on_error():
        write_texts_atomic([(out, format_observations(obs))], overwrite=overwrite)
    say(f"the spot found in {len(obs.config)} of {len(p.config)} images; wrote {out}")


@pantilt_app.command("triangulate")
def triangulate_command(
    ptu: Path = typer.Argument(..., help="ptu.json of `rigcal pantilt calibrate`."),
    obs: Path = typer.Argument(..., help="OBS.csv of the points to measure (one config per point, 2+ cameras)."),
    out: Optional[Path] = typer.Option(None, "--out", help="points.csv: config,X,Y,Z,std_X,std_Y,std_Z."),
    pixel_sigma: Optional[float] = typer.Option(None, "--pixel-sigma", help="Pixel noise of the observations "
                                                                            "(default: the calibration's)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Triangulate one point per configuration, std from the pixel noise and the calibration's covariance."""
    from rigcal.io.pantilt import read_observations
    from rigcal.io.textfile import write_texts_atomic
    from rigcal.jsontext import parse_json
    from rigcal.pantilt.calibrate import PanTiltCalibration
    from rigcal.pantilt.triangulate import triangulate_pantilt
    from rigcal.textread import read_text

    if pixel_sigma is not None and not (pixel_sigma > 0 and math.isfinite(pixel_sigma)):
        raise fail(f"--pixel-sigma must be > 0, got {pixel_sigma!r}")
    check_outputs([("--out", out)], [ptu, obs], overwrite)
    with exit_on_error():
        cal = PanTiltCalibration.from_json(parse_json(ptu, read_text(ptu)), str(ptu))
        o = read_observations(obs, list(cal.cameras))
        pts = triangulate_pantilt(cal, o, pixel_sigma)
    std = pts.std
    lines = ["config,X,Y,Z,std_X,std_Y,std_Z"] + [
        ",".join([c] + [repr(float(v)) for v in (*pts.X[k], *std[k])]) for k, c in enumerate(pts.configs)]
    say(f"{len(pts.configs)} points; median std {float(np.median(np.linalg.norm(std, axis=1))):.3g} mm")
    if out is not None:
        with exit_on_error():
            write_texts_atomic([(out, "\n".join(lines) + "\n")], overwrite=overwrite)
        say(f"wrote {out}")
    else:
        for line in lines[:31]:
            console.print(line, highlight=False)


@pantilt_app.command("simulate")
def simulate_command(
    out: Path = typer.Argument(..., help="Folder for design.toml, OBS.csv and truth.json."),
    design: Optional[Path] = typer.Option(None, "--design", help="The head 'as designed'; when the file does not "
                                                                 "exist, a Biclops-like pair with the magnitudes "
                                                                 "of seed 004's Table I is written there."),
    n: int = typer.Option(60, "--n", help="Number of configurations."),
    noise_px: float = typer.Option(0.5, "--noise-px", help="Gaussian pixel noise (px)."),
    seed: int = typer.Option(0, "--seed", help="Random seed (truth, configurations, noise)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing files in OUT."),
) -> None:
    """A simulated head: the truth about the design, a plan, observations with noise."""
    from rigcal.io.pantilt import format_design, format_observations, read_design
    from rigcal.io.textfile import write_texts_atomic
    from rigcal.pantilt.plan import biclops_design, perturbed_truth, simulate_observations
    from rigcal.result import _dumps

    _check_n(n)
    if not (noise_px >= 0 and math.isfinite(noise_px)):
        raise fail(f"--noise-px must be >= 0, got {noise_px!r}")
    design_out = out / "design.toml"
    given = design is not None and design.exists()
    same = design is not None and design.resolve() == design_out.resolve()
    check_outputs([], [design] if given else [], overwrite, folders=[("OUT", out, True)])
    with exit_on_error():
        d = read_design(design) if given else biclops_design()
        truth = perturbed_truth(d, seed)
        X = d.point + np.random.default_rng(seed).normal(0.0, 30.0, 3)
        obs = simulate_observations(d, truth, X, n, noise_px, seed)
        # truth.json in ptu.json's layout, so that the two compare key by key
        truth_doc = {"cameras": {c: {"params": p} for c, p in truth.items()},
                     "point": {"X": float(X[0]), "Y": float(X[1]), "Z": float(X[2])},
                     "n": n, "noise_px": noise_px, "seed": seed}
        out.mkdir(parents=True, exist_ok=True)
        files = [(out / "OBS.csv", format_observations(obs)), (out / "truth.json",
                                                               _dumps(truth_doc, indent=True).decode() + "\n")]
        if not (given and same):
            files.insert(0, (design_out, format_design(d)))
        if design is not None and not given and not same:
            files.append((design, format_design(d)))
        written = write_texts_atomic(files, overwrite=overwrite)
    say(f"wrote {', '.join(str(f) for f in written)} ({n} configurations, {noise_px:g} px noise)")


def register(app: typer.Typer) -> None:
    app.add_typer(pantilt_app, name="pantilt")
