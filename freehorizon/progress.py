"""One progress protocol for every long call (horizon searches, sweeps, certificates, experiments).

A long call takes ``progress: Progress | None`` and calls it with a :class:`ProgressEvent` after
each unit of work. The command line turns events into one rich progress bar
(``freehorizon.commands._common.rich_progress``); a library user can pass any callable, e.g.
``progress=print``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol


@dataclasses.dataclass(frozen=True)
class ProgressEvent:
    """One finished unit of work.

    Attributes:
      stage: what is running, e.g. ``"horizon"``, ``"grid pass"``, ``"certify: bellman"``.
      done: units finished in this stage so far.
      total: units the stage will take when known (an upper bound for a search that stops
        early), else None.
      info: one short line for a progress bar (``"T=12 phi=3.1 J=220"``).
      data: the unit's own result (a ``HorizonRow`` for a search), for callers that want it.
    """

    stage: str
    done: int
    total: int | None = None
    info: str = ""
    data: Any = None


class Progress(Protocol):
    def __call__(self, event: ProgressEvent) -> None: ...


def report(progress: Progress | None, stage: str, done: int, total: int | None = None,
           info: str = "", data: Any = None) -> None:
    """Send one event to ``progress`` (a no-op when it is None)."""
    if progress is not None:
        progress(ProgressEvent(stage, done, total, info, data))
