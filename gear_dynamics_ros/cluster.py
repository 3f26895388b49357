"""Batch work on Dask distributed: a LocalCluster on this machine, or an existing cluster.

Used by the studies (sweeps, Monte Carlo, calibration starts, bag archives) and by the
replay (one task per vibration channel); below both in the layers, it imports only
``model.blas`` (and Dask, when a client is opened).

    with open_client(workers=2) as client:          # LocalCluster: 2 worker processes
        results = map_ordered(client, fn, items)    # like [fn(x) for x in items]
    with open_client(scheduler="tcp://host:8786") as client: ...

``client=None`` everywhere means serial, in this process, with the same functions: a Dask
run and a serial run compute the same numbers with the same code, bit for bit, as long as
BLAS runs on one thread in both (the workers do; the programs do; test_studies_engine checks).

One BLAS thread per worker: the model's matrices are small and a worker process per core is
the parallelism (model/blas.py). A LocalCluster's worker processes are started with
OPENBLAS_NUM_THREADS, OMP_NUM_THREADS and MKL_NUM_THREADS = 1 in their environment (also
Dask's own default, ``distributed.nanny.pre-spawn-environ``), and every task calls
:func:`worker_setup` first, which limits BLAS through threadpoolctl on any worker, including
those of an external cluster started without these variables.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator


class ClusterError(ValueError):
    """A cluster that cannot be used as asked (Dask missing, a scheduler out of reach, no workers)."""


#: environment of a LocalCluster's worker processes
WORKER_ENVIRONMENT = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
_WORKER_READY = False


def worker_setup() -> None:
    """On a Dask worker, once per process: one BLAS thread. Elsewhere nothing (a library caller's
    process keeps its own BLAS settings)."""
    global _WORKER_READY
    if _WORKER_READY:
        return
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return
    from .model.blas import prefer_single_thread

    prefer_single_thread()
    _WORKER_READY = True


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise ClusterError(
            f"Dask distributed is not installed ({exc}); it comes with requirements/python.txt (bash scripts/setup.sh)"
        ) from None
    return distributed


@contextlib.contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None, serial: bool = False) -> Iterator[object | None]:
    """A Dask client: on ``scheduler`` (an existing cluster's address), else on a LocalCluster
    of ``workers`` processes (default: one per core) with one thread each. ``serial`` yields None."""
    if serial:
        yield None
        return
    distributed = _import_distributed()
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout="30s")
        except OSError as exc:
            raise ClusterError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    if n < 1:
        raise ClusterError(f"--workers {n}: needs at least 1")
    import dask

    # The workers take the config as it is when their nannies are made. Dask's default worker
    # environment sets MALLOC_TRIM_THRESHOLD_=65536, which (any value does) turns off glibc's
    # dynamic mmap threshold: every array over 128 kB is then mapped and unmapped, and every
    # temporary page-faults afresh — the replay's listening took 2.3x the CPU in a worker of
    # what it takes in one process (docs/performance.md §12). None unsets it. The statistical
    # profiler samples every thread's stack every 10 ms whatever the task: 3-6 % of a core.
    settings = {
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
        "distributed.worker.profile.enabled": False,
    }
    with dask.config.set(settings):
        cluster = distributed.LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",  # the scheduler and the workers on the loopback interface only
            dashboard_address="127.0.0.1:0",  # any free port, loopback only (8787 may be another user's)
            env=dict(WORKER_ENVIRONMENT),
            silence_logs=40,  # logging.ERROR: a study's output is its own
        )
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def _call(fn: Callable, item):
    worker_setup()
    return fn(item)


def _call_with(fn: Callable, item, common):
    worker_setup()
    return fn(item, common)


def map_ordered(client, fn: Callable, items: Iterable, common=None) -> list:
    """[fn(x) for x in items], on the cluster when ``client`` is given (results in item order).

    ``common``, if given: what every call shares (large arrays), sent to the workers once
    (``scatter(broadcast=True)``) rather than inside every task; then fn(x, common)."""
    items = list(items)
    if client is None:
        return [fn(x) for x in items] if common is None else [fn(x, common) for x in items]
    return client.gather(_submit(client, fn, items, common))


def _submit(client, fn: Callable, items: list, common=None) -> list:
    """One task per item on the cluster, fn(x) or fn(x, common) with ``common`` sent once; the futures."""
    if common is None:
        return client.map(_call, [fn] * len(items), items, pure=False)
    shared = client.scatter(common, broadcast=True, hash=False)
    return client.map(_call_with, [fn] * len(items), items, [shared] * len(items), pure=False)


def map_as_completed(client, fn: Callable, items: dict) -> Iterator[tuple[object, object]]:
    """(key, fn(item)) for every item of ``{key: item}``, each as soon as it is done."""
    if client is None:
        for key, item in items.items():
            yield key, fn(item)
        return
    distributed = _import_distributed()
    futures = {}
    for key, item in items.items():
        futures[client.submit(_call, fn, item, pure=False, key=f"gear-dynamics-{key}-{os.getpid()}-{id(items)}")] = key
    for future in distributed.as_completed(futures):
        yield futures[future], future.result()
        future.release()


def submit_each(client, fn: Callable, items: Iterable) -> list:
    """One task fn(x) per item, submitted now; their futures, in item order (give them to
    :func:`map_unordered` as its items: each of its tasks then gets that result, on the worker
    that holds it where it can)."""
    return _submit(client, fn, list(items))


def map_unordered(client, fn: Callable, items: Iterable, common=None) -> Iterator[tuple[int, object]]:
    """(i, fn(items[i])) for every item, each as soon as its task returns (the replay writes a
    channel's outputs while the others still run). The tasks are submitted at the call, before
    the first result is asked for; without ``client`` each item is computed when it is asked
    for, in item order.

    ``common`` as for :func:`map_ordered` (sent to the workers once)."""
    items = list(items)
    if client is None:
        return ((i, fn(x) if common is None else fn(x, common)) for i, x in enumerate(items))
    distributed = _import_distributed()
    futures = _submit(client, fn, items, common)
    index = {future.key: i for i, future in enumerate(futures)}

    def completed():
        for future in distributed.as_completed(futures):
            yield index[future.key], future.result()
            future.release()

    return completed()
