"""Actuator limits and the free final time: T* and J^M of the car against a limit on one input.

For each limit L of the list, AC-OCP is solved on the car of case ``case`` with |u_i| <= L on the
chosen input i (``"steer"``: delta, ``"accel"``: a; the other input unbounded), by the default
:class:`~freehorizon.horizon.Rule` and the box-constrained iLQR, and compared with the unbounded
problem. The feasible plans of a tighter box are feasible for a looser one, so the *global*
AC-OCP optimum can only grow as L shrinks. The computed J^M need not: it is sum c + M of the
FH-OCP optimum at T*, which minimizes sum c + phi, so a tighter box can trade a little phi for a
little running cost (car case 2 with |delta| <= 1e-4: 4.8052787 against 4.8052846 open, both
T* = 39), and each value is a local optimum of the search. The table records the values as
found; ``monotone`` says whether J^M is ordered as the global optima are.

:func:`settings` checks the arguments (each error names its argument) and builds the problems
before anything is solved; :func:`run` takes what it returned (or the arguments themselves) and
records its wall time, compilation included, as ``wall_s``.

The default steering limits are read against the unbounded plan: with the paper's R (100 on
delta) case 1 steers at most 0.047 rad and case 2 at most 0.0002 rad, so limits of tenths of a
radian are inactive. ``DEFAULT_LIMITS`` therefore starts near the unbounded maximum and goes
down by a factor of ~10.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from typing import TYPE_CHECKING

from freehorizon._checks import check_choice, check_int, check_scalar
from freehorizon.experiments._common import check_car_case, counter
from freehorizon.progress import Progress

if TYPE_CHECKING:  # JAX is imported once the arguments are checked (settings builds the problems)
    from freehorizon.horizon import HorizonResult
    from freehorizon.ilqr import Options
    from freehorizon.problem import Problem

INPUTS = {"accel": 0, "steer": 1}  # the car's inputs u = [a, delta]
UNITS = {"steer": "rad", "accel": "m/s^2"}
DEFAULT_LIMITS = {
    "steer": (0.05, 0.04, 0.03, 0.02, 0.015, 0.01, 0.005),  # rad
    "accel": (4.0, 3.0, 2.0, 1.5, 1.0, 0.5),  # m/s^2
}


@dataclasses.dataclass(frozen=True)
class LimitRow:
    """One limit: the AC-OCP answer under |u_input| <= limit."""

    limit: float  # inf: the unbounded problem
    T_star: int | None
    J_M: float | None
    phi_T_star: float | None
    status: str
    max_abs_input: float | None  # max_k |u_k[input]| of the plan at T* (<= limit)
    seconds: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class LimitsExperiment:
    case: int
    input: str
    T_max: int
    rows: tuple[LimitRow, ...]  # the unbounded problem first, then the limits in the given order
    results: tuple[HorizonResult, ...] = dataclasses.field(repr=False, compare=False)
    wall_s: float = 0.0  # the run's wall time in seconds, compilation included

    @property
    def monotone(self) -> bool:
        """Whether J^M does not decrease as the limit tightens (as the global optima must)."""
        reached = sorted((r for r in self.rows if r.J_M is not None), key=lambda r: -r.limit)
        return all(b.J_M >= a.J_M * (1 - 1e-9) for a, b in zip(reached, reached[1:]))

    def as_dict(self) -> dict:
        return {
            "system": "car", "case": self.case, "input": self.input, "T_max": self.T_max,
            "monotone": self.monotone, "rows": [r.as_dict() for r in self.rows], "wall_s": self.wall_s,
        }

    def summary(self) -> str:
        """The lines ``freehorizon experiment limits`` prints: the monotonicity, the table, the time."""
        return (f"car case {self.case}, |{self.input}| <= limit ({UNITS[self.input]}); J^M ordered as the global "
                f"optima must be (monotone): {self.monotone}\n{table_markdown(self).rstrip()}\n"
                f"  seconds {self.wall_s:.1f} (compilation included)")


@dataclasses.dataclass(frozen=True)
class LimitsSettings:
    """The checked arguments of :func:`run` (made by :func:`settings`), the problems built once."""

    case: int
    input: str
    limits: tuple[float, ...]  # the limits as solved (the defaults when none were given)
    T_max: int
    problems: tuple[Problem, ...] = dataclasses.field(repr=False, compare=False)  # unbounded first

    @property
    def name(self) -> str:
        """``limits-case1-steer``: the default results folder's name."""
        return f"limits-case{self.case}-{self.input}"


def settings(case: int = 1, *, input: str = "steer", limits: tuple[float, ...] | None = None,  # noqa: A002
             T_max: int = 300) -> LimitsSettings:
    """Check :func:`run`'s arguments (each error names its argument) and build the car problems.

    Every argument is checked before JAX is imported; the car checks each limit (steering below
    pi/2: :func:`~freehorizon.systems.car.car`) when the problems are built, last.
    """
    check_car_case(case)
    check_choice(input, "input", INPUTS)
    limits = DEFAULT_LIMITS[input] if limits is None else tuple(check_scalar(v, "limits", positive=True) for v in limits)
    if not limits:
        raise ValueError("`limits` must hold at least one positive limit.")
    T_max = check_int(T_max, "T_max")
    from freehorizon.systems.car import car

    try:  # the car checks each limit (steering below pi/2); the error names this function's argument
        problems = tuple(car(case, **kw) for kw in [{}] + [{f"{input}_max": L} for L in limits])
    except ValueError as exc:
        raise ValueError(str(exc).replace(f"`{input}_max`", "`limits`")) from None
    return LimitsSettings(case, input, limits, T_max, problems)


def _row(limit: float, result: HorizonResult, index: int, seconds: float) -> LimitRow:
    sol = result.solution
    return LimitRow(
        limit=limit, T_star=result.T_star, J_M=result.J_M, phi_T_star=result.phi_T_star,
        status=result.status.name,
        max_abs_input=None if result.T_star is None else float(np.max(np.abs(sol.us[:, index]))),
        seconds=seconds,
    )


def run(
    case: int | LimitsSettings = 1,
    *,
    options: Options | None = None,
    progress: Progress | None = None,
    **arguments,
) -> LimitsExperiment:
    """AC-OCP on ``car(case)`` unbounded and with |u_input| <= each of ``limits`` (events "limit").

    ``case`` and ``arguments`` are :func:`settings`' (``input``, ``limits``, ``T_max``), checked
    before any solve; or ``case`` is the :class:`LimitsSettings` it returned (then no ``arguments``).
    """
    from freehorizon.horizon import first_hitting_time

    t_start = time.perf_counter()
    if isinstance(case, LimitsSettings) and arguments:
        raise ValueError(f"`case` is checked settings already; pass no other arguments (got {sorted(arguments)})")
    s = case if isinstance(case, LimitsSettings) else settings(case, **arguments)
    input, limits, problems = s.input, s.limits, s.problems  # noqa: A001
    note = counter(progress, "limit", len(problems))
    rows, results = [], []
    for L, problem in zip((np.inf,) + limits, problems):
        note(f"|{input}| <= {L:g}")
        t0 = time.perf_counter()
        result = first_hitting_time(problem, s.T_max, options=options)
        rows.append(_row(float(L), result, INPUTS[input], time.perf_counter() - t0))
        results.append(result)
    note("done")
    return LimitsExperiment(s.case, input, s.T_max, tuple(rows), tuple(results), time.perf_counter() - t_start)


def table_markdown(exp: LimitsExperiment) -> str:
    """The rows as a Markdown table (limit, T*, J^M, max |u|, status)."""
    unit = UNITS[exp.input]
    lines = [f"| limit on {exp.input} ({unit}) | T* | J^M | max abs {exp.input} | status |", "|---|---|---|---|---|"]
    for r in exp.rows:
        J = "-" if r.J_M is None else f"{r.J_M:.4f}"
        u = "-" if r.max_abs_input is None else f"{r.max_abs_input:.4g}"
        lines.append(f"| {'none' if np.isinf(r.limit) else f'{r.limit:g}'} | {r.T_star or '-'} | {J} | {u} | {r.status} |")
    return "\n".join(lines) + "\n"
