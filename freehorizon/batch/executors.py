"""Where the chunks of a batch run: executors as values.

:func:`freehorizon.batch.first_hitting_times` cuts the starts x0s [N, n] into chunks of
consecutive rows, the same chunks whatever the executor, and each chunk is one call of
:func:`freehorizon.batch.lanes.solve_chunk` (all its starts in one vmapped program). An
executor only decides where those calls run and hands back each chunk's
:class:`~freehorizon.batch.BatchResult` as it completes:

    InProcess()     in this process, chunk after chunk (the default; no cluster)
    Dask(client)    each chunk is a task of a ``dask.distributed.Client`` (the system is
                    scattered to every worker once); a task whose worker dies is run again
                    elsewhere (``retries``); results come back to this process

Because a chunk's numbers depend only on the chunk (same code, same starts), a map made with
``Dask`` equals the in-process map exactly. The command-line spellings ``--cluster local:N``
(a ``LocalCluster`` of N worker processes, one thread each) and ``--scheduler ADDRESS`` (an
existing scheduler) are :func:`parse_cluster` and :func:`open_executor`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import uuid
from typing import Any, Iterator, Sequence

import numpy as np


@dataclasses.dataclass(frozen=True)
class ChunkTask:
    """Chunk ``index``: the starts x0s [k, n] (rows ``start:stop`` of the batch)."""

    index: int
    start: int
    stop: int
    x0s: np.ndarray = dataclasses.field(repr=False)


# XLA's own CPU thread pool off in a worker: "one thread each" holds for the solver too, so N
# workers use N cores and no worker competes with the others for them.
SINGLE_THREAD_XLA = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


CONNECT_TIMEOUT_S = 10  # how long `--scheduler` waits for the scheduler to answer


def single_thread_xla_flags() -> str:
    """This process's ``XLA_FLAGS`` with :data:`SINGLE_THREAD_XLA` appended: what a worker process
    must start with (XLA reads the flags once, when JAX first starts in that process)."""
    return " ".join(f for f in (os.environ.get("XLA_FLAGS", ""), SINGLE_THREAD_XLA) if f)


def local_cluster(workers: int):
    """A ``LocalCluster`` of ``workers`` processes with one thread each (XLA single-threaded too)."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        silence_logs=logging.ERROR, env={"XLA_FLAGS": single_thread_xla_flags()})


def solve_chunk_task(system, x0s: np.ndarray, T_max: int, rule, options, keep_plans: bool, progress=None):
    """One chunk's searches: what every executor runs, in this process or on a worker."""
    from freehorizon.batch.lanes import solve_chunk

    return solve_chunk(system, x0s, T_max, rule=rule, options=options, keep_plans=keep_plans, progress=progress)


@dataclasses.dataclass(frozen=True)
class InProcess:
    """Run the chunks here, one after the other, in order (the default executor)."""

    def run(self, system, tasks: Sequence[ChunkTask], *, T_max: int, rule, options, keep_plans: bool,
            progress=None) -> Iterator[tuple[int, Any]]:
        """Yield ``(task.index, BatchResult)`` for each task, in order; ``progress`` receives the
        chunk's own events (``solve_chunk``'s, ``done`` counting the chunk's starts)."""
        for task in tasks:
            yield task.index, solve_chunk_task(system, task.x0s, T_max, rule, options, keep_plans, progress)


@dataclasses.dataclass(frozen=True)
class Dask:
    """Run each chunk as a task of ``client`` (a ``dask.distributed.Client``).

    ``retries``: how many times a failed task (its worker killed, an error) is run again before
    the batch raises; the chunks already stored in ``out`` stay there, so a rerun resumes.
    """

    client: Any
    retries: int = 2

    def __post_init__(self):
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - the extra is missing
            raise ImportError("`Dask` needs dask.distributed: pip install 'freehorizon[batch]'.") from exc
        if not isinstance(self.client, Client):
            raise TypeError(f"`client` must be a dask.distributed.Client; got {type(self.client).__name__}")
        if not isinstance(self.retries, int) or isinstance(self.retries, bool) or self.retries < 0:
            raise ValueError(f"`retries` must be an int >= 0; got {self.retries!r}")

    def run(self, system, tasks: Sequence[ChunkTask], *, T_max: int, rule, options, keep_plans: bool,
            progress=None) -> Iterator[tuple[int, Any]]:
        """Submit every task, then yield ``(task.index, BatchResult)`` as each completes.

        ``progress`` is not called: a worker's events stay on the worker (the caller reports each
        chunk as it comes back). Closing the iterator early (an error in the caller, a
        KeyboardInterrupt) cancels the tasks still pending.
        """
        from distributed import as_completed

        if not tasks:
            return
        tag = uuid.uuid4().hex[:12]  # this run's task keys: never confused with another run's
        [system_future] = self.client.scatter([system], broadcast=True, hash=False)
        futures = {}
        for task in tasks:
            future = self.client.submit(solve_chunk_task, system_future, task.x0s, T_max, rule, options, keep_plans,
                                        key=f"freehorizon-chunk-{tag}-{task.index}", retries=self.retries,
                                        pure=False)
            futures[future] = task.index
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        finally:
            self.client.cancel(list(futures) + [system_future])


def parse_cluster(text: str | None) -> int | None:
    """``"local:N"`` -> N (>= 1); None stays None. A ValueError names ``--cluster`` otherwise."""
    if text is None:
        return None
    kind, _, count = str(text).partition(":")
    try:
        workers = int(count)
    except ValueError:
        workers = 0
    if kind != "local" or workers < 1:
        raise ValueError(f"`--cluster` must be local:N with N >= 1 worker processes (e.g. local:2); got {text!r}")
    return workers


@contextlib.contextmanager
def open_executor(*, workers: int | None = None, scheduler: str | None = None) -> Iterator[InProcess | Dask]:
    """The executor of the command-line flags, closed on exit.

    ``workers`` (``--cluster local:N``): a ``LocalCluster`` of that many worker processes with
    one thread each (:func:`local_cluster`), started here and shut down on exit. ``scheduler`` (``--scheduler
    ADDRESS``): a client of the running scheduler at that address (the cluster stays up).
    Neither: :class:`InProcess`. Both: a ValueError (one cluster at a time).
    """
    if workers is not None and scheduler is not None:
        raise ValueError("`--cluster` and `--scheduler` cannot both be given: pick the local cluster or the "
                         "scheduler to join.")
    if workers is None and scheduler is None:
        yield InProcess()
        return
    try:
        from distributed import Client
    except ImportError:
        raise ValueError("`--cluster` and `--scheduler` need dask.distributed: pip install 'freehorizon[batch]'.") \
            from None
    if workers is not None:
        with local_cluster(workers) as cluster, Client(cluster) as client:
            yield Dask(client)
        return
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ValueError(f"`--scheduler` {scheduler!r}: cannot connect ({exc}); pass the address of a running "
                         "dask scheduler (tcp://HOST:PORT).") from None
    try:
        yield Dask(client)
    finally:
        client.close()
