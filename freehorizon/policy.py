"""A closed-loop controller from an AC-OCP solution.

The plan (xs [T*+1, n], us [T*, m], K [T*, m, n]) is the FH-OCP solution at the first hitting
time T* of Omega_M = {phi <= M} (:func:`freehorizon.first_hitting_time`). The policy is

    u = policy(x, k) = us[k] + K[k] (x - xs[k])      for 0 <= k < T*   (time-varying LQR about the plan)
    u = policy(x, k) = terminal(x, k)                 for k >= T*       (keeps x in Omega_M)

and every u is clipped to the problem's box [u_min, u_max] (the identity when unbounded). The
plan's gains of a control clamped at its bound are zero (the box-constrained sweep), so the
feedback moves only the free controls and the clip saturates them the way the solver's forward
pass does. With no noise and no model mismatch the plant follows the plan exactly (x_k = xs[k],
so the feedback term is zero). After T* the paper only needs *some* policy pi that keeps Omega_M
forward invariant (assumption A3). The terminal policy is the problem's own
(``Problem.terminal_policy``: a system whose goal admits no LQR brings one, e.g. the car's
brake in :mod:`freehorizon.systems.car`), else :func:`lqr_terminal_policy`: u = u_goal - K (x -
x_goal), the discrete-time LQR of the linearization at the goal (the predecessor paper's
choice), from :func:`freehorizon.lqr.lqr_terminal`. That exists only where the linearization is
stabilizable; its PBH check raises otherwise.

Optional *event-triggered re-solve* (:class:`Resolve`): when, after the plan ends, the state is
outside Omega_M, or when within the plan ``||x - xs[k]||_2 > drift_tol``, the policy solves
AC-OCP again from the current state (``first_hitting_time(problem.replace(x0=x), ...)``) and
follows the new plan (time shifted to start at the current k). Such a policy is stateful:
:meth:`Policy.reset` returns it to the original plan, and :func:`freehorizon.simulate.simulate`
calls it.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from freehorizon._checks import check_int, check_scalar
from freehorizon.horizon import HorizonResult, HorizonStatus, Rule, first_hitting_time
from freehorizon.ilqr import Options, Solution
from freehorizon.lqr import LinearPolicy, lqr_terminal
from freehorizon.problem import Problem

# ----------------------------------------------------------------------------- terminal policies


def lqr_terminal_policy(problem: Problem, x_goal=None, u_goal=None) -> LinearPolicy:
    """The LQR policy of the linearization at the goal, from :func:`freehorizon.lqr.lqr_terminal`.

    Raises its :class:`~freehorizon.lqr.NotStabilizableError` (a ValueError) where the
    linearization is not stabilizable (the car at rest): pass a nonlinear terminal policy then,
    e.g. ``Problem(terminal_policy=...)`` or an MPC controller.
    """
    return lqr_terminal(problem, x_goal, u_goal).policy


def default_terminal(problem: Problem) -> Callable:
    """``problem.terminal_policy`` when the problem has one, else the LQR policy at the goal.

    The goal is the running cost's ``x_target`` / ``u_target`` (see :func:`freehorizon.lqr.lqr_terminal`);
    raises a ValueError asking for ``terminal=`` when there is none or no LQR exists.
    """
    if problem.terminal_policy is not None:
        return problem.terminal_policy
    return lqr_terminal_policy(problem)


# ----------------------------------------------------------------------------- the policy


@dataclasses.dataclass(frozen=True)
class Resolve:
    """When and how a :class:`Policy` re-solves AC-OCP from the current state.

    on_exit: re-solve when the plan has ended and x is outside Omega_M. drift_tol: re-solve
    when, within the plan, ||x - xs[k]||_2 exceeds it (None: never). T_max, rule, options:
    the re-solve is ``first_hitting_time(problem.replace(x0=x), T_max, rule=rule,
    options=options)`` (keep T_max equal to the original search's so the compiled program is
    reused; ``Rule(grid_step=10)`` re-solves on the paper's grid). ``rule=None`` re-solves under
    the rule of the plan's own search (``Policy.from_horizon``: ``result.rule``; else ``Rule()``),
    so the closed loop picks branches, starts and restarts exactly as the plan did. max_resolves: a cap on
    re-solves per run (None: no cap).
    """

    on_exit: bool = True
    drift_tol: float | None = None
    T_max: int = 150
    rule: Rule | None = None
    options: Options | None = None
    max_resolves: int | None = None

    def __post_init__(self):
        if self.drift_tol is not None:
            check_scalar(self.drift_tol, "drift_tol", positive=True)
        check_int(self.T_max, "T_max")
        if self.rule is not None and not isinstance(self.rule, Rule):
            raise TypeError(f"`rule` must be a freehorizon.horizon.Rule or None; got {self.rule!r}")
        if self.options is not None and not isinstance(self.options, Options):
            raise TypeError(f"`options` must be a freehorizon.Options or None; got {self.options!r}")
        if self.max_resolves is not None:
            check_int(self.max_resolves, "max_resolves", min=0)


@dataclasses.dataclass(frozen=True)
class ResolveEvent:
    """One re-solve: at step k, why ('exit' or 'drift'), the new T* (None if not reached), the
    search's status and its seconds."""

    k: int
    reason: str
    T_star: int | None
    status: HorizonStatus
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
      rule: the :class:`~freehorizon.horizon.Rule` the plan was found under (``from_horizon``
        passes ``result.rule``): re-solves use it when ``resolve.rule`` is None.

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
        rule: Rule | None = None,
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
        if rule is not None and not isinstance(rule, Rule):
            raise TypeError(f"`rule` must be a freehorizon.horizon.Rule or None; got {rule!r}")
        self.rule = Rule() if rule is None else rule
        self.feedback = bool(feedback)
        self.reset()

    @classmethod
    def from_horizon(cls, problem: Problem, result: HorizonResult, **kwargs) -> "Policy":
        """The policy of an AC-OCP result; raises if the search did not reach Omega_M."""
        if result.T_star is None:
            raise ValueError(f"`result` did not reach Omega_M ({result.message}); there is no plan to follow.")
        return cls(problem, result.solution, **dict(dict(rule=result.rule), **kwargs))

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

    def __call__(self, x, k: int) -> np.ndarray:
        k = check_int(k, "k", min=0)
        x = np.asarray(x, dtype=np.float64)
        if self.resolve is not None:
            self._maybe_resolve(x, k)
        plan = self._plan
        j = k - self._k0  # the index into the current plan; j >= its length: the terminal policy acts
        if j >= plan.T:
            u = np.asarray(self.terminal(x, k), dtype=np.float64)
        elif not self.feedback:
            u = plan.us[j].copy()
        else:
            u = plan.us[j] + plan.K[j] @ (x - plan.xs[j])
        return np.clip(u, self.problem.u_min, self.problem.u_max)

    def _maybe_resolve(self, x: np.ndarray, k: int) -> None:
        when = self.resolve
        if when.max_resolves is not None and len(self.events) >= when.max_resolves:
            return
        j = k - self._k0
        reason = None
        if j >= self._plan.T:
            if when.on_exit and self.problem.phi(x) > self.problem.M:
                reason = "exit"
        elif when.drift_tol is not None and np.linalg.norm(x - self._plan.xs[j]) > when.drift_tol:
            reason = "drift"
        if reason is None:
            return
        t0 = time.perf_counter()
        rule = self.rule if when.rule is None else when.rule
        result = first_hitting_time(self.problem.replace(x0=x), when.T_max, rule=rule, options=when.options)
        seconds = time.perf_counter() - t0
        self.events.append(ResolveEvent(k, reason, result.T_star, result.status, seconds))
        # Not reached within T_max: follow the last horizon tried anyway (logged as not reached).
        self._plan = result.solution
        self._k0 = k
