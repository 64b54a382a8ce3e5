"""Fan-out over Dask (rigcal.pipeline.batch): input order whatever the workers, errors as results, clean stderr."""

from __future__ import annotations

import os
import random
import time

import pytest

from rigcal.pipeline.batch import BatchError, TaskFailure, map_images, run_batch


def slow_square(x: int) -> int:
    """Finish in a scrambled order: later items are often quicker."""
    time.sleep(random.Random(x).uniform(0.0, 0.03))
    if x == 5:
        raise RuntimeError("item five\nis broken")
    return x * x


def worker_state(_: int) -> tuple[int, int]:
    import cv2
    return cv2.getNumThreads(), os.getpid()


ITEMS = list(range(12))
EXPECTED = [x * x for x in ITEMS]


def check(results: list) -> None:
    assert len(results) == len(ITEMS)
    failure = results[5]
    assert isinstance(failure, TaskFailure)
    assert failure.message == "RuntimeError: item five is broken"
    assert [r for i, r in enumerate(results) if i != 5] == [e for i, e in enumerate(EXPECTED) if i != 5]


def test_in_process_keeps_order_and_turns_exceptions_into_failures():
    result = run_batch(slow_square, ITEMS, workers=1, progress=False)
    check(result.results)
    assert result.info.mode == "in-process" and result.info.startup_s == 0.0


def test_single_item_runs_in_process():
    result = run_batch(slow_square, [3], progress=False)
    assert result.results == [9] and result.info.mode == "in-process"


def test_empty_and_bad_worker_count():
    assert map_images(slow_square, []) == []
    with pytest.raises(ValueError, match="at least 1"):
        map_images(slow_square, ITEMS, workers=0)


@pytest.mark.slow
def test_two_local_workers_give_the_same_results_and_stderr_stays_clean(capfd):
    result = run_batch(slow_square, ITEMS, workers=2, progress=True)
    check(result.results)
    assert result.results == run_batch(slow_square, ITEMS, workers=1, progress=False).results
    assert result.info.mode == "local-cluster" and result.info.workers == 2
    assert result.info.startup_s > 0
    err = capfd.readouterr().err
    assert "WARNING" not in err and "Traceback" not in err and "distributed" not in err, err


@pytest.mark.slow
def test_a_running_scheduler_and_single_threaded_opencv_on_workers():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster:
        result = run_batch(slow_square, ITEMS, scheduler=cluster.scheduler_address, progress=False)
        check(result.results)
        assert result.info.mode == "scheduler" and result.info.workers == 2
        states = map_images(worker_state, list(range(6)), scheduler=cluster.scheduler_address, progress=False)
    assert {threads for threads, _ in states} == {1}


def test_unreachable_scheduler_is_one_line():
    with pytest.raises(BatchError) as e:
        map_images(slow_square, ITEMS, scheduler="nonsense://nowhere")
    assert "nonsense://nowhere" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("n, workers", [(1, 4), (7, 2), (12, 2), (208, 2), (5, 16)])
def test_chunks_cover_the_items_in_order(n, workers):
    from rigcal.pipeline.batch import chunk_bounds

    bounds = chunk_bounds(n, workers)
    assert bounds[0][0] == 0 and bounds[-1][1] == n
    assert all(b == c for (_, b), (c, _) in zip(bounds[:-1], bounds[1:]))
    sizes = [b - a for a, b in bounds]
    assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
    assert len(bounds) == min(n, 4 * workers)
