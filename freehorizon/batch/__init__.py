"""Many initial states at once: AC-OCP searches over a batch of starts (value maps T*(x0), J^M(x0)).

:class:`BatchResult` (arrays over starts), :class:`BatchStatus`, :class:`GridSpec` and the
interpolated :class:`ValueFunction` live in :mod:`freehorizon.batch.result`;
:func:`first_hitting_times` (:mod:`freehorizon.batch.run`) runs the searches in chunks on an
executor (:class:`InProcess`, :class:`Dask`: :mod:`freehorizon.batch.executors`) and stores
them in an output folder it resumes from (:mod:`freehorizon.batch.store`).
"""

from freehorizon.batch.executors import Dask, InProcess
from freehorizon.batch.result import BatchResult, BatchStatus, GridSpec, ValueFunction
from freehorizon.batch.run import first_hitting_times
from freehorizon.batch.store import BatchStoreWarning

__all__ = ["BatchResult", "BatchStatus", "GridSpec", "ValueFunction", "first_hitting_times", "InProcess", "Dask",
           "BatchStoreWarning"]
