"""Parallel evaluation of independent tasks: in-process, local worker processes, or Dask.

The learning loop (:mod:`primo.analysis.learning.loop`) hands a batch of independent tasks — one
goal
simulation each — to an :class:`Evaluator` and receives ``(index, result)`` pairs *as they
complete*; it puts them back into batch order itself, so results never depend on the backend,
the number of workers or the completion order.

Backends (:func:`make_evaluator`):

- :class:`InProcessEvaluator` (``workers=1``): runs the tasks one after the other in this
  process (no pickling, easiest to debug).
- :class:`ProcessPoolEvaluator` (``workers > 1``): a ``concurrent.futures.ProcessPoolExecutor``
  with the ``"spawn"`` start method (a forked child would inherit Drake's and OpenBLAS' threads
  and locks). ``OPENBLAS_NUM_THREADS=1`` is put into ``os.environ`` while the pool lives, so
  every spawned worker has it *before* it imports numpy (spawned children inherit the parent's
  environment at start; the pool starts workers lazily, on demand); the worker initializer
  checks it.
- :class:`DaskEvaluator` (``scheduler="tcp://host:port"`` or an existing
  ``distributed.Client``): tasks go to the workers of a running Dask distributed cluster. The
  scheduler must be reachable within ``connect_timeout`` and have at least one worker, otherwise
  :class:`SchedulerUnreachableError` is raised before any task is submitted. Workers started by
  a Dask nanny (``dask worker``, ``LocalCluster(processes=True)``) get
  ``OPENBLAS_NUM_THREADS=1`` from Dask's default ``distributed.nanny.pre-spawn-environ``; a
  cluster started otherwise must set it in the workers' environment itself (the evaluator
  warns when a worker reports another value). Workers must be able to import this project
  (``pip install -e .`` or ``PYTHONPATH``). :func:`local_cluster` starts a ``LocalCluster``
  with one single-threaded worker process per worker (tests, benchmarks).

Tasks are ``(function, args)`` with a module-level (picklable by reference) function and
picklable arguments; Drake objects never cross process boundaries — workers rebuild what
they need from the arguments.
"""

from __future__ import annotations

import concurrent.futures
import logging
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from primo.systems.core.errors import ConfigError, PrimoError

_BLAS_ENV = "OPENBLAS_NUM_THREADS"
logger = logging.getLogger(__name__)

Task = tuple  # the positional arguments of one call of the evaluator's function


class SchedulerUnreachableError(PrimoError, ConnectionError):
    """The Dask scheduler at ``address`` cannot be reached (or has no workers)."""

    def __init__(self, address: str, detail: str):
        self.address = address
        super().__init__(f"Dask scheduler {address!r} cannot be used: {detail}")


def worker_initializer() -> None:
    """Initializer of local worker processes: one BLAS thread per worker.

    The variable only takes effect if it is set before numpy is imported; the pool sets it in
    the parent's environment before spawning, this keeps it set for anything the worker
    starts itself and logs if a worker ended up without it.
    """
    if os.environ.get(_BLAS_ENV) != "1":
        logger.warning("worker %d started without %s=1", os.getpid(), _BLAS_ENV)
    os.environ[_BLAS_ENV] = "1"


def blas_threads_setting() -> str | None:
    """The worker's ``OPENBLAS_NUM_THREADS`` value (run on Dask workers to check it)."""
    return os.environ.get(_BLAS_ENV)


class Evaluator:
    """Runs ``function(*task)`` for a batch of tasks and yields results as they complete.

    Use as a context manager (or call :meth:`close`).
    """

    #: number of tasks that run at the same time
    n_workers: int = 1
    #: short description for logs and summaries (e.g. ``"process pool (2 workers)"``)
    description: str = ""

    def imap_unordered(
        self, function: Callable, tasks: Sequence[Task]
    ) -> Iterator[tuple[int, Any]]:
        """Yields ``(index into tasks, function(*tasks[index]))`` in completion order.

        An exception raised by a task is re-raised here (the remaining tasks are cancelled).
        """
        raise NotImplementedError

    def close(self) -> None:
        """Releases the workers (idempotent)."""

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class InProcessEvaluator(Evaluator):
    """Runs every task in this process, in order."""

    n_workers = 1
    description = "in-process (1 worker)"

    def imap_unordered(self, function, tasks):
        """Yields ``(index, function(*task))`` in task order."""
        for index, task in enumerate(tasks):
            yield index, function(*task)


@contextmanager
def _blas_env_for_children():
    previous = os.environ.get(_BLAS_ENV)
    os.environ[_BLAS_ENV] = "1"
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(_BLAS_ENV, None)
        else:
            os.environ[_BLAS_ENV] = previous


class ProcessPoolEvaluator(Evaluator):
    """Local worker processes (``spawn`` or ``forkserver``), one BLAS thread each.

    Args:
        workers: number of worker processes (≥ 1).
        start_method: ``"spawn"`` (default) or ``"forkserver"``.
        preload: with ``"forkserver"``, modules the server imports once: workers fork from it
            with them imported (a spawned worker imports Drake and the scenarios itself,
            ≈ 2.8 s). See :func:`StartForkserver` to start it early.

    Raises:
        ConfigError: ``workers < 1`` or an unsupported start method.
    """

    def __init__(self, workers: int, *, start_method: str = "spawn", preload: Sequence[str] = ()):
        if int(workers) < 1:
            raise ConfigError(f"workers must be ≥ 1, got {workers!r}", key="workers", value=workers)
        if start_method not in ("spawn", "forkserver"):
            raise ConfigError(
                f"start_method must be 'spawn' or 'forkserver', got {start_method!r}",
                key="start_method",
                value=start_method,
            )
        self.n_workers = int(workers)
        self.description = f"process pool ({self.n_workers} workers, {start_method})"
        self._env = _blas_env_for_children()
        self._env.__enter__()  # kept while the pool may start workers, restored in close()
        if start_method == "forkserver" and preload:
            StartForkserver(preload)
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=self.n_workers,
            mp_context=multiprocessing.get_context(start_method),
            initializer=worker_initializer,
        )

    def imap_unordered(self, function, tasks):
        """Yields ``(index, result)`` as the worker processes finish them."""
        futures = {self._pool.submit(function, *task): index for index, task in enumerate(tasks)}
        try:
            for future in concurrent.futures.as_completed(futures):
                yield futures[future], future.result()
        finally:
            for future in futures:
                future.cancel()

    def close(self):
        """Shuts the pool down (cancelling queued tasks) and restores the environment."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
            self._env.__exit__(None, None, None)


class DaskEvaluator(Evaluator):
    """Tasks on a Dask distributed cluster.

    Args:
        scheduler: the scheduler address (``"tcp://host:port"``) or a connected
            ``distributed.Client`` (not closed by :meth:`close`).
        connect_timeout: seconds to wait for the scheduler and for its first worker [s].

    Raises:
        SchedulerUnreachableError: no scheduler at the address, or no worker joined in time.
    """

    def __init__(self, scheduler, *, connect_timeout: float = 10.0):
        try:
            from distributed import Client
        except ImportError as error:  # pragma: no cover - dask is an optional dependency
            raise ConfigError(
                "a Dask scheduler needs the 'distributed' package (pip install primo[dask])",
                key="scheduler",
                value=scheduler,
            ) from error
        if isinstance(scheduler, Client):
            self._client, self._owns_client = scheduler, False
            address = scheduler.scheduler.address
        else:
            address = str(scheduler)
            try:
                self._client = Client(address, timeout=connect_timeout)
            except (OSError, TimeoutError, ValueError, TypeError) as error:
                raise SchedulerUnreachableError(
                    address, f"{type(error).__name__}: {error}"
                ) from None
            self._owns_client = True
        try:
            self._client.wait_for_workers(1, timeout=connect_timeout)
        except (OSError, TimeoutError) as error:
            self.close()
            raise SchedulerUnreachableError(
                address, f"no worker joined within {connect_timeout:g} s ({error})"
            ) from None
        settings = self._client.run(blas_threads_setting)
        self.n_workers = max(1, sum(self._client.nthreads().values()))
        self.description = f"dask {address} ({self.n_workers} worker threads)"
        for worker, value in settings.items():
            if value != "1":
                logger.warning(
                    "Dask worker %s runs with %s=%r; start workers with %s=1",
                    worker,
                    _BLAS_ENV,
                    value,
                    _BLAS_ENV,
                )

    @property
    def client(self):
        """The ``distributed.Client``."""
        return self._client

    def imap_unordered(self, function, tasks):
        """Yields ``(index, result)`` as the Dask workers finish them."""
        from distributed import as_completed

        futures = [self._client.submit(function, *task, pure=False) for task in tasks]
        index_of = {future.key: index for index, future in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield index_of[future.key], future.result()
        finally:
            self._client.cancel([future for future in futures if not future.done()])

    def close(self):
        """Closes the client if this evaluator opened it."""
        if getattr(self, "_client", None) is not None and self._owns_client:
            self._client.close()
        self._client = None


def StartForkserver(preload: Sequence[str]) -> None:
    """Starts this process's multiprocessing forkserver, importing ``preload`` once.

    The server is started with ``OPENBLAS_NUM_THREADS=1`` (it imports numpy: every worker
    forked from it has one BLAS thread) and is single-threaded when it forks, so forking is
    safe there. Called early (``primo batch run`` does it before loading the suite), the server
    imports the modules while this process does its own start-up, on the other core. A
    server already running is kept (its preload list cannot change).
    """
    import multiprocessing.forkserver as forkserver

    multiprocessing.set_forkserver_preload(list(preload))
    with _blas_env_for_children():
        forkserver.ensure_running()


def batch_worker_modules() -> tuple[str, ...]:
    """What every batch case needs (the runner, the simulator, Drake, the systems' kernels).

    The scenario modules are not preloaded: a worker imports the one of its case, so the two
    workers share that work instead of waiting for a server that imports all of them.
    """
    return (
        "primo.analysis.batch.run",
        "primo.diagrams.simulate",
        "primo.diagrams.joint_motion.entries",
        "primo.models",
    )


def make_evaluator(
    *,
    workers: int | None = None,
    scheduler=None,
    connect_timeout: float = 10.0,
    start_method: str = "spawn",
    preload: Sequence[str] = (),
) -> Evaluator:
    """The evaluator for the given options.

    Args:
        workers: local worker processes (``None``: one per CPU; ``1``: in-process). Ignored
            when ``scheduler`` is given.
        scheduler: a Dask scheduler address or ``distributed.Client``; ``None`` for local.
        connect_timeout: see :class:`DaskEvaluator` [s].
        start_method: how local worker processes start (:class:`ProcessPoolEvaluator`).
        preload: modules a ``"forkserver"`` imports once for its workers.

    Raises:
        ConfigError: ``workers < 1``.
        SchedulerUnreachableError: the scheduler cannot be used.
    """
    if scheduler is not None:
        return DaskEvaluator(scheduler, connect_timeout=connect_timeout)
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise ConfigError(f"workers must be ≥ 1, got {workers!r}", key="workers", value=workers)
    if workers == 1:
        return InProcessEvaluator()
    return ProcessPoolEvaluator(workers, start_method=start_method, preload=preload)


@contextmanager
def local_cluster(n_workers: int = 2, *, security=None):
    """A Dask ``LocalCluster`` of ``n_workers`` single-threaded worker processes on loopback.

    Yields the cluster; ``cluster.scheduler_address`` is what ``scheduler=`` takes. Workers get
    ``OPENBLAS_NUM_THREADS=1`` explicitly (and this project's import path through the spawn
    preparation data, like local pool workers). With ``security`` (a
    ``distributed.security.Security``) every connection is TLS with those credentials
    (``tls://`` addresses): a client needs them too.
    """
    from distributed import LocalCluster

    options = {} if security is None else {"protocol": "tls", "security": security}
    cluster = LocalCluster(
        n_workers=n_workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",  # loopback only: a scheduler runs whatever it is sent
        dashboard_address=":0",  # a free port: None still binds the HTTP server to 8787
        env={_BLAS_ENV: "1"},
        **options,
    )
    try:
        yield cluster
    finally:
        cluster.close()
