"""Test twins: small independent re-implementations and deliberately wrong inputs for the tests."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon.horizon import HorizonResult, acocp_cost
from freehorizon.problem import Problem


def perturbed(result: HorizonResult, problem: Problem, du0) -> HorizonResult:
    """A deliberately wrong plan: ``result`` with us[0] += du0 and xs, costs and J^M re-rolled."""
    sol = result.solution
    us = np.array(sol.us)
    us[0] = us[0] + np.asarray(du0, dtype=np.float64)
    xs = [np.asarray(sol.xs[0])]
    for u in us:
        xs.append(np.asarray(problem.dynamics(jnp.asarray(xs[-1]), jnp.asarray(u))))
    xs = np.stack(xs)
    c = np.asarray(jax.vmap(problem.running_cost)(jnp.asarray(xs[:-1]), jnp.asarray(us)))
    running = float(np.sum(problem.beta ** np.arange(len(c)) * c))
    phi = problem.phi(xs[-1])
    new = dataclasses.replace(sol, xs=xs, us=us, running_cost=running, terminal_cost=phi,
                              total_cost=running + problem.beta**sol.T * phi)
    J_M = acocp_cost(running, phi, sol.T, problem.beta, problem.M)
    return dataclasses.replace(result, solution=new, J_M=J_M)
