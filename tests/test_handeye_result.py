"""HandEyeResult as a typed value: its JSON form round-trips exactly, it rides in a Calibration's JSON,
calibrate_handeye returns it without touching the calibration, and a malformed entry is refused clearly."""

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.cli.app import app
from rigcal.errors import InputError, RigcalError
from rigcal.geometry import invert_transform
from rigcal.handeye.calibrate import HandEyeOptions, calibrate_handeye
from rigcal.handeye.calibrate import HandEyeResult as HandEyeResultFromHandeye
from rigcal.handeye.stage3 import PositioningAccuracy as PositioningAccuracyFromStage3
from rigcal.io.par import read_par
from rigcal.pipeline.jobs import OutputPaths, T_cam0_tcp_of, run_handeye, write_outputs
from rigcal.result import Calibration, HandEyeResult, PositioningAccuracy
from rigcal.simulate import simulate_scene

FAST = Stage1Options(terms=("radial3", "radial5"), reject=False)
STAGE3_ARRAYS = ("error_vectors", "translation_error", "rotation_error_deg", "T_world_tcp_corrected",
                 "reprojection_rms_measured", "reprojection_rms_corrected")


def robot_cal(eye_to_hand=False, seed=5):
    ds, truth = simulate_scene(n_stations=10, robot=True, eye_to_hand=eye_to_hand, tcp_sigma_mm=0.5,
                               tcp_sigma_deg=0.05, grid=(8, 6), seed=seed)
    return calibrate_stage1(ds, FAST), truth


@pytest.fixture(scope="module")
def eye_in_hand():
    cal, _ = robot_cal()
    return cal, calibrate_handeye(cal, HandEyeOptions(solver="lm"))


def through_json(d):
    return json.loads(json.dumps(d, allow_nan=False))


def assert_same_result(a: HandEyeResult, b: HandEyeResult) -> None:
    """Every field equal, arrays bit for bit (the Stage 3 measured poses, recomputed, to rounding)."""
    assert isinstance(b, HandEyeResult)
    assert (a.setup, a.method, a.stations, a.names) == (b.setup, b.method, b.stations, b.names)
    np.testing.assert_array_equal(b.X, a.X)
    np.testing.assert_array_equal(b.Z, a.Z)
    assert (a.covariance is None) == (b.covariance is None)
    if a.covariance is not None:
        np.testing.assert_array_equal(b.covariance, a.covariance)
    assert b.sigma_t == a.sigma_t and b.sigma_r == a.sigma_r           # sigma_r back from degrees, exactly
    assert b.pattern_scale == a.pattern_scale and b.solver == through_json(a.solver)
    assert (b.warnings, b.implausible, b.seconds) == (a.warnings, a.implausible, a.seconds)
    assert isinstance(b.stage3, PositioningAccuracy) and b.stage3.stations == a.stage3.stations
    for name in STAGE3_ARRAYS:
        np.testing.assert_array_equal(getattr(b.stage3, name), getattr(a.stage3, name), err_msg=name)
    assert (b.stage3.sigma_t, b.stage3.sigma_r_deg) == (a.stage3.sigma_t, a.stage3.sigma_r_deg)
    np.testing.assert_allclose(b.stage3.T_world_tcp_measured, a.stage3.T_world_tcp_measured, rtol=0, atol=1e-9)
    assert b.std() == a.std()


def test_the_types_live_in_result_and_stay_importable_from_handeye():
    assert HandEyeResultFromHandeye is HandEyeResult
    assert PositioningAccuracyFromStage3 is PositioningAccuracy


def test_json_round_trip_is_exact(eye_in_hand):
    _, res = eye_in_hand
    d = through_json(res.to_dict())
    back = HandEyeResult.from_dict(d)
    assert through_json(back.to_dict()) == d
    assert_same_result(res, back)
    assert set(d) == {"setup", "method", "T_tcp_cam0", "T_world_object", "X", "Z", "stations", "parameters",
                      "covariance", "std", "sigma_t", "sigma_r_deg", "sigma_r", "ratio_per_rad", "pattern_scale", "solver",
                      "stage3", "seconds", "warnings", "implausible"}           # the documented form, no more
    assert d["X"] == "T_tcp_cam0" and d["T_tcp_cam0"] == res.X.tolist()
    assert d["stage3"]["translation_error_rms"] == res.stage3.translation_error_rms
    # the measured robot readings are not in the JSON; they come back from the corrected ones
    np.testing.assert_allclose(back.stage3.T_world_tcp_measured, res.stage3.T_world_tcp_measured,
                               rtol=0, atol=1e-12 * np.abs(res.stage3.T_world_tcp_measured).max())


def test_json_round_trip_of_eye_to_hand_and_of_a_closed_form():
    cal, _ = robot_cal(eye_to_hand=True, seed=8)
    res = calibrate_handeye(cal, HandEyeOptions(eye_to_hand=True, solver="lm"))
    d = through_json(res.to_dict())
    assert (d["X"], d["Z"]) == ("T_tcp_object", "T_world_cam0")
    back = HandEyeResult.from_dict(d)
    assert through_json(back.to_dict()) == d
    assert_same_result(res, back)
    assert back.T_cam0_tcp is None and back.T_world_cam0 is back.Z
    park = calibrate_handeye(cal, HandEyeOptions(method="park", eye_to_hand=True))
    d = through_json(park.to_dict())
    assert d["covariance"] is None and d["parameters"] == [] and d["std"] == {}
    back = HandEyeResult.from_dict(d)
    assert back.covariance is None and back.std() == {} and through_json(back.to_dict()) == d


def test_json_round_trip_with_cameras_and_pattern_scale():
    """Joint reprojection: the re-estimated camera models and the x/y pattern scale come back too."""
    cal, _ = robot_cal(seed=6)
    res = calibrate_handeye(cal, HandEyeOptions(method="reprojection", joint=True, estimate_pattern_scale=True))
    assert res.cameras and all(isinstance(c, CameraModel) for c in res.cameras)
    d = through_json(res.to_dict())
    assert d["cameras"] == [c.to_dict() for c in res.cameras] and set(d["pattern_scale"]) == {"sx", "sy", "sx_std",
                                                                                             "sy_std"}
    back = HandEyeResult.from_dict(d)
    assert through_json(back.to_dict()) == d
    assert_same_result(res, back)
    for a, b in zip(res.cameras, back.cameras):
        np.testing.assert_array_equal(b.params, a.params)
        assert (b.terms, b.width, b.height, b.name) == (a.terms, a.width, a.height, a.name)


def test_sigma_r_comes_back_bit_for_bit_and_older_files_read_it_from_degrees():
    """sigma_r is stored in radians as well as degrees: radians(degrees(x)) != x for about one x in seven."""
    rng = np.random.default_rng(3)
    base = HandEyeResult(setup="eye-in-hand", method="park", X=np.eye(4), Z=np.eye(4), stations=["a", "b", "c"])
    off = 0
    for x in 10.0 ** rng.uniform(-7, 1, 3000):
        base.sigma_t, base.sigma_r = float(x) * 123.4, float(x)
        d = through_json(base.to_dict())
        off += math.radians(d["sigma_r_deg"]) != base.sigma_r
        back = HandEyeResult.from_dict(d)
        assert back.sigma_r == base.sigma_r and through_json(back.to_dict()) == d
    assert off > 100                     # the conversion from degrees alone would have failed these
    old = {k: v for k, v in through_json(base.to_dict()).items() if k != "sigma_r"}     # a file of before
    assert HandEyeResult.from_dict(old).sigma_r == math.radians(old["sigma_r_deg"])


def test_accessors(eye_in_hand):
    _, res = eye_in_hand
    assert res.frame_names == ("T_tcp_cam0", "T_world_object") and not res.eye_to_hand
    np.testing.assert_allclose(res.T_cam0_tcp @ res.X, np.eye(4), atol=1e-12)
    assert res.T_world_cam0 is None
    assert res.converged and res.solver_converged
    assert res.sigma_r_deg == math.degrees(res.sigma_r) and res.ratio_per_rad == res.sigma_t / res.sigma_r
    std = res.std()
    assert list(std) == res.names and std["X.tx"] == math.sqrt(res.covariance[3, 3])
    flagged = copy.deepcopy(res)
    flagged.implausible = True
    assert not flagged.converged and flagged.solver_converged
    stalled = copy.deepcopy(res)
    stalled.solver["ratio_converged"] = False
    assert not stalled.converged and not stalled.solver_converged
    names = ["x"] + list(reversed(res.stations))
    idx = res.station_indices(names)
    assert [names[i] for i in idx] == res.stations
    with pytest.raises(ValueError, match=res.stations[0]):
        res.station_indices(res.stations[1:])


def test_calibrate_handeye_returns_the_result_and_leaves_the_calibration_alone(eye_in_hand):
    cal, _ = eye_in_hand
    before = json.dumps(cal.to_dict(), allow_nan=False)
    res = calibrate_handeye(cal, HandEyeOptions(solver="lm"))
    assert isinstance(res, HandEyeResult) and cal.handeye is None
    assert json.dumps(cal.to_dict(), allow_nan=False) == before


def test_run_handeye_attaches_the_result(eye_in_hand):
    cal, res = eye_in_hand
    cal = copy.deepcopy(cal)
    out = run_handeye(cal, HandEyeOptions(solver="lm"))
    assert cal.handeye is out and isinstance(out, HandEyeResult)
    np.testing.assert_allclose(out.X, res.X, rtol=0, atol=1e-9)


def test_calibration_with_a_handeye_result_round_trips_through_its_file(eye_in_hand, tmp_path):
    cal, res = eye_in_hand
    cal = copy.deepcopy(cal)
    cal.handeye = res
    back = Calibration.load_json(cal.save_json(tmp_path / "c.json"))
    assert_same_result(res, back.handeye)
    assert back.to_dict()["handeye"] == through_json(res.to_dict())
    assert json.loads((tmp_path / "c.json").read_text())["handeye"] == through_json(res.to_dict())
    # and once more: the file written from the loaded calibration is the same file
    again = back.save_json(tmp_path / "again.json")
    assert again.read_text() == (tmp_path / "c.json").read_text()


def test_result_file_written_before_warnings_existed_still_loads(eye_in_hand):
    _, res = eye_in_hand
    d = through_json(res.to_dict())
    del d["warnings"], d["implausible"]
    back = HandEyeResult.from_dict(d)
    assert back.warnings == [] and back.implausible is False and back.converged


def _calibration_dict(eye_in_hand):
    cal, res = eye_in_hand
    cal = copy.deepcopy(cal)
    cal.handeye = res
    return through_json(cal.to_dict())


def _malformed():
    """(how to spoil the handeye entry, a word of the message)."""
    def set_(path, value):
        def f(d):
            node = d
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
        return f

    def drop(path):
        def f(d):
            node = d
            for k in path[:-1]:
                node = node[k]
            del node[path[-1]]
        return f
    return [
        (lambda d: d.__setitem__("handeye", [1, 2]), "not an object"),
        (drop(["handeye", "T_tcp_cam0"]), "T_tcp_cam0"),
        (set_(["handeye", "setup"], "eye-on-head"), "setup"),
        (set_(["handeye", "X"], "T_tcp_object"), "X is"),
        (set_(["handeye", "T_world_object"], [[1, 0, 0], [0, 1, 0]]), "shape"),
        (set_(["handeye", "T_tcp_cam0"], [["a"] * 4] * 4), "not a number"),
        (set_(["handeye", "covariance"], [[1.0]]), "covariance"),
        (set_(["handeye", "sigma_t"], None), "sigma_t"),
        (set_(["handeye", "stations"], "shot0"), "stations"),
        (drop(["handeye", "stage3", "stations", 0, "error_vector"]), "error_vector"),
        (set_(["handeye", "stage3", "stations", 1, "T_world_tcp_corrected"], [[1, 2], [3]]), "T_world_tcp_corrected"),
        (set_(["handeye", "stage3", "stations", 0, "name"], "elsewhere"), "Stage 3 stations"),
        (set_(["handeye", "cameras"], [{"fx": 1}]), "cameras"),
        (set_(["handeye", "implausible"], "no"), "implausible"),
    ]


@pytest.mark.parametrize("spoil, word", _malformed())
def test_malformed_handeye_entry_is_a_clear_error(eye_in_hand, spoil, word):
    d = _calibration_dict(eye_in_hand)
    spoil(d)
    with pytest.raises(ValueError, match="hand-eye result") as info:
        Calibration.from_dict(d)
    assert isinstance(info.value, InputError) and isinstance(info.value, RigcalError)
    assert word in str(info.value) and "\n" not in str(info.value)


def test_handeye_command_names_a_malformed_handeye_entry(eye_in_hand, tmp_path):
    d = _calibration_dict(eye_in_hand)
    d["handeye"]["T_tcp_cam0"] = [[0.0] * 3] * 4
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    r = CliRunner().invoke(app, ["handeye", str(path)], catch_exceptions=False)
    assert r.exit_code == 2
    text = " ".join(r.output.split())
    assert "not a readable rigcal calibration" in text and "T_tcp_cam0" in text and "shape (4, 3)" in text


def test_null_handeye_stays_none(eye_in_hand, tmp_path):
    cal, _ = eye_in_hand
    back = Calibration.load_json(cal.save_json(tmp_path / "s1.json"))
    assert back.handeye is None and json.loads((tmp_path / "s1.json").read_text())["handeye"] is None


def test_par_writer_reads_the_typed_result(eye_in_hand, tmp_path):
    cal, res = eye_in_hand
    cal = copy.deepcopy(cal)
    assert T_cam0_tcp_of(cal) is None
    cal.handeye = res
    np.testing.assert_array_equal(T_cam0_tcp_of(cal), invert_transform(res.X))
    write_outputs(cal, OutputPaths(par=tmp_path / "c.par"))
    np.testing.assert_allclose(read_par(tmp_path / "c.par").T_cam0_tcp, invert_transform(res.X), atol=1e-9)
    e2h_cal, _ = robot_cal(eye_to_hand=True, seed=8)
    e2h_cal.handeye = calibrate_handeye(e2h_cal, HandEyeOptions(eye_to_hand=True, method="park"))
    assert T_cam0_tcp_of(e2h_cal) is None
    write_outputs(e2h_cal, OutputPaths(par=tmp_path / "e2h.par"))
    text = (tmp_path / "e2h.par").read_text()
    assert f"T_world_cam0 = {e2h_cal.handeye.Z.round(9).tolist()}" in text
    assert f"T_tcp_object = {e2h_cal.handeye.X.round(9).tolist()}" in text
    assert read_par(tmp_path / "e2h.par").T_cam0_tcp is None


def test_a_result_written_by_the_previous_rigcal_loads_as_a_typed_result(tmp_path, cli):
    """A real file of before (tests/data/README.md), not one made by deleting keys from today's output."""
    path = Path(__file__).parent / "data" / "rigcal_before_issue9_handeye.json"
    stored = json.loads(path.read_text())["handeye"]
    cal = Calibration.load_json(path)
    he = cal.handeye
    assert isinstance(he, HandEyeResult) and he.method == "optimal" and he.setup == "eye-in-hand"
    np.testing.assert_array_equal(he.X, np.array(stored["T_tcp_cam0"]))
    np.testing.assert_array_equal(he.Z, np.array(stored["T_world_object"]))
    np.testing.assert_array_equal(he.covariance, np.array(stored["covariance"]))
    assert he.sigma_r == math.radians(stored["sigma_r_deg"]) and he.sigma_t == stored["sigma_t"]
    assert he.stations == stored["stations"] == cal.station_names
    np.testing.assert_array_equal(he.stage3.translation_error,
                                  [s["translation_error"] for s in stored["stage3"]["stations"]])
    # written again, every key of before is there with the same values (plus sigma_r in radians)
    again = he.to_dict()
    assert set(stored) <= set(again) and set(again) - set(stored) == {"sigma_r"}
    for key in ("T_tcp_cam0", "T_world_object", "covariance", "std", "sigma_t", "stage3", "solver"):
        assert again[key] == stored[key], key
    # and the commands take it
    r = cli("handeye", path, "--method", "park", "--out", tmp_path / "park.json")
    assert r.exit_code == 0, r.output
    assert Calibration.load_json(tmp_path / "park.json").handeye.method == "park"
