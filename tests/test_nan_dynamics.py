"""Dynamics that give NaN or overflow along the plans end the search as ``SOLVER_FAILED`` under
every rule, never as an error about controls the caller did not pass.

The reference plan (phi = 0) and the screened starts are solved on the same dynamics: when they
fail, their NaN controls must not be fed to another solve as a start.
"""

import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon.integrators import euler

ODES = {
    # finite at (x0 = 0, u = 0), as a Problem requires; NaN as soon as the position leaves 0
    "nan": lambda x, u: jnp.stack([x[1] + jnp.where(x[0] != 0.0, jnp.nan, 0.0), u[0] + 1.0]),
    # exp(1e6 v) overflows to inf once the speed leaves 0 (v = 0.1 after one step of u = 0)
    "overflow": lambda x, u: jnp.stack([x[1], u[0] + jnp.exp(1e6 * x[1])]),
}
RULES = {"Rule()": fh.Rule(), "AUTHORS_RULE": fh.AUTHORS_RULE, "Rule(screen=0)": fh.Rule(screen=0)}


@pytest.mark.parametrize("rule", RULES.values(), ids=RULES.keys())
@pytest.mark.parametrize("ode", ODES.values(), ids=ODES.keys())
def test_dynamics_that_fail_give_solver_failed(ode, rule):
    problem = fh.Problem(euler(ode, 0.1), fh.quadratic_running_cost(0.1 * np.eye(2), 0.1 * np.eye(1), np.zeros(2)),
                         fh.quadratic_terminal_cost(10 * np.eye(2), np.array([1.0, 0.0])), np.zeros(2),
                         control_dim=1, M=0.01)
    result = fh.first_hitting_time(problem, 10, rule=rule)  # restarts at T = 10 use the reference
    assert result.status is fh.HorizonStatus.SOLVER_FAILED
    assert result.T_star is None
