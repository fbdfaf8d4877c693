"""The FH-OCP objective written out in JAX (the slow, obvious twin of the solver's rollout)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def total_cost(problem):
    """J(us) = sum_{k<T} c(xs[k], us[k]) + phi(xs[T]) from problem.x0 (beta = 1), differentiable in us."""

    def J(us):
        def step(x, u):
            return problem.dynamics(x, u), problem.running_cost(x, u)

        xT, cs = jax.lax.scan(step, jnp.asarray(problem.x0), us)
        return jnp.sum(cs) + problem.terminal_cost(xT)

    return J
