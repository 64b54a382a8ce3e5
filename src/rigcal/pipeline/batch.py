"""Fan-out of independent per-item work (one image, one view) over Dask distributed.

:func:`map_images` runs ``func(item)`` for every item and returns the results in input order,
whatever the number of workers and whatever order they finish in, so the output of a batch does not
depend on how it was run.  The items travel in chunks of consecutive items (about
:data:`CHUNKS_PER_WORKER` per worker), which keeps the scheduler's per-task cost small against
per-image work of a few milliseconds.

* **Default**: a :class:`distributed.LocalCluster` of worker *processes* (``n_workers`` = ``workers``
  or the number of CPUs this process may use, at most one per item; one thread each), started for
  the batch and shut down after it.
* ``scheduler="tcp://host:8786"``: the tasks go to that running Dask scheduler and its workers
  (``workers`` is then ignored).  The workers need rigcal installed and must see the same files.
* ``workers=1``, or a single item, runs in this process without a cluster (no start-up cost).

Every task on a worker first calls ``cv2.setNumThreads(1)``, so that one OpenCV-using task per core
does not oversubscribe the cores.  ``func`` should turn the errors it expects into a result that
carries the message (e.g. an image that cannot be read); whatever it raises anyway (or a worker that
dies) does not stop the batch: that item's result is a :class:`TaskFailure` with a one-line message.
Progress is a rich progress bar on stderr as results come in (``progress=False`` turns it off; so
does a stderr that is not a terminal, so that logs stay clean);
distributed's own logging is held at ERROR while the batch runs, so stderr stays clean.
"""

from __future__ import annotations

import functools
import logging
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from rigcal.errors import InputError, RigcalError


@dataclass(frozen=True)
class TaskFailure:
    """The result slot of an item whose task raised (or whose worker died): a one-line message."""

    message: str

    def __str__(self) -> str:
        return self.message


@dataclass
class BatchInfo:
    """How a batch ran: ``mode`` is ``"in-process"``, ``"local-cluster"`` or ``"scheduler"``."""

    mode: str
    workers: int
    n_items: int
    startup_s: float = 0.0      # cluster start (or connection) time
    run_s: float = 0.0          # from the first submission to the last result
    shutdown_s: float = 0.0

    @property
    def per_item_s(self) -> float:
        return self.run_s / self.n_items if self.n_items else 0.0


@dataclass
class BatchResult:
    """The results in input order and how the batch ran."""

    results: list[Any]
    info: BatchInfo = field(default_factory=lambda: BatchInfo("in-process", 1, 0))


class BatchError(RigcalError, RuntimeError):
    """The batch could not run at all (e.g. the scheduler cannot be reached); one-line message."""


#: items are sent to the workers in about this many chunks per worker: few enough that the
#: scheduler's cost per task (milliseconds on a small machine) does not dominate small items, enough
#: that the workers stay balanced when items take different times
CHUNKS_PER_WORKER = 4


#: dask settings for the workers of a local cluster (see :func:`run_batch`).  Two of distributed's
#: defaults cost image work dearly on a small machine: the statistical profiler (samples every 10 ms
#: holding the GIL: ~20 % of a worker's time) and ``MALLOC_TRIM_THRESHOLD_=65536`` in the workers'
#: environment, which makes glibc return every freed image buffer to the OS and fault it back in for
#: the next image (~40 % slower on 640x480 images).  Single-threaded BLAS stays as distributed sets it.
WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.nanny.pre-spawn-environ": {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1},
}


def available_cpus() -> int:
    """CPUs this process may run on (the affinity mask where the OS has one, else ``os.cpu_count()``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


_THREADS_LIMITED = False


def _limit_threads() -> None:
    """Make OpenCV single-threaded in this (worker) process, once."""
    global _THREADS_LIMITED
    if not _THREADS_LIMITED:
        try:
            import cv2  # OpenCV only in the processes that run image tasks
            cv2.setNumThreads(1)
        except ImportError:  # pragma: no cover - cv2 is a dependency
            pass
        _THREADS_LIMITED = True


def _run_task(func: Callable[[Any], Any], item: Any, on_worker: bool = True) -> Any:
    """Run one item: limit OpenCV's threads on a worker, turn an exception into a TaskFailure."""
    if on_worker:
        _limit_threads()
    try:
        return func(item)
    except Exception as e:  # noqa: BLE001 - the batch must survive any single item
        return TaskFailure(_one_line(e))


def _progress(enabled: bool, total: int, description: str) -> Progress:
    """A transient progress bar on stderr; off when ``enabled`` is False or stderr is not a terminal."""
    console = Console(stderr=True)
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    console=console, transient=True, disable=not (enabled and console.is_terminal))


@contextmanager
def _quiet_distributed(level: int = logging.ERROR) -> Iterator[None]:
    """Hold the ``distributed`` loggers (and tornado's) at ``level`` for the duration."""
    names = ["distributed", "tornado", "bokeh"]
    saved = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(level)
    try:
        yield
    finally:
        for n, lv in saved.items():
            logging.getLogger(n).setLevel(lv)


def _run_in_process(func: Callable[[Any], Any], items: Sequence[Any], progress: bool,
                    description: str) -> BatchResult:
    info = BatchInfo("in-process", 1, len(items))
    t0 = time.perf_counter()
    results = []
    with _progress(progress, len(items), description) as bar:
        task = bar.add_task(description, total=len(items))
        for item in items:
            results.append(_run_task(func, item, on_worker=False))
            bar.advance(task)
    info.run_s = time.perf_counter() - t0
    return BatchResult(results, info)


def _run_chunk(func: Callable[[Any], Any], chunk: Sequence[Any]) -> list[Any]:
    """Run the items of one chunk in order on one worker."""
    return [_run_task(func, item) for item in chunk]


def chunk_bounds(n_items: int, n_workers: int, per_worker: int = CHUNKS_PER_WORKER) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` splitting ``n_items`` into about ``per_worker`` chunks per worker
    (at most one item fewer in a chunk than in another)."""
    n_chunks = max(1, min(n_items, n_workers * per_worker))
    edges = [round(k * n_items / n_chunks) for k in range(n_chunks + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _gather(client: Any, func: Callable[[Any], Any], items: Sequence[Any], n_workers: int, progress: bool,
            description: str) -> list[Any]:
    """Submit the items in chunks, collect the results as they complete, return them in input order."""
    from distributed import as_completed  # Dask only when a batch runs on a cluster

    bounds = chunk_bounds(len(items), max(1, n_workers))
    futures = client.map(functools.partial(_run_chunk, func), [items[a:b] for a, b in bounds], pure=False)
    index = {f.key: k for k, f in enumerate(futures)}
    results: list[Any] = [None] * len(items)
    with _progress(progress, len(items), description) as bar:
        task = bar.add_task(description, total=len(items))
        for fut in as_completed(futures, loop=client.loop):
            a, b = bounds[index[fut.key]]
            if fut.status == "error":
                results[a:b] = [TaskFailure(_one_line(fut.exception()))] * (b - a)
            elif fut.status == "cancelled":
                results[a:b] = [TaskFailure("the task was cancelled (its worker was lost)")] * (b - a)
            else:
                results[a:b] = fut.result()
            fut.release()
            bar.advance(task, b - a)
    return results


def run_batch(func: Callable[[Any], Any], items: Sequence[Any], scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, description: str = "working") -> BatchResult:
    """:func:`map_images` that also says how the batch ran (:class:`BatchInfo`: mode, workers, times)."""
    items = list(items)
    if workers is not None and workers < 1:
        raise InputError(f"the number of workers must be at least 1, got {workers}", option="workers")
    if not items:
        return BatchResult([], BatchInfo("in-process", 0, 0))
    if scheduler is None and (workers == 1 or len(items) == 1):
        return _run_in_process(func, items, progress, description)

    # Dask only when a batch runs on a cluster: a .pts calibration never loads it
    import dask
    from distributed import Client, LocalCluster  # (as dask above)

    with _quiet_distributed():
        t0 = time.perf_counter()
        cluster = None
        try:
            if scheduler is None:
                n = min(workers or available_cpus(), len(items))
                # the workers' statistical profiler samples every 10 ms and holds the GIL while it walks
                # the stack: it cost ~20 % of each worker's time here, so local workers run without it
                with dask.config.set(WORKER_CONFIG):
                    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR)
                client = Client(cluster, set_as_default=False)
                mode = "local-cluster"
            else:
                client = Client(scheduler, timeout="10s", set_as_default=False)
                mode = "scheduler"
        except (OSError, TimeoutError, ValueError) as e:
            if cluster is not None:
                cluster.close()
            where = f"the Dask scheduler at {scheduler}" if scheduler else "a local Dask cluster"
            raise BatchError(f"cannot start or reach {where}: {_one_line(e)}") from None
        info = BatchInfo(mode, len(client.scheduler_info().get("workers", {})), len(items))
        info.startup_s = time.perf_counter() - t0
        try:
            t1 = time.perf_counter()
            results = _gather(client, func, items, info.workers, progress, description)
            info.run_s = time.perf_counter() - t1
        finally:
            t2 = time.perf_counter()
            client.close()
            if cluster is not None:
                cluster.close()
            info.shutdown_s = time.perf_counter() - t2
    return BatchResult(results, info)


def map_images(func: Callable[[Any], Any], items: Sequence[Any], scheduler: str | None = None,
               workers: int | None = None, progress: bool = True) -> list[Any]:
    """``[func(item) for item in items]``, fanned out over Dask (see the module docstring).

    Results are in input order; an item whose ``func`` raised gets a :class:`TaskFailure`.
    ``func`` and the items must be picklable (module-level functions, dataclasses, paths).
    Raises :class:`BatchError` when the cluster cannot be started or the scheduler reached.
    """
    return run_batch(func, items, scheduler, workers, progress).results
