"""Where a sweep's runs go: worker processes on this machine (the default), or an existing Dask
cluster (``--executor dask://HOST:PORT``).

Runs travel in chunks (``chunk_size``): one task carries a few dozen runs and returns their
results together, so that the parent's cost per run stays flat however long the sweep is (it
only waits on chunks, through ``as_completed``, never re-arming a waiter on every pending
run). Every run is seeded from its own index, so any executor gives the same numbers.
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterator
from urllib.parse import urlsplit

Job = tuple[int, dict]  # (index, the run's keyword arguments)
Result = tuple[int, "dict | None", "str | None"]  # (index, summary, error)

MAX_CHUNK = 32  # runs per task at most: the progress display moves at least every 32 runs
CHUNKS_PER_WORKER = 8  # at least this many tasks per worker, so the last ones do not leave cores idle
DASK_SCHEME = "dask"


class ExecutorError(Exception):
    """A malformed executor address, or one this installation cannot use (exit 2)."""


def chunk_size(runs: int, workers: int) -> int:
    return max(1, min(MAX_CHUNK, math.ceil(runs / max(1, workers * CHUNKS_PER_WORKER))))


def chunks(jobs: list[Job], size: int) -> list[list[Job]]:
    return [jobs[i:i + size] for i in range(0, len(jobs), size)]


def run_chunk(jobs: list[Job], build=None) -> list[Result]:
    """Runs in order, in this process; stops after the first that fails (the sweep stops there)."""
    from .experiment import run_one

    out = []
    for index, kwargs in jobs:
        result = run_one(index, kwargs, build)
        out.append(result)
        if result[2] is not None:
            break
    return out


def dask_address(executor: str) -> str:
    """``dask://HOST:PORT`` as the scheduler's ``tcp://HOST:PORT``; ``ExecutorError`` if malformed."""
    parts = urlsplit(executor)
    if parts.scheme != DASK_SCHEME or parts.path not in ("", "/") or parts.query or parts.fragment:
        raise ExecutorError(f"--executor '{executor[:60]}' is not process or dask://HOST:PORT")
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None or not 0 < port < 65536:
        raise ExecutorError(f"--executor '{executor[:60]}' needs a host and a port: dask://HOST:PORT")
    host = f"[{parts.hostname}]" if ":" in parts.hostname else parts.hostname
    return f"tcp://{host}:{port}"


def check_executor(executor: str | None) -> None:
    """Refuse an executor that cannot work here, before any run starts."""
    if executor in (None, "process"):
        return
    if len(executor) > 300:
        raise ExecutorError(f"--executor is {len(executor)} characters long (expected dask://HOST:PORT)")
    dask_address(executor)
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ExecutorError("--executor dask://... needs the Dask client: pip install 'hail-sdk[dask]'") from None


def local_results(jobs: list[Job], workers: int, build, initializer: Callable[[], None]) -> Iterator[list[Result]]:
    """Chunks of results as they complete, from ``workers`` processes on this machine. The caller
    closes the generator (``.close()``) to stop: busy workers are terminated then."""
    pool = ProcessPoolExecutor(max_workers=workers, initializer=initializer)
    try:
        futures = [pool.submit(run_chunk, chunk, build) for chunk in chunks(jobs, chunk_size(len(jobs), workers))]
        for fut in as_completed(futures):
            yield fut.result()
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def dask_results(jobs: list[Job], executor: str, build) -> Iterator[list[Result]]:
    """Chunks of results as they complete, from the Dask cluster at ``executor``."""
    from distributed import Client, as_completed as dask_completed

    address = dask_address(executor)
    try:
        client = Client(address, timeout="30s")
    except (OSError, TimeoutError) as exc:
        raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        slots = max(1, sum(client.nthreads().values()))
        futures = [client.submit(run_chunk, chunk, build, pure=False)
                   for chunk in chunks(jobs, chunk_size(len(jobs), slots))]
        try:
            for fut in dask_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop now: busy workers are terminated (waiting for their runs could take minutes)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # the executor has no public handle
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=5)
