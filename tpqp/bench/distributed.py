"""``tpqp bench --workers N`` / ``--scheduler ADDRESS``: campaign units on Dask.

The unit of work is one (scenario, seed, option set): every backend of it in
lockstep inside one worker process (:func:`tpqp.bench.runner.run_unit`), so
the interleaved timing stays fair. Workers return their rows and trace
arrays; only the driver writes ``results.csv`` / ``results.json`` /
``traces/``, merging units as they finish (at most every
:data:`WRITE_EVERY` seconds, or 20 times the last write's duration once the
files grow, and always at the end or on an interruption),
so an interrupted campaign is resumed by running the same command again.

A worker that dies mid-unit loses nothing: the scheduler runs its unit again
on another worker (Dask's ``allowed-failures`` retries), and rows are merged
by key, so none is duplicated. A unit whose every attempt killed its worker
(``KilledWorker``, e.g. a solver that crashes the process) is recorded as
error rows; any other failure of the cluster (e.g. workers that cannot import
tpqp) ends the campaign with a one-line error, the finished units saved.

Needs the ``dist`` extra (``pip install 'tpqp[dist]'``); nothing here is
imported by ``import tpqp`` or by an in-process ``tpqp bench``.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..exceptions import TpqpError

__all__ = ["WRITE_EVERY", "connect", "run_units", "unit_task"]

#: seconds between two writes of the results files while units finish
WRITE_EVERY = 2.0

_BLAS_PINNED: set[str] = set()


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise TpqpError("--workers and --scheduler need Dask: pip install 'tpqp[dist]'") from None
    return distributed


def unit_task(
    scenario: str, seed: int, wanted: Sequence[tuple[str, str, str, Mapping[str, Any]]],
    settings: Mapping[str, Any], backends: Sequence[str],
) -> dict[str, Any]:  # fmt: skip
    """Run one unit on a worker: BLAS pinned to one thread, then the lockstep run.

    Args:
        scenario: scenario name, as in :func:`tpqp.bench.runner.run_unit`.
        seed: the unit's seed, as in ``run_unit``.
        wanted: ``(label, profile label, backend, options)`` per run, as in ``run_unit``.
        settings: its keyword arguments (profile, steps, sample_every, warmup).
        backends: every backend of the campaign (their BLAS pools are pinned).

    Returns:
        ``{"rows": [...], "traces": {name: arrays}, "run_s": seconds}``: the
        rows as a list (keys are tuples), and the unit's wall time inside the
        worker, which the driver uses to measure the scheduling overhead.
    """
    from .environment import pin_blas_threads
    from .runner import run_unit

    start = time.perf_counter()
    missing = [b for b in backends if b not in _BLAS_PINNED]
    if missing:
        pin_blas_threads(1, backends=backends)
        _BLAS_PINNED.update(backends)
    rows, traces = run_unit(scenario, seed, wanted, **settings)
    return {"rows": list(rows.values()), "traces": traces,
            "run_s": time.perf_counter() - start}  # fmt: skip


#: environment of local workers: BLAS and OpenMP pools of one thread from the start
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _probe(address: str, timeout: float) -> None:
    """Ask ``address`` for its identity, giving up after ``timeout`` seconds.

    ``distributed.Client`` waits forever on a peer that accepts the TCP
    connection and never answers; this bounded request runs first. It runs in
    its own thread and event loop, so it also works under a running loop.

    Raises:
        TimeoutError: no answer within ``timeout``.
        OSError: the connection failed, or the peer is not a Dask scheduler.
    """
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from distributed.comm import connect as comm_connect

    async def ask() -> Any:
        comm = await comm_connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded() -> Any:
        return await asyncio.wait_for(ask(), timeout)

    with ThreadPoolExecutor(1) as pool:
        answer = pool.submit(asyncio.run, bounded()).result()
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise OSError(f"the peer is not a Dask scheduler: {str(answer)[:80]}")


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Dask's own logging of failed connection attempts off, for one-line errors."""
    import logging

    loggers = [logging.getLogger(name) for name in ("distributed", "tornado")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)


def connect(
    workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0
) -> tuple[Any, Any]:
    """A Dask client: on a new local cluster, or on the scheduler at ``scheduler``.

    Args:
        workers: worker processes of a local cluster (one thread each).
        scheduler: address of a running scheduler, e.g. ``tcp://host:8786``.
        timeout: seconds to wait for the scheduler and for a first worker.

    Returns:
        ``(client, cluster)``; ``cluster`` is None for an external scheduler.

    Raises:
        TpqpError: nothing answers at ``scheduler`` within ``timeout``, or it
            has no worker within ``timeout``, or Dask is not installed.
    """
    distributed = _import_distributed()
    import dask

    if (workers is None) == (scheduler is None):
        raise TpqpError("give either workers or scheduler")
    cluster = None
    with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout}s"}), _quiet():
        if scheduler is not None:
            try:
                _probe(scheduler, timeout)
                client = distributed.Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError, ValueError) as exc:
                raise TpqpError(
                    f"no Dask scheduler answered at {scheduler!r} within {timeout:g} s "
                    f"({type(exc).__name__}); start one with: dask scheduler"
                ) from None
        else:
            if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
                raise TpqpError(f"workers must be a positive integer, got {workers!r}")
            cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True,
                dashboard_address=None, env=WORKER_ENV,
            )  # fmt: skip
            client = distributed.Client(cluster)
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        client.close()
        raise TpqpError(
            f"the Dask scheduler at {scheduler!r} has no worker after {timeout:g} s "
            f"({type(exc).__name__}); start some with: dask worker {scheduler} --nthreads 1"
        ) from None
    return client, cluster


def run_units(
    todo: Sequence[tuple[str, int, list[tuple[str, str, str, dict[str, Any]]]]],
    settings: Mapping[str, Any],
    *,
    out: Path,
    existing: dict[tuple[str, str, str, int], dict[str, Any]],
    environment: dict[str, Any],
    threads: dict[str, Any],
    workers: int | None = None,
    scheduler: str | None = None,
    timeout: float = 10.0,
    progress: Callable[[int, int, str], None] | None = None,
    backends: Sequence[str] = (),
    client: Any = None,
) -> dict[str, float]:
    """Run the campaign's units on Dask and merge their rows into ``existing`` and ``out``.

    Args:
        todo: ``(scenario, seed, wanted)`` units (see :func:`~tpqp.bench.runner.run_unit`).
        settings: keyword arguments of ``run_unit``.
        out: output directory; results files and traces are written here.
        existing: rows by key, updated in place as units finish.
        environment: the driver's environment record for ``results.json``.
        threads: the driver's thread-pool record for ``results.json``.
        workers: worker processes of a local cluster, see :func:`connect`.
        scheduler: address of a running scheduler, see :func:`connect`.
        timeout: seconds to wait for the scheduler and a first worker, see :func:`connect`.
        progress: ``progress(units done, units, label)`` per finished unit.
        backends: the campaign's backends (pinned on the workers).
        client: an existing Dask client to use instead of :func:`connect`.

    Returns:
        ``{"units", "wall_s", "run_s"}``: units finished, the driver's wall
        time, and the sum of the units' run times inside the workers.

    Raises:
        TpqpError: see :func:`connect`.
        KeyboardInterrupt: after writing every finished unit (resumable).
    """
    from .runner import error_row, merge_unit, save_traces, write_rows

    distributed = _import_distributed()
    cluster = None
    own = client is None
    if own:
        client, cluster = connect(workers, scheduler, timeout)
    start = time.perf_counter()
    run_s = 0.0
    finished = 0
    dirty = False
    last_write = time.monotonic()
    interval = WRITE_EVERY
    futures: dict[Any, tuple[str, int, list]] = {}
    try:
        for scenario, seed, wanted in todo:
            labels = "+".join(label for label, *_ in wanted)
            key = f"tpqp-unit-{scenario}-{seed}-{labels}-{time.time_ns()}"
            future = client.submit(
                unit_task, scenario, seed, wanted, dict(settings), list(backends),
                key=key, pure=False,
            )  # fmt: skip
            futures[future] = (scenario, seed, wanted)
        for future in distributed.as_completed(futures):
            scenario, seed, wanted = futures.pop(future)
            try:
                result = future.result()
            except distributed.KilledWorker as exc:  # the unit kills every worker it runs on
                message = f"unit failed: every worker that ran it died (KilledWorker: {exc})"
                rows = {
                    (scenario, label, plabel, seed): error_row(
                        scenario, label, plabel, seed, message
                    )
                    for label, plabel, *_ in wanted
                }
                result = {"rows": list(rows.values()), "traces": {}, "run_s": math.nan}
            except Exception as exc:  # the cluster, not the backends (run_unit catches theirs)
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                raise TpqpError(
                    f"unit {scenario} seed {seed} failed on the cluster: {type(exc).__name__}: "
                    f"{first} (do the scheduler and workers run this tpqp and Python?); "
                    "finished units are saved, run again to resume"
                ) from None
            new_rows = {(r["scenario"], r["backend"], r["profile"], int(r["seed"])): r
                        for r in result["rows"]}  # fmt: skip
            save_traces(out, result["traces"])
            merge_unit(existing, new_rows)
            run_s += result["run_s"] if math.isfinite(result["run_s"]) else 0.0
            finished += 1
            dirty = True
            if time.monotonic() - last_write >= interval:
                began = time.monotonic()
                write_rows(out, list(existing.values()), environment, threads)
                dirty, last_write = False, time.monotonic()
                # the files are rewritten whole: keep that under 5 % of the driver's time
                interval = max(WRITE_EVERY, 20 * (last_write - began))
            if progress is not None:
                progress(finished, len(todo), f"{scenario} seed {seed}")
    finally:
        if dirty:
            write_rows(out, list(existing.values()), environment, threads)
        if futures:
            client.cancel(list(futures))
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return {"units": finished, "wall_s": time.perf_counter() - start, "run_s": run_s}
