"""AC-OCP on a registered JAX system that has no experiment of its own (the unicycle).

``run(settings(name))`` is one call of :func:`freehorizon.first_hitting_time` on
``freehorizon.systems.make(name)`` (``x0=`` replaces its start) under the default rule and
returns a frozen :class:`SystemResult`: the search, the start, the wall time (compilation
included); ``as_dict()`` is what ``result.json`` holds, ``summary()`` what the command prints,
``trajectory_csv()`` the plan. :func:`settings` checks the arguments before JAX is imported.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from freehorizon._checks import as_vector, check_choice, check_int
from freehorizon.experiments._common import plan_csv
from freehorizon.progress import Progress

if TYPE_CHECKING:
    from freehorizon.horizon import HorizonResult
    from freehorizon.problem import Problem

# The registered JAX systems solved here, with their state entries and inputs (the CSV columns).
STATES = {"unicycle": (("p_x", "p_y", "theta"), ("v", "w"))}


@dataclasses.dataclass(frozen=True)
class SystemSettings:
    """The checked arguments of :func:`run` (made by :func:`settings`)."""

    name: str
    x0: tuple[float, ...] | None  # the start, when not the system's own
    T_max: int

    @property
    def label(self) -> str:
        """``unicycle``, or ``unicycle-x0_1_0_0`` for a given start: the default results folder's name."""
        return self.name if self.x0 is None else f"{self.name}-x0_" + "_".join(f"{v:g}" for v in self.x0)


def settings(name: str, *, x0=None, T_max: int = 150) -> SystemSettings:
    """Check :func:`run`'s arguments (each error names its argument; JAX is not imported)."""
    check_choice(name, "name", STATES)
    if x0 is not None:
        x0 = tuple(float(v) for v in as_vector(x0, "x0", size=len(STATES[name][0])))
    return SystemSettings(name, x0, check_int(T_max, "T_max"))


@dataclasses.dataclass(frozen=True)
class SystemResult:
    """The search on one system: ``result`` (:class:`~freehorizon.horizon.HorizonResult`), its problem."""

    settings: SystemSettings
    problem: Problem = dataclasses.field(repr=False)
    result: HorizonResult = dataclasses.field(repr=False)
    seconds: float  # wall time, compilation included

    def as_dict(self) -> dict:
        """The summary written to ``result.json``."""
        r = self.result
        return {"system": self.settings.name, "x0": [float(v) for v in self.problem.x0], "T_star": r.T_star,
                "J_M": r.J_M, "phi_T_star": r.phi_T_star, "status": r.status, "check": r.check.message, "M": r.M,
                "T_max": r.T_max, "per_T": r.table, "seconds": {"total_with_compile": self.seconds}}

    def summary(self) -> str:
        """The lines ``freehorizon solve <system>`` prints."""
        r = self.result
        return "\n".join([
            f"{self.settings.label}: {r.status.message}",
            f"  T*                {r.T_star}",
            f"  J^M               {r.J_M}",
            f"  phi(x_T*)         {r.phi_T_star}",
            f"  check             {r.check.message}",
            f"  seconds           {self.seconds:.1f} (compilation included)",
        ])

    def trajectory_csv(self) -> str:
        """The plan at T* (at the last horizon tried without one): one row per k, the state then the input."""
        return plan_csv(self.result.solution, *STATES[self.settings.name])


def run(s: SystemSettings, *, checkpoint_dir: str | Path | None = None,
        progress: Progress | None = None) -> SystemResult:
    """:func:`~freehorizon.horizon.first_hitting_time` on ``systems.make(name[, x0=...])`` to ``T_max``.

    ``checkpoint_dir``: every solved horizon is stored there; a killed or interrupted run called
    again with the same settings resumes (another ``T_max`` replays the stored horizons).
    """
    from freehorizon import systems
    from freehorizon.horizon import first_hitting_time

    t0 = time.perf_counter()
    problem = systems.make(s.name) if s.x0 is None else systems.make(s.name, x0=np.asarray(s.x0))
    result = first_hitting_time(problem, s.T_max, checkpoint_dir=checkpoint_dir, progress=progress)
    return SystemResult(s, problem, result, time.perf_counter() - t0)
