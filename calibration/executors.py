"""Where an ensemble's members run: a local pool of worker processes, or a Dask cluster.

Both run ``fn(*args)`` for each job of ``jobs`` ({index: args}) and call
``done(index, result, error)`` in this process as each job finishes, in the
order they finish (``error`` is the exception that ended a job whose worker
failed it, else None), after ``started(workers)`` once they know how many
workers they have. ``fn`` must be a module-level function, so that worker
processes import it by name.

- :class:`LocalPool`: a :class:`concurrent.futures.ProcessPoolExecutor`
  whose processes are started with "spawn" (a forked child inherits the
  parent's JAX threads and runtime, which fork does not copy safely), kept
  open across the ensembles of one calibration, so that each worker imports
  JAX once and keeps in memory what it compiled. :func:`run_local` runs one
  set of jobs on a pool of its own.
- :func:`run_dask`: a ``dask.distributed`` cluster, given by a scheduler's
  address, a cluster object or a ``Client``. Dask is imported only here,
  so the local pool needs no Dask installed.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Mapping

__all__ = ["cores", "LocalPool", "run_local", "run_dask"]

Done = Callable[[int, object, "BaseException | None"], None]


def cores() -> int:
    """The cores this process may run on: the local pool's default size."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _result(future):
    try:
        return future.result(), None
    except Exception as err:
        return None, err


class LocalPool:
    """``workers`` processes of this machine, started on the first jobs and kept until :meth:`close`
    (or the end of a ``with`` block); a closed pool starts new processes when it is given jobs again.
    A pool whose process died (killed, out of memory) fails the jobs it held and is replaced on the
    next call; Ctrl-C cancels what has not started and closes the pool."""

    def __init__(self, workers: int):
        if not (isinstance(workers, int) and workers >= 1):
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        self.workers = workers
        self._pool: "ProcessPoolExecutor | None" = None

    def __enter__(self) -> "LocalPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def run(self, fn, jobs: Mapping[int, tuple], done: Done, started: Callable[[int], None]) -> None:
        """Run the jobs on the pool's processes (see the module docstring)."""
        started(min(self.workers, len(jobs)))
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"))
        pool = self._pool
        futures = {pool.submit(fn, *args): i for i, args in jobs.items()}
        try:
            for future in as_completed(futures):
                done(futures[future], *_result(future))
        except BaseException:
            # Ctrl-C: what has not started never will; what runs finishes or is interrupted with us.
            pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
            raise
        if any(isinstance(f.exception(), BrokenProcessPool) for f in futures):
            pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None


def run_local(fn, jobs: Mapping[int, tuple], done: Done, started: Callable[[int], None], *, workers: int) -> None:
    """Run the jobs on ``workers`` processes of this machine started for them alone (see the module docstring)."""
    with LocalPool(workers) as pool:
        pool.run(fn, jobs, done, started)


def run_dask(fn, jobs: Mapping[int, tuple], done: Done, started: Callable[[int], None], *, scheduler) -> None:
    """Run the jobs on a Dask cluster: ``scheduler`` is an address ('tcp://HOST:PORT'), a
    cluster (``LocalCluster``, a dask-jobqueue ``SLURMCluster``) or a ``Client``."""
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as completed
    except ImportError as err:
        raise ImportError(f"a Dask cluster needs dask.distributed ({err}): pip install 'jaxdraw[cluster]'") from None

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        started(max(1, sum(client.nthreads().values())))
        # pure=False: a job is a run with side effects (its folder), never a value to share.
        futures = {client.submit(fn, *args, pure=False): i for i, args in jobs.items()}
        for future in completed(futures):
            done(futures[future], *_result(future))
    finally:
        if client is not scheduler:
            client.close()
