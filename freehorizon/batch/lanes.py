"""A chunk of AC-OCP searches: ``solve_chunk(system, x0s [k, n], T_max, ...)`` -> :class:`BatchResult`.

For each start x0s[i] the result is that of

    first_hitting_time(system.replace(x0=x0s[i]), T_max, rule=rule, options=options)

(the first hitting time T* = min {T : phi(x^T_T) <= M} under the Rule, its J^M, phi(x_T*),
the search's status). A start that is not a finite vector of the system's state size, or that
the system refuses as its x0, is ``BatchStatus.INVALID`` and leaves the other starts intact.

This module is the per-chunk worker of :mod:`freehorizon.batch`: the chunking, executors and
storage call :func:`solve_chunk` on each chunk of starts.
"""

from __future__ import annotations

import numpy as np

from freehorizon.batch.result import BatchResult, BatchStatus
from freehorizon.horizon.rule import Rule
from freehorizon.horizon.search import first_hitting_time
from freehorizon.ilqr import Options
from freehorizon.progress import Progress, report


def valid_starts(x0s, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(x0s as float64 [k, n'], valid [k] bool): a row is valid when it has n entries, all finite.

    A 1-D ``x0s`` is one start. Rows of another length than n are all invalid.
    """
    x0s = np.asarray(x0s, dtype=np.float64)
    if x0s.ndim == 1:
        x0s = x0s[None, :]
    if x0s.ndim != 2:
        raise ValueError(f"`x0s` must have shape (k, n) (one start per row); got {x0s.shape}.")
    if x0s.shape[1] != n:
        return x0s, np.zeros(x0s.shape[0], dtype=bool)
    return x0s, np.all(np.isfinite(x0s), axis=1)


class _Rows:
    """The arrays of a BatchResult, filled start by start."""

    def __init__(self, k: int, keep_plans: bool):
        self.T_star = np.full(k, -1, dtype=np.int64)
        self.J_M = np.full(k, np.nan)
        self.phi = np.full(k, np.nan)
        self.status = np.full(k, BatchStatus.INVALID.code, dtype=np.int64)
        self.iterations = np.zeros(k, dtype=np.int64)
        self.plans = [None] * k if keep_plans else None

    def put(self, i: int, result) -> None:
        """Start i's HorizonResult."""
        self.status[i] = BatchStatus.of(result.status).code
        self.iterations[i] = sum(row.iterations for row in result.table)
        if result.T_star is not None:
            self.T_star[i] = result.T_star
            self.J_M[i] = result.J_M
            self.phi[i] = result.phi_T_star
            if self.plans is not None:
                self.plans[i] = np.array(result.solution.us)

    def result(self, system, x0s: np.ndarray, T_max: int) -> BatchResult:
        return BatchResult(
            x0s, self.T_star, self.J_M, self.phi, self.status, self.iterations, int(T_max), float(system.M),
            float(system.beta), plans=None if self.plans is None else tuple(self.plans),
        )


def _with_start(system, x0):
    """``system.replace(x0=x0)``, or None when the system refuses that start (ValueError)."""
    try:
        return system.replace(x0=x0)
    except ValueError:
        return None


def solve_chunk_slow(system, x0s, T_max: int, *, rule: Rule = Rule(), options: Options | None = None,
                     keep_plans: bool = False, progress: Progress | None = None) -> BatchResult:
    """:func:`solve_chunk` as a loop of :func:`first_hitting_time` (any System, e.g. MuJoCo)."""
    x0s, valid = valid_starts(x0s, system.state_dim)
    rows = _Rows(x0s.shape[0], keep_plans)
    for i in range(x0s.shape[0]):
        one = _with_start(system, x0s[i]) if valid[i] else None
        if one is not None:
            rows.put(i, first_hitting_time(one, T_max, rule=rule, options=options))
        report(progress, "start", i + 1, x0s.shape[0], f"start {i}: {list(BatchStatus)[rows.status[i]].name}")
    return rows.result(system, x0s, T_max)


def solve_chunk(system, x0s, T_max: int, *, rule: Rule = Rule(), options: Options | None = None,
                keep_plans: bool = False, progress: Progress | None = None) -> BatchResult:
    """The searches of the starts x0s [k, n] (module docstring): a :class:`BatchResult` over k starts.

    Args:
      system: the System whose x0 each start replaces (its M, beta, functions are shared).
      x0s: the starts [k, n]; a row that is not finite or not of length n is INVALID.
      T_max: the largest horizon each search tries.
      rule: the :class:`~freehorizon.horizon.Rule` of every search.
      options: iLQR Options of every solve.
      keep_plans: also return each reached start's controls us [T*, m] (``BatchResult.plans``).
      progress: receives ``ProgressEvent("start", done, k, info)`` as starts finish.
    """
    if not isinstance(rule, Rule):
        raise TypeError(f"`rule` must be a freehorizon.Rule; got {rule!r}")
    return solve_chunk_slow(system, x0s, T_max, rule=rule, options=options, keep_plans=keep_plans,
                            progress=progress)
