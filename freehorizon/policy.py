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
forward invariant (assumption A3). The terminal policy is, in this order (:func:`default_terminal`):

1. the problem's own (``Problem.terminal_policy``: e.g. the car's brake in
   :mod:`freehorizon.systems.car`);
2. :func:`lqr_terminal_policy`: u = u_goal - K (x - x_goal), the discrete-time LQR of the
   linearization at the goal (the predecessor paper's choice), from
   :func:`freehorizon.lqr.lqr_terminal`, where that linearization is stabilizable;
3. else (a nonholonomic system: a car, a unicycle at rest cannot move sideways to first order)
   :class:`BrakeToRest`, with a one-time :class:`TerminalPolicyWarning` that names ``terminal=``:

       u = argmin_u |g(f(x, u))|^2,   g(y) = f(y, u_rest) - y   (the motion of y under u_rest)

   the control after which the state no longer moves under the rest control u_rest (the running
   cost's ``u_target``, else 0), by Gauss-Newton in u within the box. On the car this is its brake
   (a = -v / dt, steering 0: a test checks it); on a kinematic unicycle it is u = 0. Like the
   brake, it keeps x in Omega_M when the plan ends near the goal with a small speed (the state
   travels one braking step, then stays); it is not invariant on all of Omega_M. Pass
   ``terminal=`` (any ``u = terminal(x, k)``, e.g. an :class:`freehorizon.mpc.MPC`) or
   ``Problem(terminal_policy=...)`` to choose another, or add ``resolve=Resolve()`` to re-solve
   AC-OCP whenever the state leaves Omega_M after the plan.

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
import warnings
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon._checks import check_int, check_scalar
from freehorizon.horizon import HorizonResult, HorizonStatus, Rule, first_hitting_time
from freehorizon.ilqr import Options, Solution
from freehorizon.lqr import LinearPolicy, NotStabilizableError, lqr_terminal
from freehorizon.problem import Problem

# ----------------------------------------------------------------------------- terminal policies


REST_ITERATIONS = 10  # Gauss-Newton steps of BrakeToRest (the car's motion is linear in a: one suffices)
REST_STEP_SIZES = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.0)  # each step keeps the best of these fractions (0: stay)
REST_DAMPING = 1e-10  # Levenberg term, relative to the largest diagonal entry of J'J: a flat input stays put


class TerminalPolicyWarning(UserWarning):
    """A Policy chose its terminal policy itself (:class:`BrakeToRest`); pass ``terminal=`` to choose one."""


def lqr_terminal_policy(problem: Problem, x_goal=None, u_goal=None) -> LinearPolicy:
    """The LQR policy of the linearization at the goal, from :func:`freehorizon.lqr.lqr_terminal`.

    Raises its :class:`~freehorizon.lqr.NotStabilizableError` (a ValueError) where the
    linearization is not stabilizable (the car at rest): pass a nonlinear terminal policy then,
    ``Policy(..., terminal=...)``, ``Problem(terminal_policy=...)``, or :class:`BrakeToRest`.
    """
    return lqr_terminal(problem, x_goal, u_goal).policy


_REST_PROGRAMS: dict = {}  # one compiled BrakeToRest program per dynamics function


def _rest_program(f: Callable) -> Callable:
    """jit of ``(x, u_rest, u_min, u_max) -> u``: Gauss-Newton on r(u) = g(f(x, u)), g(y) = f(y, u_rest) - y."""
    program = _REST_PROGRAMS.get(f)
    if program is not None:
        return program

    def motion(x, u, u_rest):
        y = f(x, u)
        return f(y, u_rest) - y

    jac = jax.jacfwd(motion, argnums=1)
    fractions = jnp.asarray(REST_STEP_SIZES)

    def run(x, u_rest, u_min, u_max):
        def gauss_newton_step(_, u):
            r, J = motion(x, u, u_rest), jac(x, u, u_rest)  # r [n], J [n, m]
            JtJ = J.T @ J
            mu = REST_DAMPING * (1.0 + jnp.max(jnp.diag(JtJ)))
            du = -jnp.linalg.solve(JtJ + mu * jnp.eye(u.shape[0]), J.T @ r)
            tries = jnp.clip(u[None, :] + fractions[:, None] * du[None, :], u_min, u_max)
            costs = jax.vmap(lambda v: jnp.sum(motion(x, v, u_rest) ** 2))(tries)
            return tries[jnp.argmin(jnp.where(jnp.isfinite(costs), costs, jnp.inf))]

        return jax.lax.fori_loop(0, REST_ITERATIONS, gauss_newton_step, jnp.clip(u_rest, u_min, u_max))

    program = _REST_PROGRAMS[f] = jax.jit(run)
    return program


@dataclasses.dataclass(frozen=True, eq=False)
class BrakeToRest:
    """u = argmin_u |f(f(x, u), u_rest) - f(x, u)|^2 within [u_min, u_max]: come to rest in one step.

    The control after which the state no longer moves under ``u_rest`` (where one step cannot
    stop it, the least motion). Solved by :data:`REST_ITERATIONS` Gauss-Newton steps from
    u_rest, each keeping the best of the step fractions :data:`REST_STEP_SIZES`, so u is a pure
    function of x; an input the motion does not depend on (the car's steering at a stop) stays
    at u_rest. ``dynamics``: f(x [n], u [m]) -> [n], JAX-traceable; ``u_rest`` [m];
    ``u_min``, ``u_max`` [m] the box. :meth:`of` builds it for a Problem. ``k`` is ignored.
    """

    dynamics: Callable
    u_rest: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray

    @classmethod
    def of(cls, problem: Problem) -> "BrakeToRest":
        """For ``problem``: its f and box, u_rest = the running cost's ``u_target`` (else 0) in the box."""
        u_rest = getattr(problem.running_cost, "u_target", None)
        u_rest = np.zeros(problem.control_dim) if u_rest is None else np.asarray(u_rest, dtype=np.float64)
        if u_rest.shape != (problem.control_dim,):
            u_rest = np.zeros(problem.control_dim)
        return cls(problem.dynamics, np.clip(u_rest, problem.u_min, problem.u_max), problem.u_min, problem.u_max)

    def __call__(self, x, k=None) -> np.ndarray:
        program = _rest_program(self.dynamics)
        return np.asarray(program(jnp.asarray(x, jnp.float64), jnp.asarray(self.u_rest), jnp.asarray(self.u_min),
                                  jnp.asarray(self.u_max)))


_WARNED: set = set()  # (problem name, reason): each default choice is announced once per process


def default_terminal(problem: Problem) -> Callable:
    """``problem.terminal_policy`` when it has one, else the LQR policy at the goal, else :class:`BrakeToRest`.

    The goal is the running cost's ``x_target`` / ``u_target`` (see :func:`freehorizon.lqr.lqr_terminal`).
    Where no LQR policy exists (its ValueError: a linearization that is not stabilizable, as for
    every nonholonomic system, no ``x_target``, a goal that is no equilibrium), the policy brakes
    to rest and a :class:`TerminalPolicyWarning`, once per problem name and reason, says so and
    names ``terminal=``.
    """
    if problem.terminal_policy is not None:
        return problem.terminal_policy
    try:
        return lqr_terminal_policy(problem)
    except ValueError as exc:
        rest = BrakeToRest.of(problem)
        reason = ("its linearization at the goal is not stabilizable" if isinstance(exc, NotStabilizableError)
                  else str(exc).split(". ")[0].rstrip("."))
        key = (problem.name, type(exc).__name__, reason)
        if key not in _WARNED:
            _WARNED.add(key)
            warnings.warn(TerminalPolicyWarning(
                f"Problem {problem.name!r} has no terminal policy and no LQR one ({reason}). After T* the "
                f"Policy brakes to rest: freehorizon.policy.BrakeToRest, the control after which the state no "
                f"longer moves under u_rest = {rest.u_rest.tolist()} (on a car: a = -v / dt). To choose "
                "another, pass `terminal=` (Policy.from_horizon(problem, res, terminal=pi), any u = pi(x, k)) "
                "or Problem(terminal_policy=pi); add `resolve=Resolve()` to re-solve when x leaves Omega_M."
            ), stacklevel=3)
        return rest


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
      terminal: ``u = terminal(x, k)`` for k >= T*; default :func:`default_terminal` (the
        problem's own, the LQR policy, else :class:`BrakeToRest` with a one-time warning).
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
