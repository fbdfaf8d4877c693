"""Closed-loop simulation: run a policy on a plant and score the run.

For a policy ``u_k = policy(x_k, k)`` and a plant ``x_{k+1} = plant(x_k, u_k) + ws[k]`` (default
plant: the problem's own f; ``ws [S, n]`` an optional additive disturbance), :func:`simulate`
runs S steps from x_0 and returns a :class:`Trajectory`; the actuator saturates: the plant gets,
and the trajectory records, u_k clipped to the problem's box [u_min, u_max] (the identity when
the problem is unbounded)

    xs [S+1, n],  us [S, m],  c [S] = c(xs[k], us[k]),  phi [S+1] = phi(xs[k])

with the paper's score of a policy run to time T, ``J(T) = sum_{k<T} c(x_k, u_k) + phi(x_T)``
(:meth:`Trajectory.cost_to`). Two paths compute the same recursion:

* ``jit=False`` (default): a Python loop over any callable policy (stateful ones too: MPC, a
  re-solving :class:`freehorizon.policy.Policy`), with f, c and phi jitted one step at a time
  and the wall time of every policy call recorded.
* ``jit=True``: one compiled ``lax.scan`` for a JAX-traceable policy and plant (e.g.
  :class:`freehorizon.lqr.LinearPolicy`); compiled once per (f, c, phi, policy, plant, S).

Both stop recording at the first non-finite state or cost (:attr:`SimStatus.NON_FINITE`); the
entries after it are NaN.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon._checks import as_vector, check_int
from freehorizon.problem import Problem

# Module-level caches keyed by the callables themselves: each model compiles once per process.
_JIT: dict = {}
_SCANS: dict = {}


def jitted(fn: Callable) -> Callable:
    """``jax.jit(fn)``, cached per function so each model compiles once per process."""
    out = _JIT.get(fn)
    if out is None:
        out = _JIT[fn] = jax.jit(fn)
    return out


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
    re-solves; microseconds for a pure feedback policy; zeros for a ``jit=True`` run, whose
    steps are one compiled program). Costs are undiscounted; ``M`` is the problem's terminal level.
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
    jit: bool = False,
) -> Trajectory:
    """Run ``u_k = policy(x_k, k)``, ``x_{k+1} = plant(x_k, u_k) + ws[k]`` for ``steps`` steps.

    Args:
      problem: supplies c and phi for the scores, M, and the default plant and x0.
      policy: any callable ``u [m] = policy(x [n], k)``; its ``reset()`` is called first if it
        has one. With ``jit=True`` it must be JAX-traceable (k arrives as a traced integer).
      steps: the number of steps S >= 1.
      plant: ``x_next = plant(x, u)``; default the problem's dynamics. A different function
        injects model mismatch.
      x0: start state; default ``problem.x0``.
      ws: additive disturbance [S, n]; default none.
      jit: run the whole loop as one compiled scan (module docstring).
    """
    steps = check_int(steps, "steps")
    n = problem.state_dim
    x = problem.x0.copy() if x0 is None else as_vector(x0, "x0", size=n)
    if ws is not None:
        ws = np.asarray(ws, dtype=np.float64)
        if ws.shape != (steps, n):
            raise ValueError(f"`ws` must have shape (steps, n) = ({steps}, {n}); got {ws.shape}.")
    plant = problem.dynamics if plant is None else plant
    if hasattr(policy, "reset"):
        policy.reset()
    if jit:
        return _simulate_scan(problem, policy, plant, steps, x, ws)
    return _simulate_loop(problem, policy, jitted(plant), steps, x, ws)


def _simulate_loop(problem: Problem, policy: Callable, plant: Callable, steps: int, x: np.ndarray, ws) -> Trajectory:
    n, m = problem.state_dim, problem.control_dim
    cost = jitted(problem.running_cost)
    phi = jitted(problem.terminal_cost)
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
        u = np.clip(u, problem.u_min, problem.u_max)  # the actuator saturates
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


def _simulate_scan(problem: Problem, policy: Callable, plant: Callable, steps: int, x: np.ndarray, ws) -> Trajectory:
    box = (problem.u_min, problem.u_max) if problem.bounded else None
    key = (plant, problem.running_cost, problem.terminal_cost, policy, steps, ws is not None,
           None if box is None else (box[0].tobytes(), box[1].tobytes()))
    program = _SCANS.get(key)
    if program is None:
        program = jax.jit(_scan_program(plant, problem.running_cost, problem.terminal_cost, policy, steps, box))
        _SCANS[key] = program
    xs, us, c, ph = (np.array(a) for a in program(jnp.asarray(x), None if ws is None else jnp.asarray(ws)))
    finite = np.isfinite(xs[1:]).all(axis=1) & np.isfinite(c)
    status = SimStatus.COMPLETED
    if not finite.all():  # the loop's rule: record through the first non-finite step, NaN after it
        k = int(np.argmin(finite))
        xs[k + 2 :], us[k + 1 :], c[k + 1 :], ph[k + 2 :] = np.nan, np.nan, np.nan, np.nan
        status = SimStatus.NON_FINITE
    return Trajectory(xs, us, c, ph, np.zeros(steps), problem.M, status)


def _scan_program(f: Callable, cost: Callable, phi: Callable, policy: Callable, steps: int, box=None) -> Callable:
    """(x0 [n], ws [S, n] | None) -> (xs [S+1, n], us [S, m], c [S], phi [S+1]) as one scan;
    ``box`` = (u_min, u_max) clips every input (None: unbounded)."""

    def run(x0, ws):
        def stage(x, inputs):
            k, w = inputs
            u = policy(x, k)
            if box is not None:
                u = jnp.clip(u, box[0], box[1])
            x_next = f(x, u)
            if w is not None:
                x_next = x_next + w
            return x_next, (x, u, cost(x, u), phi(x))

        x_end, (xs, us, c, ph) = jax.lax.scan(stage, x0, (jnp.arange(steps), ws), length=steps)
        return jnp.concatenate([xs, x_end[None]]), us, c, jnp.concatenate([ph, phi(x_end)[None]])

    return run
