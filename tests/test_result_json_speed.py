"""The result JSON at the speed of the solve (issue 12 e): a 1000-station calibration (about 100 000
points) is written and read back in well under a second each, every number identical to the bit."""

import time

import numpy as np
import pytest

from rigcal import simulate_scene
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.result import Calibration

pytestmark = [pytest.mark.slow, pytest.mark.timing]   # timing: run alone (make test runs them first, before the parallel part)


def _same(a: Calibration, b: Calibration) -> None:
    for x, y in ((a.observations.object_points, b.observations.object_points),
                 (a.observations.image_points, b.observations.image_points), (a.residuals, b.residuals),
                 (a.covariance.matrix, b.covariance.matrix), (a.inlier, b.inlier),
                 (np.stack(a.T_cam0_object), np.stack(b.T_cam0_object))):
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True)   # bit-identical doubles
    assert [c.params.tolist() for c in a.cameras] == [c.params.tolist() for c in b.cameras]
    assert [s.tobytes() for s in a.covariance.station_cov] == [s.tobytes() for s in b.covariance.station_cov]


def test_a_1000_station_result_is_written_and_read_in_under_0_3_s_each_exactly(tmp_path):
    data, _ = simulate_scene(n_stations=1000, grid=(12, 9), image_size=(1920, 1200), seed=5)
    cal = calibrate_stage1(data, Stage1Options(reject=False, max_iterations=2))
    path = tmp_path / "r.json"
    write, read = [], []
    for _ in range(5):
        t = time.perf_counter()
        cal.save_json(path, overwrite=True)
        write.append(time.perf_counter() - t)
        t = time.perf_counter()
        back = Calibration.load_json(path)
        read.append(time.perf_counter() - t)
    _same(cal, back)
    assert len(cal.observations) > 90_000
    assert np.median(write) < 0.3 and np.median(read) < 0.3, (write, read)
