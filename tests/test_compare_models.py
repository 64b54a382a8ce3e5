"""compare-models and the fit check (issue 17, deliver 4): a fold inside the image is found, a good model
passes, and on fisheye data the comparison recommends a fisheye model over the pinhole one."""

import json

import numpy as np
import pytest

from rigcal.analysis.compare_models import compare_models
from rigcal.analysis.fit_check import check_invertible
from rigcal.calib.stage1 import Stage1Options
from rigcal.camera import CameraModel
from rigcal.simulate.scene import write_scene
from rigcal.simulate.wide import fisheye_camera, simulate_wide_scene


def test_the_fit_check_finds_a_fold_inside_the_image_and_passes_a_good_model():
    good = CameraModel(1280, 960, 1000.0, 1000.0, 639.5, 479.5, 0.0, ("radial3",), {"k1": -0.1})
    assert check_invertible(good).ok and check_invertible(good).folded_fraction == 0.0
    # r_d = r (1 - 0.5 r^2 + 0.1 r^4) turns back at r = 1 (slope zero): half way to the corner
    folded = CameraModel(1280, 960, 500.0, 500.0, 639.5, 479.5, 0.0, ("radial3", "radial5"), {"k1": -0.5, "k2": 0.1})
    check = check_invertible(folded, np.array([[100.0, 100.0], [1200.0, 900.0], [640.0, 480.0]]))
    assert not check.ok and check.invertible_fraction < 0.9
    assert "not one-to-one where the observations are" in check.warnings("c")[0]
    fish = fisheye_camera()
    assert check_invertible(fish, np.array([[640.0, 512.0]])).ok


def test_compare_models_recommends_a_fisheye_model_for_fisheye_data():
    ds, _ = simulate_wide_scene(fisheye_camera(), n_stations=12, seed=5)
    result = compare_models(ds, ["callab", "kb4", "omni"], Stage1Options(reject=False), crossvalidation=False)
    fits = {f.model: f for f in result.fits}
    assert fits["callab"].sigma_px > 1.5 * fits["kb4"].sigma_px
    assert result.recommended == "kb4" and fits["kb4"].n_intrinsics < fits["omni"].n_intrinsics
    assert json.loads(json.dumps(result.to_dict()))["recommended"] == "kb4"


def test_compare_models_command_writes_the_table_and_json(tmp_path, rigcal_process):
    ds, truth = simulate_wide_scene(fisheye_camera(), n_stations=10, seed=6)
    write_scene(tmp_path / "scene", ds, truth)
    out = tmp_path / "cmp.json"
    r = rigcal_process("compare-models", tmp_path / "scene", "--models", "callab,kb4", "--no-crossvalidation",
                       "--out", out)
    assert r.returncode == 0, r.stderr
    assert "Recommended: kb4" in r.stdout
    d = json.loads(out.read_text())
    assert [m["model"] for m in d["models"]] == ["callab", "kb4"] and d["recommended"] == "kb4"
    bad = rigcal_process("compare-models", tmp_path / "scene", "--models", "fisheye")
    assert bad.returncode == 2 and "camera model 'fisheye' is not one rigcal knows" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("spec,message", [("splined:12x", "splined:NXxNY:FOV"), ("splined:2x9:200", "nx must be")])
def test_bad_splined_specs_are_refused(spec, message):
    from rigcal.errors import InputError
    with pytest.raises(InputError, match=message):
        CameraModel(640, 480, 300.0, 300.0, 320.0, 240.0, model=spec)
