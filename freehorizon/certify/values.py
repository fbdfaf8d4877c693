"""The plan's values V_k and fresh AC-OCP values J^M(xs[k+1]): what the certificates compare."""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon.horizon import AUTHORS_RULE, HorizonResult, Rule, acocp_cost, first_hitting_time
from freehorizon.ilqr import Options
from freehorizon.problem import Problem
from freehorizon.progress import Progress, report

# The certificates' default rule: every horizon from zero controls alone. Path-independent, and
# one solve per horizon: each certificate runs many fresh searches, and more starts multiply them.
COLD = dataclasses.replace(AUTHORS_RULE, warm="cold")


def _costs(problem: Problem, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
    """c(xs[k], us[k]) for k < T, undiscounted: [T]."""
    return np.asarray(jax.vmap(problem.running_cost)(jnp.asarray(xs[:-1]), jnp.asarray(us)))


def plan_values(problem: Problem, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
    """V_k = acocp_cost(sum_{j>=k} beta^(j-k) c_j, phi(x_T), T - k, beta, M) along a plan: [T+1].

    Accumulated backwards from V_T = acocp_cost(0, phi(x_T), 0, beta, M) by V_k = c_k + beta V_{k+1}.
    """
    c = _costs(problem, xs, us)
    T = us.shape[0]
    V = np.empty(T + 1)
    V[T] = acocp_cost(0.0, problem.phi(xs[T]), 0, problem.beta, problem.M)
    for k in range(T - 1, -1, -1):
        V[k] = c[k] + problem.beta * V[k + 1]
    return V


@dataclasses.dataclass(frozen=True)
class FreshValue:
    """J^M(x) from a fresh search: k (the plan step of x), T_star (None: Omega_M not reached), J_M."""

    k: int
    T_star: int | None
    J_M: float | None
    x: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class FreshSearch:
    """How the fresh searches ran: from xs[k+1], ``rule`` with T_min = max(1, T* - k - 1 - window)
    (T_min = 1 when ``window`` is None; ``rule.T_min`` is stored as 1), every one up to ``T_max``."""

    rule: Rule
    window: int | None
    T_max: int


@dataclasses.dataclass(frozen=True)
class ValueSamples:
    """Fresh AC-OCP values at xs[k+1] for the sampled steps k, with the rule that produced them.

    steps [S]; V [T*+1] the plan values; c [T*] the stage costs; fresh: one FreshValue per step
    (for x = xs[k+1]); search: how the fresh searches ran.
    """

    steps: tuple[int, ...]
    V: tuple[float, ...]
    c: tuple[float, ...]
    fresh: tuple[FreshValue, ...]
    search: FreshSearch
    T_star: int
    beta: float


def default_steps(T_star: int, every: int = 5) -> tuple[int, ...]:
    """k = 0, every, 2 every, ... and T* - 2 (the last step whose successor is outside Omega_M)."""
    ks = set(range(0, max(T_star - 1, 1), every))
    if T_star >= 2:
        ks.add(T_star - 2)
    return tuple(sorted(ks))


def fresh_values(
    problem: Problem,
    result: HorizonResult,
    *,
    steps: Sequence[int] | None = None,
    T_max: int | None = None,
    rule: Rule = COLD,
    window: int | None = None,
    options: Options | None = None,
    progress: Progress | None = None,
) -> ValueSamples:
    """Solve AC-OCP afresh from xs[k+1] for each k in ``steps`` (default :func:`default_steps`).

    Every fresh search is :func:`first_hitting_time` under ``rule`` (an exact scan) with its
    T_min replaced: ``window`` None searches T = 1, 2, ... (the full first-hitting-time search),
    an integer searches T >= max(1, T* - k - 1 - window). ``T_max`` (default ``result.T_max``)
    is shared by all searches, so they compile once. ``progress`` receives
    ``ProgressEvent("certify: fresh", i, len(steps), info, data=FreshValue)``.
    """
    _check_result(result)
    _check_exact(rule)
    sol = result.solution
    T_star = int(result.T_star)
    steps = default_steps(T_star) if steps is None else tuple(sorted(int(k) for k in steps))
    if any(k < 0 or k >= T_star - 1 for k in steps) and T_star > 1:
        raise ValueError(f"`steps` must lie in [0, T* - 2] = [0, {T_star - 2}]; got {steps}")
    T_max = int(result.T_max if T_max is None else T_max)
    V = plan_values(problem, sol.xs, sol.us)
    c = _costs(problem, sol.xs, sol.us)
    fresh = []
    for k in steps:
        x_next = sol.xs[k + 1]
        remaining = T_star - k - 1
        T_min = 1 if window is None else max(1, remaining - int(window))
        T_hi = max(T_max, T_min)
        r = first_hitting_time(problem.replace(x0=x_next), T_hi, rule=dataclasses.replace(rule, T_min=T_min),
                               options=options)
        fresh.append(FreshValue(k, r.T_star, r.J_M, tuple(float(v) for v in x_next)))
        report(progress, "certify: fresh", len(fresh), len(steps), f"k={k} T*={r.T_star}", fresh[-1])
    search = FreshSearch(dataclasses.replace(rule, T_min=1), window, T_max)
    return ValueSamples(steps, tuple(V), tuple(c), tuple(fresh), search, T_star, problem.beta)


def _check_exact(rule: Rule) -> None:
    if not isinstance(rule, Rule):
        raise TypeError(f"`rule` must be a freehorizon.Rule; got {rule!r}")
    if not rule.exact:
        raise ValueError(f"`rule` must be an exact scan (grid_step=None) for a certificate; got {rule}")


def _check_result(result: HorizonResult) -> None:
    if not isinstance(result, HorizonResult):
        raise TypeError(f"`result` must be a freehorizon.HorizonResult; got {type(result).__name__}")
    if result.T_star is None:
        raise ValueError(f"`result` did not reach Omega_M ({result.status.name}): there is no plan to certify.")
