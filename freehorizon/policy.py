"""A closed-loop controller from an AC-OCP solution, and the simulator loop that runs it.

The plan (xs [T*+1, n], us [T*, m], K [T*, m, n]) is the FH-OCP solution at the first hitting
time T* of Omega_M = {phi <= M} (:func:`freehorizon.first_hitting_time`). The policy is

    u = policy(x, k) = us[k] + K[k] (x - xs[k])      for 0 <= k < T*   (time-varying LQR about the plan)
    u = policy(x, k) = terminal(x, k)                 for k >= T*       (keeps x in Omega_M)

With no noise and no model mismatch the plant follows the plan exactly (x_k = xs[k], so the
feedback term is zero). After T* the paper only needs *some* policy pi that keeps Omega_M
forward invariant (assumption A3); this module supplies two:

* :func:`lqr_terminal_policy`: u = u_goal - K (x - x_goal), the discrete-time LQR of the
  linearization at the goal (the predecessor paper's choice), from :func:`freehorizon.lqr.lqr_terminal`.
  It exists only where that linearization is stabilizable; its PBH check raises otherwise.
* :class:`BrakeToStop`: the car's. The car's linearization at rest is *not* stabilizable (at
  v = 0 the heading and the lateral position cannot be moved), so no LQR exists. Inside
  Omega_M the position is within about 0.01 m of the target and the speed within 0.1 m/s, and
  heading is free, so the terminal policy stops the car: a = -v / tau, steering 0. With
  tau = dt the speed is exactly 0 after one step (Euler with the input held), the car travels
  |v| dt (1 + 1/100) / 2 <= 0.0051 m while braking (100 Euler substeps) and then never moves again. This keeps x in Omega_M when
  the position error at T* is small (it is about 1e-4 m on the paper's two cases: checked over
  500 steps in tests/test_mpc_policy.py); it is *not* invariant on all of Omega_M (a state on
  the boundary moving outward can leave by the braking distance). Zero steering rather than the
  last steering: at v = 0 steering does nothing and would cost 0.5 R delta^2 every step.

Optional *event-triggered re-solve* (:class:`Resolve`): when, after the plan ends, the state is
outside Omega_M, or when within the plan ``||x - xs[k]||_2 > drift_tol``, the policy solves
AC-OCP again from the current state (``first_hitting_time(problem.replace(x0=x), ...)``) and
follows the new plan (time shifted to start at the current k). Such a policy is stateful:
:meth:`Policy.reset` returns it to the original plan, and :func:`simulate` calls it.

:func:`simulate` is the loop for any policy ``u = policy(x, k)`` and any plant
``x_next = plant(x, u)`` (default: the problem's own dynamics), with an optional additive
disturbance ``ws [steps, n]``: ``x_{k+1} = plant(x_k, u_k) + ws[k]``.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from typing import Callable

import jax
import numpy as np

from freehorizon.horizon import HorizonResult, first_hitting_time
from freehorizon.ilqr import Options, Solution
from freehorizon.lqr import LQRTerminal, lqr_terminal
from freehorizon.problem import Problem, as_vector, check_scalar

# ----------------------------------------------------------------------------- jitted callables

_JIT: dict = {}


def jitted(fn: Callable) -> Callable:
    """``jax.jit(fn)``, cached per function so each model compiles once per process."""
    out = _JIT.get(fn)
    if out is None:
        out = _JIT[fn] = jax.jit(fn)
    return out


# ----------------------------------------------------------------------------- terminal policies


@dataclasses.dataclass(frozen=True)
class BrakeToStop:
    """u[accel_index] = -x[speed_index] / tau, every other input 0 (see the module docstring).

    For the car: ``BrakeToStop(speed_index=3, accel_index=0, control_dim=2, tau=0.1)``
    (:func:`car_terminal`). tau = dt stops the car in one step.
    """

    speed_index: int
    accel_index: int
    control_dim: int
    tau: float

    def __post_init__(self):
        if not self.tau > 0:
            raise ValueError(f"`tau` must be > 0; got {self.tau!r}")
        if not 0 <= self.accel_index < self.control_dim:
            raise ValueError(f"`accel_index` must lie in [0, control_dim = {self.control_dim}); got {self.accel_index}")

    def __call__(self, x, k: int = 0) -> np.ndarray:
        u = np.zeros(self.control_dim)
        u[self.accel_index] = -float(x[self.speed_index]) / self.tau
        return u


def car_terminal() -> BrakeToStop:
    """The car's terminal policy: brake to a stop in one step (a = -v / dt), steering 0."""
    from freehorizon.systems import car

    return BrakeToStop(speed_index=3, accel_index=0, control_dim=2, tau=car.DT)


@dataclasses.dataclass(frozen=True, eq=False)
class LinearTerminal:
    """u = u_goal - K (x - x_goal) in NumPy, from :func:`freehorizon.lqr.lqr_terminal` (kept as ``lqr``)."""

    K: np.ndarray
    x_goal: np.ndarray
    u_goal: np.ndarray
    lqr: LQRTerminal

    def __call__(self, x, k: int = 0) -> np.ndarray:
        return self.u_goal - self.K @ (np.asarray(x, dtype=np.float64) - self.x_goal)


def lqr_terminal_policy(problem: Problem, x_goal=None, u_goal=None) -> LinearTerminal:
    """The LQR policy of the linearization at the goal, from :func:`freehorizon.lqr.lqr_terminal`.

    Raises its :class:`~freehorizon.lqr.NotStabilizableError` (a ValueError) where the
    linearization is not stabilizable (the car at rest): pass a nonlinear terminal policy then,
    e.g. :func:`car_terminal` or an MPC controller.
    """
    lqr = lqr_terminal(problem, x_goal, u_goal)
    return LinearTerminal(np.asarray(lqr.K), np.asarray(lqr.x_goal), np.asarray(lqr.u_goal), lqr)


def default_terminal(problem: Problem) -> Callable:
    """The car's :class:`BrakeToStop` for car problems, else the LQR policy at the goal.

    The goal is the running cost's ``x_target`` / ``u_target`` (see :func:`freehorizon.lqr.lqr_terminal`);
    raises a ValueError asking for ``terminal=`` when there is none or no LQR exists.
    """
    from freehorizon.systems import car

    if problem.dynamics is car.car_dynamics:
        return car_terminal()
    return lqr_terminal_policy(problem)


# ----------------------------------------------------------------------------- the policy


@dataclasses.dataclass(frozen=True)
class Resolve:
    """When and how a :class:`Policy` re-solves AC-OCP from the current state.

    on_exit: re-solve when the plan has ended and x is outside Omega_M. drift_tol: re-solve
    when, within the plan, ||x - xs[k]||_2 exceeds it (None: never). T_max, T_min, mode,
    options: passed to :func:`freehorizon.first_hitting_time` (keep T_max equal to the original
    search's so the compiled program is reused). max_resolves: a cap on re-solves per run
    (None: no cap).
    """

    on_exit: bool = True
    drift_tol: float | None = None
    T_max: int = 150
    T_min: int = 1
    mode: str = "exact"
    options: Options | None = None
    max_resolves: int | None = None

    def __post_init__(self):
        if self.drift_tol is not None:
            check_scalar(self.drift_tol, "drift_tol", positive=True)
        if self.mode not in ("exact", "grid"):
            raise ValueError(f"`mode` must be 'exact' or 'grid'; got {self.mode!r}")
        if self.max_resolves is not None and self.max_resolves < 0:
            raise ValueError(f"`max_resolves` must be >= 0 or None; got {self.max_resolves!r}")


@dataclasses.dataclass(frozen=True)
class ResolveEvent:
    """One re-solve: at step k, why ('exit' or 'drift'), the new T* (None if not reached), seconds."""

    k: int
    reason: str
    T_star: int | None
    status: str
    seconds: float


class Policy:
    """u = policy(x, k): the plan with its feedback gains, then a terminal policy (module docstring).

    Args:
      problem: the Problem the plan solves (its M defines Omega_M for re-solves).
      solution: the FH-OCP :class:`~freehorizon.Solution` at T* (``HorizonResult.solution``).
      terminal: ``u = terminal(x, k)`` for k >= T*; default :func:`default_terminal`.
      resolve: a :class:`Resolve` rule, or None for no re-solve (then the policy is a pure
        function of (x, k)).
      feedback: False drops the gains (u = us[k], open loop).

    ``policy.events`` lists the re-solves since the last :meth:`reset`.
    """

    def __init__(
        self,
        problem: Problem,
        solution: Solution,
        *,
        terminal: Callable | None = None,
        resolve: Resolve | None = None,
        feedback: bool = True,
    ):
        if not isinstance(problem, Problem):
            raise TypeError(f"`problem` must be a freehorizon.Problem; got {type(problem).__name__}")
        if not isinstance(solution, Solution):
            raise TypeError(f"`solution` must be a freehorizon.Solution; got {type(solution).__name__}")
        if solution.xs.shape[1] != problem.state_dim or solution.us.shape[1] != problem.control_dim:
            raise ValueError("`solution` does not match `problem`'s state and control sizes.")
        if resolve is not None and not isinstance(resolve, Resolve):
            raise TypeError(f"`resolve` must be a freehorizon.policy.Resolve or None; got {resolve!r}")
        self.problem = problem
        self.solution = solution
        self.terminal = default_terminal(problem) if terminal is None else terminal
        if not callable(self.terminal):
            raise TypeError(f"`terminal` must be callable u = terminal(x, k); got {terminal!r}")
        self.resolve = resolve
        self.feedback = bool(feedback)
        self.reset()

    @classmethod
    def from_horizon(cls, problem: Problem, result: HorizonResult, **kwargs) -> "Policy":
        """The policy of an AC-OCP result; raises if the search did not reach Omega_M."""
        if result.T_star is None:
            raise ValueError(f"`result` did not reach Omega_M ({result.message}); there is no plan to follow.")
        return cls(problem, result.solution, **kwargs)

    @property
    def T_star(self) -> int:
        """The length of the original plan."""
        return self.solution.T

    def reset(self) -> None:
        """Back to the original plan, starting at k = 0; clears ``events``; resets the terminal policy."""
        if hasattr(self.terminal, "reset"):
            self.terminal.reset()
        self._plan = self.solution
        self._k0 = 0
        self.events: list[ResolveEvent] = []

    def plan_index(self, k: int) -> int:
        """j = k - (start of the current plan); j >= plan length means the terminal policy acts."""
        return k - self._k0

    def __call__(self, x, k: int) -> np.ndarray:
        if k < 0:
            raise ValueError(f"`k` must be >= 0; got {k}")
        x = np.asarray(x, dtype=np.float64)
        if self.resolve is not None:
            self._maybe_resolve(x, k)
        plan = self._plan
        j = k - self._k0
        if j >= plan.T:
            return np.asarray(self.terminal(x, k), dtype=np.float64)
        if not self.feedback:
            return plan.us[j].copy()
        return plan.us[j] + plan.K[j] @ (x - plan.xs[j])

    def _maybe_resolve(self, x: np.ndarray, k: int) -> None:
        rule = self.resolve
        if rule.max_resolves is not None and len(self.events) >= rule.max_resolves:
            return
        j = k - self._k0
        reason = None
        if j >= self._plan.T:
            if rule.on_exit and self.problem.phi(x) > self.problem.M:
                reason = "exit"
        elif rule.drift_tol is not None and np.linalg.norm(x - self._plan.xs[j]) > rule.drift_tol:
            reason = "drift"
        if reason is None:
            return
        t0 = time.perf_counter()
        result = first_hitting_time(
            self.problem.replace(x0=x), rule.T_max, mode=rule.mode, T_min=rule.T_min, options=rule.options
        )
        seconds = time.perf_counter() - t0
        self.events.append(ResolveEvent(k, reason, result.T_star, result.status.value, seconds))
        # Not reached within T_max: follow the last horizon tried anyway (logged as not reached).
        self._plan = result.solution
        self._k0 = k


# ----------------------------------------------------------------------------- the simulator loop


class SimStatus(enum.Enum):
    COMPLETED = "completed"
    NON_FINITE = "non_finite"

    @property
    def message(self) -> str:
        return {
            SimStatus.COMPLETED: "Ran every step.",
            SimStatus.NON_FINITE: (
                "The state or input became NaN/inf and the run stopped early: the policy diverged on "
                "this plant. Check the plant, shrink the disturbance, or use a stabilizing policy."
            ),
        }[self]


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A closed-loop run: xs [S+1, n], us [S, m], c [S] = c(xs[k], us[k]), phi [S+1] = phi(xs[k]).

    policy_seconds [S]: wall time of each ``policy(x, k)`` call (the solver time of MPC and of
    re-solves; microseconds for a pure feedback policy). Costs are undiscounted; ``M`` is the
    problem's terminal level.
    """

    xs: np.ndarray
    us: np.ndarray
    c: np.ndarray
    phi: np.ndarray
    policy_seconds: np.ndarray
    M: float
    status: SimStatus

    @property
    def steps(self) -> int:
        return int(self.us.shape[0])

    def cost_to(self, T: int) -> float:
        """sum_{k<T} c(x_k, u_k) + phi(x_T): the paper's score of a policy run to time T."""
        if not 0 <= T <= self.steps:
            raise ValueError(f"`T` must lie in [0, {self.steps}]; got {T}")
        return float(np.sum(self.c[:T]) + self.phi[T])

    def entry_time(self, *, grid_step: int = 1) -> int | None:
        """The first T (a multiple of grid_step) with phi(x_T) <= M; None if never."""
        Ts = np.arange(0, self.steps + 1, grid_step)
        hit = Ts[self.phi[Ts] <= self.M]
        return int(hit[0]) if hit.size else None

    def fraction_in_set_after(self, k: int | None) -> float | None:
        """The fraction of steps T > k with phi(x_T) <= M (None if k is None or nothing follows)."""
        if k is None or k >= self.steps:
            return None
        return float(np.mean(self.phi[k + 1 :] <= self.M))

    def seconds_until(self, T: int | None) -> float:
        """Policy wall time spent over steps k < T (all steps if T is None)."""
        return float(np.sum(self.policy_seconds if T is None else self.policy_seconds[:T]))


def simulate(
    problem: Problem,
    policy: Callable,
    steps: int,
    *,
    plant: Callable | None = None,
    x0=None,
    ws=None,
) -> Trajectory:
    """Run ``u_k = policy(x_k, k)``, ``x_{k+1} = plant(x_k, u_k) + ws[k]`` for ``steps`` steps.

    Args:
      problem: supplies c and phi for the scores, M, and the default plant and x0.
      policy: any callable ``u [m] = policy(x [n], k)``; its ``reset()`` is called first if it has one.
      steps: the number of steps S >= 1.
      plant: ``x_next = plant(x, u)``; default the problem's dynamics (jitted). A different
        function injects model mismatch.
      x0: start state; default ``problem.x0``.
      ws: additive disturbance [S, n]; default none.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"`steps` must be an integer >= 1; got {steps!r}")
    n, m = problem.state_dim, problem.control_dim
    plant = jitted(problem.dynamics) if plant is None else plant
    x = problem.x0.copy() if x0 is None else as_vector(x0, "x0", size=n)
    if ws is not None:
        ws = np.asarray(ws, dtype=np.float64)
        if ws.shape != (steps, n):
            raise ValueError(f"`ws` must have shape (steps, n) = ({steps}, {n}); got {ws.shape}.")
    cost = jitted(problem.running_cost)
    phi = jitted(problem.terminal_cost)
    if hasattr(policy, "reset"):
        policy.reset()
    xs = np.full((steps + 1, n), np.nan)
    us = np.full((steps, m), np.nan)
    c = np.full(steps, np.nan)
    ph = np.full(steps + 1, np.nan)
    secs = np.zeros(steps)
    xs[0] = x
    ph[0] = float(phi(x))
    status = SimStatus.COMPLETED
    for k in range(steps):
        t0 = time.perf_counter()
        u = np.asarray(policy(x, k), dtype=np.float64)
        secs[k] = time.perf_counter() - t0
        if u.shape != (m,):
            raise ValueError(f"`policy` must return an input of shape ({m},); got {u.shape} at k = {k}.")
        us[k] = u
        c[k] = float(cost(x, u))
        x = np.asarray(plant(x, u), dtype=np.float64)
        if ws is not None:
            x = x + ws[k]
        xs[k + 1] = x
        ph[k + 1] = float(phi(x))
        if not (np.all(np.isfinite(x)) and np.isfinite(c[k])):
            status = SimStatus.NON_FINITE
            break
    return Trajectory(xs, us, c, ph, secs, problem.M, status)
