"""Fan-out of independent per-item work (one image, one view) over Dask distributed.

:func:`map_images` runs ``func(item)`` for every item and returns the results in input order,
whatever the number of workers and whatever order they finish in, so the output of a batch does not
depend on how it was run.  The items travel in chunks of consecutive items (about
:data:`CHUNKS_PER_WORKER` per worker), which keeps the scheduler's per-task cost small against
per-image work of a few milliseconds.

* **Default** (``workers`` and ``scheduler`` None): decided by the work.  The batch starts in this
  process; after each item (from the second on: the first one pays the imports) the work left is
  estimated from the measured time per item, scaled by the file size of the items that name a
  ``path`` (the image tasks), else per item.  A local cluster is started for the rest only when the
  estimated saving of its workers, ``left * (1 - 1 / (n * CLUSTER_EFFICIENCY))``, exceeds
  :data:`CLUSTER_STARTUP_S`; so a small batch (a few dozen images) never pays a cluster's start-up
  and a large one runs on every core.  :class:`BatchInfo` records the mode and why (``reason``).
* ``workers=N`` (N > 1): a :class:`distributed.LocalCluster` of N worker *processes* (at most one
  per item; one thread each), started for the batch and shut down after it.  With
  ``this_process_works=True`` (the Monte Carlo) the N workers are this process and a cluster of N - 1
  (:func:`_run_shared`): CPU-bound items whose set-up this process has paid already.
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

A local cluster has no dashboard unless ``dashboard=True``; its scheduler's HTTP server (which
distributed starts anyway) then listens on a free port, so that a busy port 8787 gives no warning.
With ``dashboard=True`` a local cluster is started whatever the size of the batch (the dashboard only
exists on a cluster), preferably on port 8787, and its address is printed on stderr and kept in
``BatchInfo.dashboard``; the dashboard's pages need the ``bokeh`` package.
"""

from __future__ import annotations

import functools
import importlib.util
import logging
import os
import threading
import time
import warnings
from collections import deque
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
    """How a batch ran: ``mode`` is ``"in-process"``, ``"local-cluster"`` or ``"scheduler"``, and
    ``reason`` why (``"small batch"``, ``"large batch"``, ``"2 workers asked"``, ...)."""

    mode: str
    workers: int
    n_items: int
    startup_s: float = 0.0      # cluster start (or connection) time
    run_s: float = 0.0          # from the first item (or submission) to the last result
    shutdown_s: float = 0.0
    reason: str = ""
    estimate_s: float | None = None     # the default's estimate of the whole batch's work in one process
    in_process_items: int = 0           # items run in this process (all of them unless a cluster took over)
    dashboard: str | None = None        # the dashboard's address when one was asked for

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

#: what a local cluster costs before it pays back, in seconds: its start (0.7-0.8 s measured on a
#: 2-core machine), the workers' imports of OpenCV and rigcal (0.1-0.3 s) and its shut-down (0.15 s),
#: with a margin for a cold start (a first run after boot measured several times that)
CLUSTER_STARTUP_S = 2.0
#: the speed-up of n local workers over one process is about ``n * CLUSTER_EFFICIENCY``
#: (benchmarks/bench_detect.py: 1.8-2.0 on 2 cores)
CLUSTER_EFFICIENCY = 0.9
#: how long a batch that this process has finished alone waits for a local cluster still starting
#: before it returns (the start-up thread is then left to end on its own)
CLUSTER_START_TIMEOUT_S = 60.0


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
                    description: str, reason: str = "") -> BatchResult:
    info = BatchInfo("in-process", 1, len(items), reason=reason, in_process_items=len(items))
    t0 = time.perf_counter()
    results = []
    with _progress(progress, len(items), description) as bar:
        task = bar.add_task(description, total=len(items))
        for item in items:
            results.append(_run_task(func, item, on_worker=False))
            bar.advance(task)
    info.run_s = time.perf_counter() - t0
    return BatchResult(results, info)


def cluster_saving_s(left_s: float, n_workers: int, startup_s: float = CLUSTER_STARTUP_S,
                     efficiency: float = CLUSTER_EFFICIENCY) -> float:
    """Seconds a local cluster of ``n_workers`` saves on ``left_s`` seconds of one process's work, its
    start-up paid (negative: it does not pay)."""
    if n_workers < 2:
        return -startup_s
    return left_s * (1.0 - 1.0 / (n_workers * efficiency)) - startup_s


def _item_weights(items: Sequence[Any]) -> list[float]:
    """The relative cost of each item: the size of the file an item names (``item.path``), so that a
    batch of large images is estimated as such; 1 per item when an item names no readable file."""
    sizes = []
    for item in items:
        path = getattr(item, "path", None)
        try:
            size = os.stat(path).st_size if path is not None else 0
        except (OSError, TypeError, ValueError):
            size = 0
        if size <= 0:
            return [1.0] * len(items)
        sizes.append(float(size))
    return sizes


def estimate_left_s(times: Sequence[float], weights: Sequence[float]) -> float:
    """The seconds the items after ``len(times)`` will take in this process, from the measured
    ``times`` of the first items (the very first left out when there are more: it pays the imports)
    and each item's weight (:func:`_item_weights`)."""
    k = len(times)
    if k == 0:
        return 0.0
    first = 1 if k > 1 else 0
    per_weight = sum(times[first:]) / max(sum(weights[first:k]), 1e-300)
    return per_weight * sum(weights[k:])


def _run_default(func: Callable[[Any], Any], items: Sequence[Any], progress: bool, description: str,
                 startup_s: float | None = None) -> tuple[BatchResult, int]:
    """The default: run in this process until the work left would pay for a local cluster.

    Returns the results of the items run here and how many of the items are done (all of them unless
    a cluster should take the rest; ``info.reason``/``estimate_s`` say why)."""
    startup_s = CLUSTER_STARTUP_S if startup_s is None else startup_s
    cpus = available_cpus()
    weights = _item_weights(items)
    info = BatchInfo("in-process", 1, len(items), reason="small batch")
    if cpus < 2:
        info.reason = "1 CPU"
    times: list[float] = []
    results: list[Any] = []
    # running sums for estimate_left_s (the first item left out): constant work per item
    t_sum = w_sum = 0.0
    w_left = sum(weights)
    t0 = time.perf_counter()
    with _progress(progress, len(items), description) as bar:
        task = bar.add_task(description, total=len(items))
        for k, item in enumerate(items):
            if cpus >= 2 and k >= 2:
                left = t_sum / max(w_sum, 1e-300) * w_left          # = estimate_left_s(times, weights)
                if cluster_saving_s(left, min(cpus, len(items) - k), startup_s) > 0:
                    info.reason = "large batch"
                    info.estimate_s = sum(times) + left
                    break
            t = time.perf_counter()
            results.append(_run_task(func, item, on_worker=False))
            times.append(time.perf_counter() - t)
            w_left -= weights[k]
            if k >= 1:
                t_sum, w_sum = t_sum + times[-1], w_sum + weights[k]
            bar.advance(task)
    info.run_s = time.perf_counter() - t0
    info.in_process_items = len(results)
    if info.estimate_s is None:
        info.estimate_s = sum(times)
    return BatchResult(results, info), len(results)


def _run_chunk(func: Callable[[Any], Any], chunk: Sequence[Any]) -> list[Any]:
    """Run the items of one chunk in order on one worker."""
    return [_run_task(func, item) for item in chunk]


def chunk_bounds(n_items: int, n_workers: int, per_worker: int = CHUNKS_PER_WORKER) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` splitting ``n_items`` into about ``per_worker`` chunks per worker
    (at most one item fewer in a chunk than in another)."""
    n_chunks = max(1, min(n_items, n_workers * per_worker))
    edges = [round(k * n_items / n_chunks) for k in range(n_chunks + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _take_chunk(fut: Any, results: list[Any], a: int, b: int) -> None:
    """A finished chunk future's results into ``results[a:b]`` (a failure per item when it failed or was
    cancelled), then the future released."""
    if fut.status == "error":
        results[a:b] = [TaskFailure(_one_line(fut.exception()))] * (b - a)
    elif fut.status == "cancelled":
        results[a:b] = [TaskFailure("the task was cancelled (its worker was lost)")] * (b - a)
    else:
        results[a:b] = fut.result()
    fut.release()


def _gather(client: Any, func: Callable[[Any], Any], items: Sequence[Any], n_workers: int, progress: bool,
            description: str, done: int = 0, per_worker: int = CHUNKS_PER_WORKER) -> list[Any]:
    """Submit the items in chunks, collect the results as they complete, return them in input order
    (``done``: items of the batch already run elsewhere, for the progress bar)."""
    from distributed import as_completed  # Dask only when a batch runs on a cluster

    bounds = chunk_bounds(len(items), max(1, n_workers), per_worker)
    futures = client.map(functools.partial(_run_chunk, func), [items[a:b] for a, b in bounds], pure=False)
    index = {f.key: k for k, f in enumerate(futures)}
    results: list[Any] = [None] * len(items)
    with _progress(progress, done + len(items), description) as bar:
        task = bar.add_task(description, total=done + len(items), completed=done)
        for fut in as_completed(futures, loop=client.loop):
            a, b = bounds[index[fut.key]]
            _take_chunk(fut, results, a, b)
            bar.advance(task, b - a)
    return results


#: the dashboard's preferred address (distributed's usual port; another free one when it is taken)
DASHBOARD_ADDRESS = ":8787"
#: the scheduler's HTTP server without a dashboard: a free port on the loopback, never a clash
NO_DASHBOARD_ADDRESS = "127.0.0.1:0"


def _local_cluster(n_workers: int, dashboard: bool) -> Any:
    """A LocalCluster of ``n_workers`` single-threaded worker processes (see the module docstring)."""
    import dask  # Dask only when a batch runs on a cluster: a .pts calibration never loads it
    from distributed import LocalCluster  # (as dask above)

    # distributed starts the scheduler's HTTP server even without a dashboard, on port 8787 unless
    # told otherwise (and warns when that port is taken): without a dashboard it gets a free port
    http = {} if dashboard else {"scheduler_kwargs": {"dashboard": False, "dashboard_address": NO_DASHBOARD_ADDRESS}}
    # the workers' statistical profiler samples every 10 ms and holds the GIL while it walks
    # the stack: it cost ~20 % of each worker's time here, so local workers run without it
    with dask.config.set(WORKER_CONFIG), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                            dashboard_address=DASHBOARD_ADDRESS if dashboard else None,
                            # CRITICAL: a worker's heartbeat that meets the scheduler closing at the end of a
                            # batch logs an ERROR on stderr (a shutdown race, harmless); a task's own failure
                            # comes back as its TaskFailure, a lost worker as the batch's error
                            silence_logs=logging.CRITICAL, **http)


def _show_dashboard(client: Any) -> str | None:
    """The dashboard's address, printed on stderr (with a note when bokeh is missing)."""
    link = getattr(client, "dashboard_link", None)
    if not link:
        return None
    note = "" if importlib.util.find_spec("bokeh") else " (its pages need the bokeh package: pip install bokeh)"
    Console(stderr=True, highlight=False, soft_wrap=True).print(f"Dask dashboard: {link}{note}")
    return str(link)


def _run_shared(func: Callable[[Any], Any], items: Sequence[Any], n_workers: int, progress: bool,
                description: str, done: int = 0, per_worker: int = CHUNKS_PER_WORKER) -> BatchResult:
    """The items on ``n_workers`` processes of which this is one: a local cluster of ``n_workers - 1``
    worker processes is started in a thread while this process works through the chunks from the front;
    once it is up, the cluster is kept fed with chunks from the back (two per worker in flight), so the
    two ends meet wherever the speeds put them.  This process has the imports and caches already
    (e.g. the Monte Carlo scene); a worker process that would have to pay them again is saved.  When
    the cluster cannot start, this process does everything (``info.reason`` says so)."""
    bounds = chunk_bounds(len(items), max(1, n_workers), per_worker)
    queue = deque(range(len(bounds)))
    results: list[Any] = [None] * len(items)
    info = BatchInfo("local-cluster", n_workers, len(items))
    up: dict[str, Any] = {}

    def start() -> None:
        t = time.perf_counter()
        try:
            from distributed import Client  # Dask only when a batch runs on a cluster

            cluster = _local_cluster(n_workers - 1, False)
            try:
                client = Client(cluster, set_as_default=False)
            except Exception:
                cluster.close()                  # no orphan worker processes
                raise
            up["cluster"], up["client"] = cluster, client
        except Exception as e:  # noqa: BLE001 - without a cluster this process does the batch alone
            up["error"] = _one_line(e)
        up["startup_s"] = time.perf_counter() - t

    starter = threading.Thread(target=start, name="rigcal-cluster-start", daemon=True)
    in_flight: dict[Any, int] = {}
    here = 0
    t0 = time.perf_counter()
    with _quiet_distributed(), _progress(progress, done + len(items), description) as bar:
        task = bar.add_task(description, total=done + len(items), completed=done)
        if n_workers > 1:
            starter.start()

        completed: list[Any] = []        # distributed.as_completed over the submitted futures

        def harvest(block: bool) -> None:
            if block:
                # the next future to finish that is still in flight (those harvested by done() are
                # yielded again by the iterator and skipped)
                for fut in completed[0]:
                    if fut in in_flight:
                        break
            for fut in [f for f in in_flight if f.done()]:
                a, b = bounds[in_flight.pop(fut)]
                _take_chunk(fut, results, a, b)
                bar.advance(task, b - a)

        try:
            while queue or in_flight:
                client = up.get("client")
                if client is not None:
                    if not completed:
                        from distributed import as_completed  # Dask only when a batch runs on a cluster

                        completed.append(as_completed(loop=client.loop))
                    if in_flight:
                        harvest(block=not queue)
                    while queue and len(in_flight) < 2 * (n_workers - 1):
                        k = queue.pop()
                        a, b = bounds[k]
                        fut = client.submit(functools.partial(_run_chunk, func), items[a:b], pure=False)
                        in_flight[fut] = k
                        completed[0].add(fut)
                if queue:
                    a, b = bounds[queue.popleft()]
                    results[a:b] = [_run_task(func, item, on_worker=False) for item in items[a:b]]
                    here += b - a
                    bar.advance(task, b - a)
        finally:
            t2 = time.perf_counter()
            if starter.is_alive():
                starter.join(timeout=CLUSTER_START_TIMEOUT_S)   # a hung start-up is left to its thread
            for key in ("client", "cluster"):
                if key in up:
                    up[key].close()
            info.shutdown_s = time.perf_counter() - t2
    info.run_s = t2 - t0
    info.startup_s = float(up.get("startup_s", 0.0))
    info.in_process_items = here
    if "error" in up:
        info.mode, info.workers = "in-process", 1
        info.reason = f"the local cluster did not start ({up['error']})"
    elif here == len(items):
        info.mode, info.workers = "in-process", 1
        info.reason = "this process did every chunk before the local cluster could take one"
    return BatchResult(results, info)


def run_batch(func: Callable[[Any], Any], items: Sequence[Any], scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, description: str = "working",
              dashboard: bool = False, chunks_per_worker: int = CHUNKS_PER_WORKER,
              this_process_works: bool = False) -> BatchResult:
    """:func:`map_images` that also says how the batch ran (:class:`BatchInfo`: mode, why, workers, times).

    ``chunks_per_worker``: how finely a cluster's share is cut (more: a better balance at the end of the
    batch for long items, at a task's cost each).  ``this_process_works``: a local cluster of N workers
    is this process and N - 1 worker processes (:func:`_run_shared`), for CPU-bound items whose set-up
    this process has already paid; not with a scheduler or a dashboard."""
    items = list(items)
    if workers is not None and workers < 1:
        raise InputError(f"the number of workers must be at least 1, got {workers}", option="workers")
    if not items:
        return BatchResult([], BatchInfo("in-process", 0, 0))
    done: list[Any] = []
    first: BatchInfo | None = None
    if scheduler is None and not dashboard:
        if workers == 1:
            return _run_in_process(func, items, progress, description, reason="1 worker asked")
        if len(items) == 1:
            return _run_in_process(func, items, progress, description, reason="a single item")
        if workers is None:
            head, k = _run_default(func, items, progress, description)
            if k == len(items):
                return head
            done, first = head.results, head.info

    rest = items[len(done):]
    if this_process_works and scheduler is None and not dashboard:
        n = min(workers or available_cpus(), len(rest) + 1)
        if first is not None:
            reason = first.reason
        else:
            reason = f"{workers} workers asked"
        shared = _run_shared(func, rest, n, progress, description, len(done), chunks_per_worker)
        if shared.info.mode == "local-cluster":
            shared.info.reason = f"{reason} (this process and {n - 1} worker process(es))"
        else:
            shared.info.reason = f"{reason}, but {shared.info.reason}"
        if first is not None:
            shared.info.estimate_s = first.estimate_s
            shared.info.in_process_items += len(done)
            shared.info.run_s += first.run_s
        shared.info.n_items = len(items)
        return BatchResult(done + shared.results, shared.info)

    from distributed import Client  # Dask only when a batch runs on a cluster: a .pts calibration never loads it

    with _quiet_distributed():
        t0 = time.perf_counter()
        cluster = None
        try:
            if scheduler is None:
                cluster = _local_cluster(min(workers or available_cpus(), len(rest)), dashboard)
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
        if first is not None:
            info.reason, info.estimate_s, info.in_process_items = first.reason, first.estimate_s, len(done)
        elif dashboard:
            info.reason = "dashboard asked"
        elif workers is not None and scheduler is None:
            info.reason = f"{workers} workers asked"
        if dashboard:
            info.dashboard = _show_dashboard(client)
        try:
            t1 = time.perf_counter()
            results = done + _gather(client, func, rest, info.workers, progress, description, len(done),
                                     chunks_per_worker)
            info.run_s = time.perf_counter() - t1 + (first.run_s if first is not None else 0.0)
        finally:
            t2 = time.perf_counter()
            client.close()
            if cluster is not None:
                cluster.close()
            info.shutdown_s = time.perf_counter() - t2
    return BatchResult(results, info)


def map_images(func: Callable[[Any], Any], items: Sequence[Any], scheduler: str | None = None,
               workers: int | None = None, progress: bool = True, dashboard: bool = False) -> list[Any]:
    """``[func(item) for item in items]``, fanned out over Dask (see the module docstring).

    Results are in input order; an item whose ``func`` raised gets a :class:`TaskFailure`.
    ``func`` and the items must be picklable (module-level functions, dataclasses, paths).
    Raises :class:`BatchError` when the cluster cannot be started or the scheduler reached.
    """
    return run_batch(func, items, scheduler, workers, progress, dashboard=dashboard).results
