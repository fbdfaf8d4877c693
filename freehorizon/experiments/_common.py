"""Helpers shared by the experiments: a progress counter over units of work."""

from __future__ import annotations

import itertools
from typing import Callable

from freehorizon.progress import Progress, report


def counter(progress: Progress | None, stage: str, total: int) -> Callable[[str], None]:
    """``note(info)``: one ProgressEvent of ``stage`` as each unit of work starts (done = units before it)."""
    done = itertools.count()

    def note(info: str) -> None:
        report(progress, stage, next(done), total, info)

    return note
