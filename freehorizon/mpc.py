"""Receding-horizon nonlinear MPC with the project's one iLQR: the baseline of paper Sec. V-C.

At every step k, from the measured state x_k, MPC-N solves FH-OCP with the fixed horizon N

    minimize over us [N, m]   sum_{i<N} c(xs[i], us[i]) + phi(xs[N])
    subject to                xs[i+1] = f(xs[i], us[i]),  xs[0] = x_k

by ``freehorizon.ilqr.solve(problem, N, us_init, options=..., x0=x_k)`` (one compiled
program for every step), applies u_k = us[0], and warm-starts step k+1 with the plan shifted by
one and its last input repeated: ``us_init = [us[1], ..., us[N-1], us[N-1]]``. Step 0 starts
from zero controls (the rule of the AC-OCP search, so both methods see the same start).

With ``rule=`` (a :class:`~freehorizon.horizon.Rule`) MPC picks its local optimum the way the
search does: at step 0 and every ``rule.restart_every`` steps it also solves from each of the
rule's starts (``rule.starts_for(problem)``, from x_k) and keeps the lowest predicted cost,
ties to the warm start. Without one (the paper's baseline) it only warm-starts.

``options`` are the iLQR :class:`~freehorizon.Options` of every step: the default solves each
step to convergence, ``Options(max_iter=i)`` gives a fixed budget of i iterations per step. The
plant is separate from the planning model: pass ``plant=`` (model mismatch) or ``ws=`` (additive
process noise) to :func:`run_mpc`.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from typing import Callable

import numpy as np

from freehorizon._checks import as_vector, check_int
from freehorizon.horizon import Rule
from freehorizon.horizon.rule import improves
from freehorizon.horizon.starts import StartContext
from freehorizon.ilqr import Options, Status, solve
from freehorizon.problem import Problem
from freehorizon.simulate import SimStatus, Trajectory, simulate


@dataclasses.dataclass(frozen=True)
class MPCStep:
    """One MPC solve: step k, iLQR iterations and status, predicted cost of the N-step plan, seconds."""

    k: int
    iterations: int
    status: Status
    predicted_cost: float
    seconds: float


class MPC:
    """The MPC-N controller: a callable ``u = mpc(x, k)`` (see the module docstring).

    Args:
      problem: the planning model (f, c, phi).
      N: the prediction horizon (>= 1).
      options: the iLQR :class:`~freehorizon.Options` of every step (default ``Options()``: to
        convergence, ``Options().max_iter`` iterations at most).
      rule: restart starts as in the horizon search (module docstring); None: warm starts only.

    ``mpc.log`` holds one :class:`MPCStep` per call since the last :meth:`reset`. The controller
    ignores ``k`` except to record it: each call plans from the given state.
    """

    def __init__(self, problem: Problem, N: int, *, options: Options | None = None, rule: Rule | None = None):
        if not isinstance(problem, Problem):
            raise TypeError(f"`problem` must be a freehorizon.Problem; got {type(problem).__name__}")
        N = check_int(N, "N")
        options = Options() if options is None else options
        if not isinstance(options, Options):
            raise TypeError(f"`options` must be a freehorizon.Options; got {type(options).__name__}")
        if rule is not None and not isinstance(rule, Rule):
            raise TypeError(f"`rule` must be a freehorizon.Rule or None; got {rule!r}")
        self.problem = problem
        self.N = N
        self.options = options
        self.rule = rule
        self.reset()

    def reset(self) -> None:
        """Forget the warm start (the next call starts from zero controls) and clear the log."""
        self._us_warm = np.zeros((self.N, self.problem.control_dim))
        self.log: list[MPCStep] = []

    def warmup(self, x) -> float:
        """Compile the solver program (one solve from x, discarded); returns its seconds."""
        t0 = time.perf_counter()
        solve(self.problem, self.N, self._us_warm, options=self.options, x0=x)
        return time.perf_counter() - t0

    def _restarts_at(self, step: int) -> bool:
        rule = self.rule
        return rule is not None and (step == 0 or (rule.restart_every > 0 and step % rule.restart_every == 0))

    def _best_start(self, x, best):
        """The lowest-cost solve among ``best`` (the warm start) and the rule's starts from x."""
        here = self.problem.replace(x0=x)
        context = StartContext(here, self.options)
        for start in self.rule.starts_for(self.problem):
            us0 = start.controls(here, self.N, context)
            sol = solve(here, self.N, us0, options=self.options)
            if improves(sol, best):
                best = sol
        return best

    def __call__(self, x, k: int) -> np.ndarray:
        t0 = time.perf_counter()
        sol = solve(self.problem, self.N, self._us_warm, options=self.options, x0=x)
        if self._restarts_at(len(self.log)):
            sol = self._best_start(np.asarray(x, dtype=np.float64), sol)
        seconds = time.perf_counter() - t0
        if sol.status is Status.NON_FINITE:
            # Nothing usable came back; keep the previous warm start and apply its first input.
            u = self._us_warm[0].copy()
        else:
            u = sol.us[0].copy()
            self._us_warm = np.concatenate([sol.us[1:], sol.us[-1:]], axis=0)
        self.log.append(MPCStep(int(k), sol.iterations, sol.status, sol.total_cost, seconds))
        return u


class MPCStatus(enum.Enum):
    CONVERGED = "converged"
    BUDGET = "budget"
    SOLVER_FAILED = "solver_failed"
    NON_FINITE = "non_finite"

    @property
    def message(self) -> str:
        return {
            MPCStatus.CONVERGED: "Every step's iLQR solve converged.",
            MPCStatus.BUDGET: (
                "Some steps stopped at the iteration budget `Options.max_iter` (expected with a small "
                "fixed budget); raise it to solve every step to convergence."
            ),
            MPCStatus.SOLVER_FAILED: (
                "Some steps returned NO_DESCENT (that plan was applied as is) or NON_FINITE (the "
                "previous plan's input was applied). Inspect `steps`, loosen `Options.rtol`, or change `N`."
            ),
            MPCStatus.NON_FINITE: SimStatus.NON_FINITE.message,
        }[self]


@dataclasses.dataclass(frozen=True)
class MPCResult:
    """An MPC-N run: the closed-loop :class:`~freehorizon.simulate.Trajectory`, one :class:`MPCStep`
    per step, the seconds of the first (compiling) solve, and a status."""

    N: int
    trajectory: Trajectory
    steps: tuple[MPCStep, ...]
    compile_seconds: float
    status: MPCStatus

    @property
    def message(self) -> str:
        return self.status.message

    @property
    def solve_seconds(self) -> np.ndarray:
        """[S] seconds of each step's solve (compilation excluded)."""
        return np.array([s.seconds for s in self.steps])


def run_mpc(
    problem: Problem,
    N: int,
    steps: int,
    *,
    plant: Callable | None = None,
    x0=None,
    ws=None,
    options: Options | None = None,
    rule: Rule | None = None,
) -> MPCResult:
    """Run MPC-N on the plant for ``steps`` steps (arguments as :class:`MPC` and
    :func:`freehorizon.simulate.simulate`). Compilation is done and timed before the loop."""
    controller = MPC(problem, N, options=options, rule=rule)
    x_start = problem.x0 if x0 is None else as_vector(x0, "x0", size=problem.state_dim)
    compile_seconds = controller.warmup(x_start)
    traj = simulate(problem, controller, steps, plant=plant, x0=x_start, ws=ws)
    log = tuple(controller.log)
    statuses = {s.status for s in log}
    if traj.status is SimStatus.NON_FINITE:
        status = MPCStatus.NON_FINITE
    elif statuses & {Status.NO_DESCENT, Status.NON_FINITE}:
        status = MPCStatus.SOLVER_FAILED
    elif Status.MAX_ITERATIONS in statuses:
        status = MPCStatus.BUDGET
    else:
        status = MPCStatus.CONVERGED
    return MPCResult(int(N), traj, log, compile_seconds, status)
