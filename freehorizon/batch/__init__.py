"""Many initial states at once: AC-OCP searches over a batch of starts (value maps T*(x0), J^M(x0)).

:class:`BatchResult` (arrays over starts), :class:`BatchStatus`, :class:`GridSpec` and the
interpolated :class:`ValueFunction` live in :mod:`freehorizon.batch.result`.
"""

from freehorizon.batch.result import BatchResult, BatchStatus, GridSpec, ValueFunction

__all__ = ["BatchResult", "BatchStatus", "GridSpec", "ValueFunction"]
