"""crocoddyl's unicycle (``crocoddyl.ActionModelUnicycle``), as a freehorizon problem.

    state x = [p_x, p_y, theta], input u = [v, w] (forward and angular speed)
    x_next = f(x, u) = x + dt * (v cos(theta), v sin(theta), w)      (one forward Euler step)
    c(x, u) = 0.5 |w_x x|^2 + 0.5 |w_u u|^2 = 0.5 x'(w_x^2 I)x + 0.5 u'(w_u^2 I)u
    phi(x)  = 0.5 |w_x x|^2                                         (crocoddyl's terminal node)

crocoddyl builds the cost from a residual r = (w_x x, w_u u) and sets cost = 0.5 r'r, so its
``cost_weights = (w_x, w_u) = (10, 1)`` are *square roots* of the quadratic weights:
Q = S = 100 I, R = I here. The running cost is not multiplied by dt, the target is the origin,
and the terminal node (``calc(data, x)``, no input) keeps only the state residual. These match
crocoddyl 3.2.1's ``ActionModelUnicycle`` (defaults dt = 0.1, cost_weights = (10, 1)); its
benchmark starts from x0 = (1, 0, 0) with zero controls. ``M`` is this project's choice
(crocoddyl has no terminal set): phi <= 0.1 means |x| <= about 0.045.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from freehorizon._checks import as_vector, check_scalar
from freehorizon.costs import quadratic_running_cost, quadratic_terminal_cost
from freehorizon.problem import Problem

DT = 0.1
COST_WEIGHTS = (10.0, 1.0)
X0 = np.array([1.0, 0.0, 0.0])
M = 0.1


def unicycle_ode(x, u):
    """Continuous-time unicycle: xdot for x = [p_x, p_y, theta], u = [v, w]."""
    theta = x[2]
    v, w = u
    return jnp.stack([v * jnp.cos(theta), v * jnp.sin(theta), w])


@functools.lru_cache(maxsize=None)
def unicycle_dynamics(dt: float):
    """f(x, u) = x + dt * unicycle_ode(x, u); one function object per dt (one compiled program)."""

    def step(x, u):
        return x + dt * unicycle_ode(x, u)

    return step


def _costs(w_x: float, w_u: float):
    """(c, phi) for the weights; pytrees, so other weights reuse the compiled program."""
    target = np.zeros(3)
    running = quadratic_running_cost(w_x**2 * np.eye(3), w_u**2 * np.eye(2), target)
    terminal = quadratic_terminal_cost(w_x**2 * np.eye(3), target)
    return running, terminal


def unicycle(
    *, x0=None, cost_weights=COST_WEIGHTS, dt: float = DT, M: float = M, beta: float = 1.0
) -> Problem:
    """crocoddyl's ActionModelUnicycle (running and terminal node) as a :class:`Problem`.

    Args:
      x0: start state [3]; crocoddyl's benchmark start (1, 0, 0) when omitted.
      cost_weights: crocoddyl's (w_x, w_u): residual weights, so Q = S = w_x^2 I, R = w_u^2 I.
      dt: the Euler step (crocoddyl's ``model.dt``).
      M: the terminal-set level {phi <= M}.
      beta: discount in (0, 1].
    """
    x0 = X0 if x0 is None else as_vector(x0, "x0", size=3)
    w = as_vector(cost_weights, "cost_weights", size=2)
    if w[1] == 0.0:
        raise ValueError("`cost_weights[1]` (w_u) must be nonzero: R = w_u^2 I must be positive definite.")
    dt = check_scalar(dt, "dt", positive=True)
    running, terminal = _costs(float(abs(w[0])), float(abs(w[1])))
    return Problem(
        unicycle_dynamics(dt),
        running,
        terminal,
        x0,
        control_dim=2,
        M=M,
        beta=beta,
        name="unicycle",
    )
