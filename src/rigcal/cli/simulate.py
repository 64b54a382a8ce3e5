"""``rigcal simulate`` (a synthetic scene with ground truth, as .pts files) and ``rigcal demo`` (the main
job on the bundled real images, :mod:`rigcal.cli.demo`)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer

from rigcal.cli._common import (
    EXIT_FAILED,
    check_outputs,
    check_project,
    check_workers,
    console,
    exit_on_error,
    fail,
    parse_pair,
)

__all__ = ["register"]


def simulate(
    out_dir: Path = typer.Argument(..., help="Folder for the .pts files and truth.json."),
    stations: int = typer.Option(20, "--stations"),
    cameras: Optional[int] = typer.Option(None, "--cameras", help="Cameras of the rig (default 1; with --track 4)."),
    distortion: str = typer.Option("radial3,radial5", "--distortion"),
    target_3d: bool = typer.Option(False, "--3d", help="A non-planar target."),
    grid: str = typer.Option("10x7", "--grid", help="Target points, columns x rows."),
    pitch: float = typer.Option(20.0, "--pitch", help="Target pitch (mm)."),
    image_size: str = typer.Option("1280x960", "--image-size"),
    sigma: float = typer.Option(0.3, "--sigma", help="Pixel noise (px, per coordinate)."),
    outliers: float = typer.Option(0.0, "--outliers", help="Fraction of points moved 10-50 px."),
    skew: float = typer.Option(0.0, "--skew", help="True skew (px)."),
    robot: bool = typer.Option(False, "--robot", help="Also write world->TCP readings (eye-in-hand)."),
    eye_to_hand: bool = typer.Option(False, "--eye-to-hand", help="With --robot: the camera is fixed and the "
                                                                  "target rides on the TCP."),
    tcp_sigma_mm: float = typer.Option(0.0, "--tcp-sigma-mm"),
    tcp_sigma_deg: float = typer.Option(0.0, "--tcp-sigma-deg"),
    seed: int = typer.Option(0, "--seed"),
    project: str = typer.Option("shot", "--project", help="File name prefix: <project><i>.pts."),
    track: bool = typer.Option(False, "--track", help="Instead: a ball on a 3-D path rendered in the cameras "
                                                      "(frames/, calibration.json, path.csv)."),
    frames: int = typer.Option(1000, "--frames", help="With --track: the number of frames."),
    path: str = typer.Option("helix", "--path", help="With --track: helix | line | scurve."),
    fps: float = typer.Option(30.0, "--fps", help="With --track: frames per second."),
    ball_diameter: float = typer.Option(10.0, "--ball-diameter", help="With --track: the ball's diameter (mm)."),
    projector: bool = typer.Option(False, "--projector", help="Instead: a camera-projector scanner (camera/ target "
                                                              "views, correspondences.csv, sphere_bar.csv, "
                                                              "scenario.toml: seed 001's Monte Carlo set-up)."),
    fisheye: Optional[float] = typer.Option(None, "--fisheye", help="Instead: one Kannala-Brandt (kb4) fisheye "
                                                                    "camera with this field of view (degrees, "
                                                                    "e.g. 180) seeing a board over it."),
    warp: Optional[str] = typer.Option(None, "--board-warp", help="The board's true warp: C1,C2 (paraboloid) or "
                                                                   "C1,..,C5 (cubic5), target units."),
    overwrite: bool = typer.Option(False, "--overwrite"),
) -> None:
    """Write a simulated scene with ground truth: .pts files plus truth.json (--track: a tracking scene)."""
    from rigcal.pipeline.jobs import parse_terms
    from rigcal.simulate import simulate_scene, write_scene

    one_camera = [flag for flag, on in (("--projector", projector), ("--fisheye", fisheye is not None),
                                        ("--board-warp", warp is not None)) if on]
    if one_camera and cameras not in (None, 1):
        raise fail(f"--cameras {cameras}: the {one_camera[0]} scene has one camera")
    if projector:
        from rigcal.montecarlo.scenario import seed_scenario_text
        from rigcal.simulate.projector import simulate_projector_scene, write_projector_scene

        check_outputs([], [], overwrite, folders=[("OUT_DIR", out_dir, True)])
        with exit_on_error():
            scene = simulate_projector_scene(n_poses=stations, pixel_sigma=sigma, seed=seed)
            written = write_projector_scene(out_dir, scene, seed_scenario_text(), overwrite)
        console.print(f"wrote {len(written)} files into {out_dir}: camera/ ({len(scene.dataset.stations)} target "
                      f"poses), correspondences.csv ({len(scene.corr_pose)} points), sphere_bar.csv, "
                      "projector_truth.json, scenario.toml")
        return
    if track:
        from rigcal.pipeline.tracking import write_track_scene

        n_cam = 4 if cameras is None else cameras          # an explicit 1 is refused by the scene
        check_outputs([], [], overwrite, folders=[("OUT_DIR", out_dir, True)])
        with exit_on_error(), console.status(f"rendering {frames} frames x {n_cam} cameras..."):
            written = write_track_scene(out_dir, n_cam, frames, path, fps, ball_diameter, seed, overwrite)
        console.print(f"wrote {written['frames']} ({n_cam} cameras x {frames} frames), {written['calibration']} and "
                      f"{written['path']}")
        return
    check_project(project)
    check_outputs([], [], overwrite, folders=[("OUT_DIR", out_dir, True)])
    warp_c = ()
    if warp is not None:
        try:
            warp_c = tuple(float(v) for v in warp.split(","))
        except ValueError:
            raise fail(f"--board-warp must be 2 or 5 numbers separated by commas, got {warp!r}") from None
        if len(warp_c) not in (2, 5) or not all(np.isfinite(warp_c)):
            raise fail(f"--board-warp must be 2 or 5 finite numbers separated by commas, got {warp!r}")
    if fisheye is not None or warp_c:
        from rigcal.simulate.wide import fisheye_camera, simulate_wide_scene

        if fisheye is not None and not 60.0 <= fisheye <= 200.0:
            raise fail(f"--fisheye must be a field of view in 60..200 degrees, got {fisheye}")
        with exit_on_error():
            if fisheye is not None:
                cam = fisheye_camera(parse_pair(image_size, "--image-size"), fisheye)
                dataset, truth = simulate_wide_scene(cam, stations, parse_pair(grid, "--grid"), pitch, sigma,
                                                     min(89.0, fisheye / 2 - 1), seed, warp_c)
            else:
                from rigcal.simulate.scene import default_camera
                cam = default_camera(np.random.default_rng(seed), parse_pair(image_size, "--image-size"),
                                     parse_terms(distortion), skew)
                half = float(np.degrees(np.arctan(0.5 * min(cam.width, cam.height) / cam.fx)))
                dataset, truth = simulate_wide_scene(cam, stations, parse_pair(grid, "--grid"), pitch, sigma,
                                                     0.9 * half, seed, warp_c)
            files = write_scene(out_dir, dataset, truth, project=project, overwrite=overwrite)
        console.print(f"wrote {len(files) - 1} station files and {files[-1]}")
        return
    with exit_on_error():
        dataset, truth = simulate_scene(
            n_stations=stations, n_cameras=1 if cameras is None else cameras, terms=parse_terms(distortion),
            planar=not target_3d,
            grid=parse_pair(grid, "--grid"), pitch=pitch, image_size=parse_pair(image_size, "--image-size"),
            pixel_sigma=sigma, outlier_fraction=outliers, robot=robot, tcp_sigma_mm=tcp_sigma_mm,
            tcp_sigma_deg=tcp_sigma_deg, skew=skew, seed=seed, eye_to_hand=eye_to_hand)
        files = write_scene(out_dir, dataset, truth, project=project, overwrite=overwrite)
        extra = [files[-1]]
        if truth.cameras[0].model == "callab":      # Tsai's sensor data, for rigcal compare-methods --sensor
            from rigcal.io.textfile import write_text_atomic
            from rigcal.simulate.scene import sensor_toml_text
            extra.append(write_text_atomic(out_dir / "sensor.toml", sensor_toml_text(truth.cameras[0]), overwrite))
    console.print(f"wrote {len(files) - 1} station files and {', '.join(map(str, extra))}")


def demo(
    out_dir: Path = typer.Option(Path("demo-output"), "--out-dir", help="Where the demo writes its files."),
    simulated: bool = typer.Option(False, "--simulated", help="Run the simulated demo (ground truth) instead."),
    seed: int = typer.Option(1, "--seed", help="Seed of the simulated demo."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Detection worker processes (1 = in this process)."),
) -> None:
    """Detect and calibrate the bundled stereo images against published references (--simulated: a
    simulated stereo rig against its ground truth)."""

    check_workers(workers)
    from rigcal.cli.demo import run_demo, run_simulated_demo
    with exit_on_error(code=EXIT_FAILED):
        code = run_simulated_demo(out_dir, seed, console) if simulated else run_demo(out_dir, console, workers)
    raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    """Add ``rigcal simulate`` and ``rigcal demo`` to the Typer app."""
    app.command("simulate")(simulate)
    app.command("demo")(demo)
