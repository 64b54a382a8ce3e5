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


# --------------------------------------------------------------------------------------------
# the default: in this process for a small batch, a local cluster only when it pays
# --------------------------------------------------------------------------------------------

def sleepy(x: int) -> int:
    time.sleep(0.4)
    return -x


def test_the_decision_rule():
    from rigcal.pipeline.batch import CLUSTER_STARTUP_S, cluster_saving_s, estimate_left_s

    assert cluster_saving_s(0.1, 2) < 0                       # 20 small images: ~0.1 s of work
    assert cluster_saving_s(CLUSTER_STARTUP_S, 16) < 0        # never pays below its own start-up
    assert cluster_saving_s(60.0, 2) > 20                     # a large batch: about half of it saved
    assert cluster_saving_s(1e6, 1) < 0                       # one CPU: never
    # the first item pays the imports and is left out; the rest scale by weight (file size)
    assert estimate_left_s([1.0, 0.1, 0.1], [1.0] * 10) == pytest.approx(0.7)
    assert estimate_left_s([0.1, 0.1], [1.0, 1.0, 4.0, 4.0]) == pytest.approx(0.8)
    assert estimate_left_s([0.5], [1.0, 1.0, 1.0]) == pytest.approx(1.0)


def test_item_weights_are_the_file_sizes_of_the_tasks(tmp_path):
    from dataclasses import dataclass
    from pathlib import Path

    from rigcal.pipeline.batch import _item_weights

    @dataclass
    class Task:
        path: Path

    (tmp_path / "a.png").write_bytes(b"x" * 100)
    (tmp_path / "b.png").write_bytes(b"x" * 300)
    assert _item_weights([Task(tmp_path / "a.png"), Task(tmp_path / "b.png")]) == [100.0, 300.0]
    assert _item_weights([Task(tmp_path / "a.png"), Task(tmp_path / "missing.png")]) == [1.0, 1.0]
    assert _item_weights([1, 2, 3]) == [1.0, 1.0, 1.0]


def test_a_small_batch_runs_in_this_process_by_default():
    result = run_batch(slow_square, ITEMS, progress=False)
    check(result.results)
    info = result.info
    assert info.mode == "in-process" and info.reason == "small batch" and info.workers == 1
    assert info.in_process_items == len(ITEMS) and info.startup_s == 0.0 and info.dashboard is None
    assert 0 < info.estimate_s < 1


@pytest.mark.slow
def test_explicit_workers_are_respected_whatever_the_size():
    from rigcal.pipeline.batch import _run_default

    # the default would want a cluster for this batch (16 x 0.4 s); one worker asked stays here ...
    head, done = _run_default(sleepy, list(range(16)), progress=False, description="x", startup_s=0.5)
    assert done == 2 and head.results == [0, -1] and head.info.reason == "large batch"
    assert head.info.estimate_s == pytest.approx(16 * 0.4, rel=0.3)
    result = run_batch(slow_square, ITEMS * 20, workers=1, progress=False)
    assert result.info.mode == "in-process" and result.info.reason == "1 worker asked"


def test_the_batch_line_says_where_and_why():
    from rigcal.pipeline.batch import BatchInfo
    from rigcal.report.detection import batch_line

    assert batch_line(BatchInfo("in-process", 1, 20, run_s=1.9, reason="small batch")) == \
        "20 images in 1.90 s in this process (small batch)"
    line = batch_line(BatchInfo("local-cluster", 2, 900, startup_s=0.8, run_s=2.6, reason="large batch"))
    assert line == "900 images in 2.60 s on 2 workers (local Dask cluster, started in 0.80 s; large batch)"


@pytest.mark.slow
def test_a_large_batch_starts_a_cluster_by_default_and_keeps_the_order(capfd):
    from rigcal.pipeline.batch import available_cpus

    if available_cpus() < 2:
        pytest.skip("one CPU: the default never starts a cluster")
    items = list(range(16))                 # ~6 s of work in one process: a 2-worker cluster pays
    result = run_batch(sleepy, items, progress=False)
    assert result.results == [-x for x in items]
    info = result.info
    assert info.mode == "local-cluster" and info.reason == "large batch" and info.workers >= 2
    assert info.in_process_items == 2 and info.dashboard is None
    err = capfd.readouterr().err
    assert "WARNING" not in err and "Traceback" not in err and "distributed" not in err, err


@pytest.mark.slow
def test_the_local_cluster_has_no_dashboard_and_a_busy_port_8787_gives_no_warning(capfd, recwarn):
    import socket

    from rigcal.pipeline.batch import _local_cluster

    busy = socket.socket()
    try:
        busy.bind(("127.0.0.1", 8787))
        busy.listen(1)
    except OSError:
        pass                                # taken already: the same test
    try:
        with _local_cluster(1, dashboard=False) as cluster:
            assert cluster.scheduler.http_server.port != 8787
            assert cluster.scheduler_spec["options"]["dashboard"] is False
        result = run_batch(slow_square, ITEMS, workers=2, progress=False)
        check(result.results)
        assert result.info.dashboard is None and result.info.reason == "2 workers asked"
        err = capfd.readouterr().err
        assert "8787" not in err and "already in use" not in err and "Traceback" not in err, err

        result = run_batch(slow_square, ITEMS, progress=False, dashboard=True)    # asked: a cluster
        check(result.results)
        assert result.info.mode == "local-cluster" and result.info.reason == "dashboard asked"
        assert result.info.dashboard.startswith("http://")
        err = capfd.readouterr().err
        assert err.strip() == f"Dask dashboard: {result.info.dashboard}" or \
            err.startswith(f"Dask dashboard: {result.info.dashboard} ("), err
        assert "already in use" not in err
        assert not [w for w in recwarn if "already in use" in str(w.message)]     # (pytest holds warnings)
    finally:
        busy.close()


def test_this_process_works_beside_a_cluster_and_the_order_and_failures_hold(capfd):
    # items of up to 30 ms (about 2 s in all): this process starts on them while the one-worker cluster
    # comes up (about 1 s), and the cluster takes the rest from the back
    items = list(range(12)) * 12
    result = run_batch(slow_square, items, workers=2, progress=False, this_process_works=True,
                       chunks_per_worker=6)
    assert len(result.results) == len(items)
    for k, (x, r) in enumerate(zip(items, result.results)):
        if x == 5:
            assert isinstance(r, TaskFailure) and r.message == "RuntimeError: item five is broken"
        else:
            assert r == x * x, k
    info = result.info
    assert info.mode == "local-cluster" and info.workers == 2 and info.n_items == len(items)
    assert 0 < info.in_process_items < len(items)
    assert "this process and 1 worker process" in info.reason
    assert capfd.readouterr().err == ""


def test_this_process_does_the_batch_alone_when_the_cluster_cannot_start(monkeypatch):
    import rigcal.pipeline.batch as batch

    def refuse(n_workers, dashboard):
        raise OSError("no ports left")

    monkeypatch.setattr(batch, "_local_cluster", refuse)
    result = run_batch(slow_square, ITEMS, workers=2, progress=False, this_process_works=True)
    check(result.results)
    assert result.info.mode == "in-process" and result.info.in_process_items == len(ITEMS)
    assert "did not start (OSError: no ports left)" in result.info.reason
