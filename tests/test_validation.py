"""Bad inputs give errors that name the argument, or a Solution whose status says what went wrong."""

import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon.systems.car import car, car_dynamics, car_running_cost, car_terminal_cost


def make(**kw):
    args = dict(dynamics=car_dynamics, running_cost=car_running_cost, terminal_cost=car_terminal_cost,
                x0=np.array([6.0, -6.0, 1.0, 10.0]), control_dim=2, M=0.1)
    args.update(kw)
    return fh.Problem(args.pop("dynamics"), args.pop("running_cost"), args.pop("terminal_cost"), args.pop("x0"), **args)


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(x0=np.array([1.0, np.nan, 0.0, 0.0])), "x0"),
        (dict(x0=np.zeros(3)), "dynamics"),
        (dict(x0=np.zeros((2, 2))), "x0"),
        (dict(M=0.0), "M"),
        (dict(M=-1.0), "M"),
        (dict(beta=1.5), "beta"),
        (dict(control_dim=0), "control_dim"),
        (dict(control_dim=3), "dynamics"),
        (dict(dynamics=lambda x, u: jnp.full(4, jnp.nan)), "dynamics"),
        (dict(dynamics=lambda x, u: x[:2]), "dynamics"),
        (dict(running_cost=lambda x, u: x), "running_cost"),
    ],
)
def test_problem_validation_names_the_argument(kw, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        make(**kw)


def test_weights_are_checked():
    with pytest.raises(ValueError, match="`S`.*semidefinite"):
        fh.quadratic_terminal_cost(np.diag([1.0, -1.0, 0.0, 0.0]), np.zeros(4))
    with pytest.raises(ValueError, match="`Q`.*symmetric"):
        fh.quadratic_running_cost(np.array([[1.0, 2.0], [0.0, 1.0]]), np.eye(1), np.zeros(2))
    with pytest.raises(ValueError, match="`R`.*positive definite"):
        fh.quadratic_running_cost(np.eye(2), np.zeros((1, 1)), np.zeros(2))
    with pytest.raises(ValueError, match="`Q`"):
        fh.quadratic_running_cost(np.eye(3), np.eye(1), np.zeros(2))


def test_solver_and_search_arguments():
    p = car(2)
    with pytest.raises(ValueError, match="`T`"):
        fh.solve(p, 0)
    with pytest.raises(ValueError, match="`us_init`"):
        fh.solve(p, 5, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="`us_init`"):
        fh.solve(p, 2, np.array([[0.0, np.nan], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="`T_max`"):
        fh.first_hitting_time(p, 0)
    with pytest.raises(ValueError, match="`warm`"):
        fh.Rule(warm="bisect")
    with pytest.raises(ValueError, match="`grid_step`"):
        fh.Rule(grid_step=0)
    with pytest.raises(ValueError, match="`restart_every`"):
        fh.Rule(restart_every=-1)
    with pytest.raises(ValueError, match="`T_min`"):
        fh.Rule(T_min=0)
    with pytest.raises(ValueError, match="`T_max`"):
        fh.first_hitting_time(p, 5, rule=fh.Rule(T_min=6))
    with pytest.raises(ValueError, match="`T_max`.*`grid_step`"):
        fh.first_hitting_time(p, 5, rule=fh.Rule(grid_step=10))
    with pytest.raises(TypeError, match="`rule`"):
        fh.first_hitting_time(p, 5, rule="cold")
    with pytest.raises(ValueError, match="`x0`"):
        fh.solve(p, 3, x0=np.zeros(2))


def test_dynamics_nan_along_the_rollout_is_a_status():
    """f is finite at (x0, 0) but NaN once a control is applied: the Solution says so."""
    def f(x, u):
        return x + jnp.where(jnp.abs(u[0]) > 0.5, jnp.nan, 1.0) * jnp.concatenate([u, u])

    p = fh.Problem(f, fh.quadratic_running_cost(np.eye(4), np.eye(2), np.zeros(4)),
                   fh.quadratic_terminal_cost(np.eye(4), np.zeros(4)), np.ones(4), control_dim=2, M=0.1)
    sol = fh.solve(p, 3, np.ones((3, 2)))
    assert sol.status is fh.Status.NON_FINITE
    assert "us_init" in sol.message


def test_not_reached_is_a_result():
    res = fh.first_hitting_time(car(1), 5)
    assert res.status is fh.HorizonStatus.NOT_REACHED
    assert res.T_star is None and res.J_M is None
    assert "T_max" in res.message
    assert len(res.table) == 5
