"""mrcal's own tools on rigcal's exported models (Debian's python3-mrcal and mrcal, for /usr/bin/python3).

The exported ``.cameramodel`` carries the solve (``optimization_inputs``): mrcal reads it, finds the
stored solution at its own optimum, and computes a projection uncertainty that agrees with
``rigcal.projection_std(..., frame="boards")`` (mrcal's method); mrcal-show-projection-uncertainty and
mrcal-show-projection-diff run on the files.  A KB4 lens, which mrcal has not, is refused unless
approximated (then as a splined stereographic model mrcal projects as rigcal's KB4 does).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

import rigcal
from rigcal.data import opencv_left_right_path
from rigcal.errors import InputError
from rigcal.io.exporters import export_model, render_export
from rigcal.io.mrcal_inputs import board_grid, optimization_inputs
from rigcal.result import Calibration

SYSTEM_PYTHON = "/usr/bin/python3"


def _system_mrcal() -> bool:
    try:
        return subprocess.run([SYSTEM_PYTHON, "-c", "import mrcal"], capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


needs_mrcal = pytest.mark.skipif(not _system_mrcal(),
                                 reason="mrcal is not importable by /usr/bin/python3 (Debian package python3-mrcal)")

UNCERTAINTY_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import mrcal
    m = mrcal.cameramodel(sys.argv[1])
    q = np.array(json.loads(sys.argv[2]))
    oi = m.optimization_inputs()
    before = oi["intrinsics"].copy()
    mrcal.optimize(**oi)                               # from the stored solution: it must stay put
    v = mrcal.unproject(q, *m.intrinsics(), normalize=True)
    v = v / v[:, 2:]                                   # depth (camera z) 1
    out = {"moved": float(np.max(np.abs(oi["intrinsics"] - before) / np.maximum(np.abs(before), 1e-3)))}
    for name, d in (("near", 1000.0), ("inf", None)):
        out[name] = mrcal.projection_uncertainty(v * (d or 1.0), m, atinfinity=d is None,
                                                 what="worstdirection-stdev").tolist()
    print(json.dumps(out))
""")


@pytest.fixture(scope="module")
def stereo(cli, tmp_path_factory) -> Path:
    """The bundled stereo pairs calibrated with OpenCV's 4 coefficients (LENSMODEL_OPENCV4)."""
    d = tmp_path_factory.mktemp("mrcal_tools")
    data = opencv_left_right_path()
    r = cli("calibrate", data, "--pattern", "chessboard:9x6:30", "--camera", "left=left*.jpg", "--camera",
            "right=right*.jpg", "--distortion", "radial3,radial5,decentering2", "--out", d / "stereo.json")
    assert r.exit_code == 0, r.output
    return d / "stereo.json"


def test_the_board_grid_of_detected_targets_and_what_is_not_one():
    g = board_grid(np.array([[x * 30.0, y * 30.0, 0.0] for y in range(6) for x in range(9)]) + [15, 0, 0])
    assert (g.width, g.height, g.spacing) == (9, 6, 30.0) and list(g.origin) == [15, 0, 0]
    assert g.col[10] == 1 and g.row[10] == 1
    assert "not a plane" in board_grid(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1.0]]))
    assert "square grid" in board_grid(np.array([[0, 0, 0], [1, 0, 0], [0, 1.5, 0], [1, 1.5, 0.0]]))


def test_a_3d_target_gets_no_optimization_inputs_and_the_export_says_why(tmp_path):
    ds, _ = rigcal.simulate_scene(n_stations=8, seed=3, planar=False)
    cal = rigcal.calibrate(ds, rigcal.Stage1Options(terms=("radial3", "radial5")))
    notes: list[str] = []
    export_model(cal, "mrcal", tmp_path / "c.cameramodel", note=notes.append)
    assert any("no optimization_inputs" in n and "not a plane" in n for n in notes), notes
    assert "'optimization_inputs'" not in (tmp_path / "c.cameramodel").read_text()


def test_held_intrinsics_are_said_not_hidden(cli, stereo, tmp_path):
    data = opencv_left_right_path()
    out = tmp_path / "held.json"
    r = cli("calibrate", data, "--pattern", "chessboard:9x6:30", "--camera", "left=left*.jpg",
            "--distortion", "radial3,radial5,decentering2", "--fix-principal-point", "--out", out)
    assert r.exit_code == 0, r.output
    with pytest.raises(InputError, match="held intrinsics"):
        optimization_inputs(Calibration.load_json(out))
    r = cli("export", out, "--format", "mrcal", "--out", tmp_path / "held.cameramodel")
    assert r.exit_code == 0 and "no optimization_inputs" in r.output and "held intrinsics" in r.output
    assert "'optimization_inputs'" not in (tmp_path / "held.cameramodel").read_text()


@needs_mrcal
@pytest.mark.slow
def test_mrcal_computes_rigcals_projection_uncertainty_from_the_exported_solve(cli, stereo, tmp_path):
    cal = Calibration.load_json(stereo)
    q = np.array([[u, v] for v in (40.0, 240.0, 440.0) for u in (40.0, 320.0, 600.0)])
    for c, name in enumerate(cal.camera_names):
        path = tmp_path / f"{name}.cameramodel"
        r = cli("export", stereo, "--format", "mrcal", "--camera", name, "--out", path)
        assert r.exit_code == 0, r.output
        assert "'optimization_inputs'" in path.read_text() and f"'icam_intrinsics': {c}," in path.read_text()
        run = subprocess.run([SYSTEM_PYTHON, "-c", UNCERTAINTY_SCRIPT, str(path), json.dumps(q.tolist())],
                             capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
        got = json.loads(run.stdout)
        assert got["moved"] < 1e-6                      # rigcal's solution is mrcal's optimum
        for key, d in (("near", 1000.0), ("inf", None)):
            ours = rigcal.projection_std(cal, q, c, d, frame="boards", kind="worst")
            ratio = np.array(got[key]) / ours
            print(name, key, np.round(ratio, 3))
            assert np.all(np.abs(ratio - 1) < 0.15), (name, key, ratio)


@needs_mrcal
@pytest.mark.slow
@pytest.mark.skipif(shutil.which("mrcal-show-projection-uncertainty") is None, reason="the mrcal tools are not "
                    "installed (Debian package mrcal)")
def test_mrcals_uncertainty_and_diff_tools_run_on_the_exported_models(cli, stereo, tmp_path):
    paths = []
    for name in ("left", "right"):
        paths.append(tmp_path / f"{name}.cameramodel")
        assert cli("export", stereo, "--format", "mrcal", "--camera", name, "--out", paths[-1]).exit_code == 0
    for cmd in (["mrcal-show-projection-uncertainty", str(paths[0]), "--distance", "1000"],
                ["mrcal-show-projection-diff", str(paths[0]), str(paths[1])]):
        png = tmp_path / f"{cmd[0]}.png"
        run = subprocess.run(cmd + ["--hardcopy", str(png)], capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
        assert png.stat().st_size > 1000


def test_kb4_is_refused_for_mrcal_unless_approximated(tmp_path):
    from rigcal.simulate.wide import fisheye_camera

    cam = fisheye_camera((1280, 960), 180.0)
    ms = rigcal.result.ModelSet([cam], ["fe"], [np.eye(4)])
    with pytest.raises(InputError, match=r"kb4 lens model has no mrcal equivalent.*approximate"):
        render_export(ms, "mrcal")
    ex = render_export(ms, "mrcal", approximate=True)
    assert "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3" in ex.text
    (a,) = ex.approximations
    assert a.max_error < 0.05 and a.rms_error < 0.005


@needs_mrcal
def test_mrcal_projects_the_approximated_kb4_as_rigcal_does(tmp_path):
    from rigcal.simulate.wide import fisheye_camera

    cam = fisheye_camera((1280, 960), 180.0)
    ms = rigcal.result.ModelSet([cam], ["fe"], [np.eye(4)])
    path = tmp_path / "fe.cameramodel"
    export_model(ms, "mrcal", path, approximate=True, warn=lambda m: None)
    rays = cam.unproject(np.array([[u, v] for v in np.linspace(0, 959, 25) for u in np.linspace(0, 1279, 33)]))
    rays = rays[np.all(np.isfinite(rays), axis=1)]          # the pixels inside the image circle
    assert len(rays) > 300
    script = textwrap.dedent("""
        import json, sys
        import numpy as np, mrcal
        m = mrcal.cameramodel(sys.argv[1])
        print(json.dumps(mrcal.project(np.array(json.loads(sys.argv[2])), *m.intrinsics()).tolist()))
    """)
    run = subprocess.run([SYSTEM_PYTHON, "-c", script, str(path), json.dumps(rays.tolist())], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert np.abs(np.array(json.loads(run.stdout)) - cam.project(rays)).max() < 0.05
