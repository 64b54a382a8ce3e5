"""Property-based fuzzing of every reader (issue 11, point 7): whatever bytes a file holds, reading it
gives a result or a :class:`rigcal.errors.RigcalError` (one line naming the file), never another
exception. Valid files of each format are mutated (bytes flipped, cut, repeated, spliced with
hostile snippets). ``make test`` runs a short budget; ``make fuzz`` runs it for minutes
(``RIGCAL_FUZZ_EXAMPLES`` examples per reader, ``RIGCAL_FUZZ_SECONDS`` of deadline-free search)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rigcal import simulate_scene
from rigcal.calib.stage1 import calibrate_stage1
from rigcal.errors import RigcalError
from rigcal.io.exporters import export_model
from rigcal.io.importers import load_models
from rigcal.io.measurements import read_correspondences, read_sphere_points
from rigcal.io.pantilt import read_design, read_observations
from rigcal.io.par import read_par, write_par
from rigcal.io.poses import read_poses
from rigcal.io.pts import read_pts
from rigcal.jsontext import parse_json
from rigcal.montecarlo.scenario import read_scenario
from rigcal.pantilt.calibrate import PanTiltCalibration
from rigcal.pipeline.jobs import OutputPaths, write_outputs
from rigcal.result import Calibration, ModelSet
from rigcal.simulate import write_scene
from rigcal.textread import read_text

EXAMPLES = int(os.environ.get("RIGCAL_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize="RIGCAL_FUZZ_EXAMPLES" not in os.environ,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large])

HOSTILE = [b"\x00", b"\xff\xfe", b"\xef\xbb\xbf", b"[" * 200, b"{" * 200, b"&a [*a]", b"*a", b"!!python/object:os.system",
           b"1e400", b"-0", b"nan", b"inf", b"9" * 400, b"\x0c", b"\x02", b"\r", b"\n" * 50, b"# id 99999999999999999999",
           b"[/b]", b"%YAML:1.0\n", b"---\n", b": :", b"\t", "é".encode(), b"\xc3"]


@pytest.fixture(scope="module")
def samples() -> dict[str, bytes]:
    """One valid file of every format rigcal reads, as bytes."""
    out: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        data, truth = simulate_scene(n_stations=4, n_cameras=2, seed=3)
        files = write_scene(d / "sim", data, truth)
        out["shot0.pts"] = Path(files[0]).read_bytes()
        cal = calibrate_stage1(data)
        cal.save_json(d / "r.json")
        out["r.json"] = (d / "r.json").read_bytes()
        models = ModelSet.from_calibration(cal)
        for fmt, name in (("opencv", "cam.yml"), ("opencv-json", "cam.json"), ("kalibr", "camchain.yaml"),
                          ("ros", "left.yaml"), ("mrcal", "left.cameramodel")):
            try:
                written = export_model(models, fmt, d / name)
            except RigcalError:
                continue
            for p in (written if isinstance(written, list) else [written]):
                out[Path(p).name] = Path(p).read_bytes()
        write_par(d / "rig.par", cal.cameras, cal.T_cam_cam0[1])
        out["rig.par"] = (d / "rig.par").read_bytes()
        write_outputs(cal, OutputPaths(matlab=d / "cal.m"))
        out["cal.m"] = (d / "cal.m").read_bytes()
        out["0.yaml"] = b"x: 0.71\ny: 0.003\nz: 0.4\nqx: 0.0\nqy: 0.0\nqz: 0.0\nqw: 1.0\n"
        (d / "poses.csv").write_text("station,x,y,z,rx,ry,rz\n" + "".join(
            f"shot{i},{i},{2 * i},{3 * i},0.1,0.2,0.3\n" for i in range(4)), encoding="utf-8")
        out["poses.csv"] = (d / "poses.csv").read_bytes()
        # the readers of issues 14-16: a result with inverse models, the pan-tilt files, a Monte Carlo
        # scenario, camera-projector correspondences, sphere points
        cal.cameras = [c.fit_inverse_model() for c in cal.cameras]
        cal.save_json(d / "inv.json")
        out["inv.json"] = (d / "inv.json").read_bytes()
        from rigcal.io.pantilt import format_design, format_observations
        from rigcal.montecarlo.scenario import seed_scenario_text
        from rigcal.pantilt.calibrate import calibrate_pantilt
        from rigcal.pantilt.plan import biclops_design, perturbed_truth, simulate_observations
        from rigcal.result import _dumps
        design = biclops_design()
        obs = simulate_observations(design, perturbed_truth(design, 1), design.point, 30, 0.5, 1)
        out["design.toml"] = format_design(design).encode()
        out["OBS.csv"] = format_observations(obs).encode()
        out["ptu.json"] = _dumps(calibrate_pantilt(design, obs).to_json(), indent=True)
        out["scenario.toml"] = seed_scenario_text().encode()
        out["corr.csv"] = b"pose,cam_u,cam_v,proj_u,proj_v\nshot0,100.5,200.25,30,40\nshot1,101,201,31,41\n"
        out["spheres.csv"] = b"sphere,X,Y,Z\na,1,2,3\na,1.5,2,3\nb,10,2,3\n"
    return out


def _mutate(data: bytes, ops: list[tuple[int, int, int, int]]) -> bytes:
    b = bytearray(data)
    for kind, pos, length, pick in ops:
        if not b:
            b = bytearray(HOSTILE[pick % len(HOSTILE)])
            continue
        i = pos % len(b)
        if kind == 0:                                   # flip a byte
            b[i] ^= 1 << (pick % 8)
        elif kind == 1:                                 # cut
            del b[i:i + 1 + length % 64]
        elif kind == 2:                                 # repeat a slice
            b[i:i] = b[i:i + 1 + length % 64] * (1 + pick % 4)
        elif kind == 3:                                 # splice a hostile snippet
            b[i:i] = HOSTILE[pick % len(HOSTILE)]
        else:                                           # truncate
            del b[i:]
    return bytes(b)


OPS = st.lists(st.tuples(st.integers(0, 4), st.integers(0, 1 << 20), st.integers(0, 255), st.integers(0, 255)),
               min_size=1, max_size=8)


def _read(name: str, path: Path) -> None:
    if name.endswith(".pts"):
        read_pts(path)
    elif name.endswith(".par"):
        read_par(path)
        load_models(path)
    elif name == "poses.csv":
        read_poses(path)
    elif name == "0.yaml":                              # one file of a ROS-industrial pose folder
        read_poses(path.parent)
    elif name in ("r.json", "inv.json"):
        Calibration.load_json(path)
        load_models(path)
    elif name == "design.toml":
        read_design(path)
    elif name == "OBS.csv":
        read_observations(path, ["left", "right"])
    elif name == "ptu.json":
        PanTiltCalibration.from_json(parse_json(path, read_text(path)), str(path))
    elif name == "scenario.toml":
        read_scenario(path)
    elif name == "corr.csv":
        read_correspondences(path)
    elif name == "spheres.csv":
        read_sphere_points(path)
    else:
        load_models(path)


@pytest.mark.parametrize("name", ["shot0.pts", "r.json", "cam.yml", "cam.json", "camchain.yaml", "left.yaml",
                                  "left.cameramodel", "rig.par", "cal.m", "poses.csv", "0.yaml", "inv.json",
                                  "design.toml", "OBS.csv", "ptu.json", "scenario.toml", "corr.csv", "spheres.csv"])
def test_mutated_files_give_a_result_or_a_rigcal_error(name, samples, tmp_path):
    if name not in samples:
        pytest.skip(f"no sample {name} (its exporter refused this model)")
    path = tmp_path / name

    @FUZZ
    @given(ops=OPS)
    def check(ops):
        path.write_bytes(_mutate(samples[name], ops))
        try:
            _read(name, path)
        except RigcalError as e:
            assert "\n" not in str(e), str(e)

    check()
