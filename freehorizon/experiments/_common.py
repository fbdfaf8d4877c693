"""Helpers shared by the experiments: the car's case numbers, a progress counter, a plan as CSV.

The experiments' ``settings`` functions check their arguments before anything imports JAX (the
command line answers a bad flag at once), so the car's cases are listed here too:
:data:`CAR_CASES` is ``sorted(freehorizon.systems.car.CASES)``, which a test asserts.
"""

from __future__ import annotations

import csv
import io
import itertools
from typing import Callable, Sequence

from freehorizon._checks import check_choice
from freehorizon.progress import Progress, report

CAR_CASES = (1, 2)  # the paper's two car starts, the keys of freehorizon.systems.car.CASES


def check_car_case(case) -> int:
    """``case`` if it is one of :data:`CAR_CASES`, else a ValueError naming ``case``."""
    return check_choice(case, "case", CAR_CASES)


def counter(progress: Progress | None, stage: str, total: int) -> Callable[[str], None]:
    """``note(info)``: one ProgressEvent of ``stage`` as each unit of work starts (done = units before it)."""
    done = itertools.count()

    def note(info: str) -> None:
        report(progress, stage, next(done), total, info)

    return note


def plan_csv(solution, states: Sequence[str], inputs: Sequence[str]) -> str:
    """A plan (``solution.xs`` [T+1, n], ``us`` [T, m]) as CSV: k, the ``states``, the ``inputs``
    (empty at k = T)."""
    text = io.StringIO(newline="")
    w = csv.writer(text)
    w.writerow(["k", *states, *inputs])
    for k in range(solution.T + 1):
        w.writerow([k, *solution.xs[k], *(solution.us[k] if k < solution.T else [""] * len(inputs))])
    return text.getvalue()
