"""first_hitting_times: AC-OCP (or D-ACOCP) searched from every start of x0s [N, n], in chunks.

For each start i the answer is what

    first_hitting_time(system.replace(x0=x0s[i]), T_max, rule=rule, options=options)

gives (T*, J^M, phi(x_T*), the status, the iterations; :class:`~freehorizon.batch.BatchResult`).
The starts are cut into chunks of ``chunk_size`` consecutive rows (the last one shorter); chunk
c holds rows ``c * chunk_size : (c + 1) * chunk_size`` whatever runs it. Each chunk is one call
of :func:`freehorizon.batch.lanes.solve_chunk`, and the ``executor``
(:mod:`freehorizon.batch.executors`) decides where the calls run: here (:class:`InProcess`, the
default) or as the tasks of a Dask cluster (:class:`Dask`). A chunk's numbers depend on its
starts alone, so the map is the same with any executor.

With ``out`` every finished chunk is stored at once (:mod:`freehorizon.batch.store`: an atomic
NumPy file per chunk and an index keyed on the fingerprint of the system, rule, options, T_max,
chunking and the starts' bytes); a call with the same arguments reuses the stored chunks and
solves only the others, so a killed run resumes and gives the map an uninterrupted run gives.
A folder of other settings is refused.
"""

from __future__ import annotations

import numpy as np

from freehorizon._checks import check_bool, check_int
from freehorizon.batch.executors import ChunkTask, Dask, InProcess
from freehorizon.batch.result import BatchResult, GridSpec
from freehorizon.batch.store import DTYPES, ChunkStore, batch_settings
from freehorizon.horizon.rule import Rule
from freehorizon.ilqr import Options
from freehorizon.progress import Progress, report

CHUNK_SIZE = 64  # starts per chunk: one vmapped program each; enough chunks for a cluster's workers
STAGE = "starts"  # the progress stage: done and total count starts


def first_hitting_times(
    system,
    x0s,
    T_max: int,
    *,
    rule: Rule = Rule(),
    options: Options | None = None,
    executor=None,
    chunk_size: int = CHUNK_SIZE,
    out=None,
    grid: GridSpec | None = None,
    keep_plans: bool = False,
    progress: Progress | None = None,
) -> BatchResult:
    """The first-hitting-time search from every start of ``x0s`` (module docstring).

    Args:
      system: a :class:`~freehorizon.problem.System` whose ``x0`` each start replaces.
      x0s: the starts [N, n] (N >= 1); None takes ``grid.starts()``. A row with NaN or inf is
        ``BatchStatus.INVALID`` and leaves the others intact.
      T_max: the largest horizon searched for every start.
      rule, options: the search's :class:`~freehorizon.horizon.Rule` and iLQR Options, the same
        for every start.
      executor: None or :class:`InProcess` (here), :class:`Dask` or a
        ``dask.distributed.Client`` (taken as ``Dask(client)``).
      chunk_size: starts per chunk (>= 1).
      out: folder that stores each chunk as it finishes (:mod:`freehorizon.batch.store`) and
        resumes from it; None keeps nothing.
      grid: the :class:`GridSpec` the starts form (it must give exactly ``x0s``), for
        ``result.on_grid`` and ``result.value_function()``.
      keep_plans: also return (and store) the controls us [T*_i, m] of every start that reached.
      progress: receives ``ProgressEvent("starts", done, N, info, data=c)`` when chunk c is
        done (stored, with ``out``), once with ``data=None`` for the chunks ``out`` already
        holds, and, in process, with ``data=None`` as each start of the running chunk finishes.
    """
    x0s = _check_starts(system, x0s, grid)
    T_max = check_int(T_max, "T_max")
    if not isinstance(rule, Rule):
        raise TypeError(f"`rule` must be a freehorizon.Rule; got {rule!r}")
    options = Options() if options is None else options
    if not isinstance(options, Options):
        raise TypeError(f"`options` must be freehorizon.ilqr.Options or None; got {options!r}")
    chunk_size = check_int(chunk_size, "chunk_size")
    keep_plans = check_bool(keep_plans, "keep_plans")
    executor = _check_executor(executor)
    N = x0s.shape[0]
    bounds = [(a, min(a + chunk_size, N)) for a in range(0, N, chunk_size)]
    results: dict[int, BatchResult] = {}
    kwargs = dict(T_max=T_max, rule=rule, options=options, keep_plans=keep_plans)
    if out is None:
        _solve(system, executor, x0s, bounds, results, None, progress, kwargs)
    else:
        settings = batch_settings(system, x0s, T_max, rule=rule, options=options, chunk_size=chunk_size,
                                  keep_plans=keep_plans)
        with ChunkStore(out, settings, x0s, bounds) as store:
            for i in range(len(bounds)):
                stored = store.stored(i)
                if stored is not None:
                    results[i] = stored
            _solve(system, executor, x0s, bounds, results, store, progress, kwargs)
    return _assemble(system, x0s, bounds, results, T_max=T_max, grid=grid, keep_plans=keep_plans)


def _check_starts(system, x0s, grid: GridSpec | None) -> np.ndarray:
    """x0s as float64 [N, n] (n = the system's state size); ``grid.starts()`` when None."""
    if grid is not None and not isinstance(grid, GridSpec):
        raise TypeError(f"`grid` must be a freehorizon.batch.GridSpec or None; got {type(grid).__name__}")
    if x0s is None:
        if grid is None:
            raise ValueError("`x0s` is None and no `grid` gives the starts: pass x0s [N, n] or grid=GridSpec(...).")
        x0s = grid.starts()
    try:
        x0s = np.array(x0s, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"`x0s` must be an array of starts [N, n]; got {type(x0s).__name__} ({exc})") from None
    n = int(system.state_dim)
    if x0s.ndim != 2 or x0s.shape[0] < 1 or x0s.shape[1] != n:
        raise ValueError(f"`x0s` must have shape [N, {n}] (N >= 1 starts of the system's state size {n}); "
                         f"got {x0s.shape}")
    if grid is not None and not np.array_equal(grid.starts(), x0s, equal_nan=True):
        raise ValueError("`grid` does not give these starts (grid.starts() != x0s); pass x0s=None to take the "
                         "grid's, or the GridSpec of these starts.")
    x0s.setflags(write=False)
    return x0s


def _check_executor(executor):
    if executor is None:
        return InProcess()
    if isinstance(executor, (InProcess, Dask)):
        return executor
    try:
        from distributed import Client
    except ImportError:
        Client = ()  # noqa: N806 - without dask no client can be passed
    if Client and isinstance(executor, Client):
        return Dask(executor)
    raise TypeError(f"`executor` must be None, InProcess(), Dask(client) or a dask.distributed.Client; got "
                    f"{type(executor).__name__}")


def _solve(system, executor, x0s: np.ndarray, bounds, results: dict, store: ChunkStore | None,
           progress: Progress | None, kwargs: dict) -> None:
    """Solve the chunks not in ``results`` with ``executor``, storing each as it arrives."""
    N = x0s.shape[0]
    done = sum(bounds[i][1] - bounds[i][0] for i in results)
    if results:
        report(progress, STAGE, done, N, f"{len(results)} chunks stored")
    tasks = [ChunkTask(i, a, b, x0s[a:b]) for i, (a, b) in enumerate(bounds) if i not in results]

    def within_chunk(event) -> None:  # a start of the running chunk finished (in process)
        report(progress, STAGE, done + event.done, N, event.info)

    runs = executor.run(system, tasks, progress=None if progress is None else within_chunk, **kwargs)
    try:
        for i, result in runs:
            _check_chunk(result, bounds[i])
            if store is not None:
                store.save(i, result)
            results[i] = result
            done += len(result)
            report(progress, STAGE, done, N, f"chunk {i}: {int(np.sum(result.reached))}/{len(result)} reached",
                   data=i)
    finally:
        runs.close()


def _check_chunk(result, bounds: tuple[int, int]) -> None:
    k = bounds[1] - bounds[0]
    if not isinstance(result, BatchResult) or len(result) != k:
        size = len(result) if hasattr(result, "__len__") else "?"
        raise TypeError(f"solve_chunk returned {type(result).__name__} of {size} starts for rows "
                        f"{bounds[0]}:{bounds[1]}; expected a BatchResult of {k}")


def _assemble(system, x0s: np.ndarray, bounds, results: dict, *, T_max: int, grid, keep_plans: bool) -> BatchResult:
    """The chunks' results, in order, as one BatchResult over every start."""
    parts = [results[i] for i in range(len(bounds))]

    def joined(name):  # one dtype whether a chunk was stored or just solved
        return np.concatenate([np.asarray(getattr(p, name)) for p in parts]).astype(DTYPES[name])

    plans = None
    if keep_plans:
        plans = tuple(plan for p in parts for plan in (p.plans if p.plans is not None else (None,) * len(p)))
    return BatchResult(x0s, joined("T_star"), joined("J_M"), joined("phi_T_star"), joined("status"),
                       joined("iterations"), T_max=T_max, M=float(system.M), beta=float(system.beta), grid=grid,
                       plans=plans)
