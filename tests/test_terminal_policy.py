"""Terminal policies of problems a user writes: where no LQR exists the Policy brakes to rest.

A nonholonomic problem (the README's car snippet, a kinematic unicycle) has no stabilizable
linearization at its goal, so :func:`freehorizon.policy.default_terminal` returns
:class:`~freehorizon.policy.BrakeToRest` with one :class:`~freehorizon.policy.TerminalPolicyWarning`
naming ``terminal=``. Facts checked: on the car's dynamics BrakeToRest is the car's own brake
(a = -v / dt, steering 0); within a box it brakes as hard as the box allows; the closed loop of a
user-written car and unicycle enters Omega_M at T* and stays there, at rest; the built-in car
keeps its brake and warns nothing.
"""

from __future__ import annotations

import dataclasses
import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon import policy as policy_module
from freehorizon.integrators import euler
from freehorizon.lqr import NotStabilizableError, lqr_terminal
from freehorizon.policy import BrakeToRest, Policy, TerminalPolicyWarning, default_terminal
from freehorizon.systems.car import BrakeToStop, CASES, DT, car, car_terminal

TARGET = np.array([10.0, 5.0, 0.0, 0.0])


def _ode(x, u):  # the README's kinematic car, x = (px, py, theta, v), u = (a, delta)
    return jnp.stack([x[3] * jnp.cos(x[2]), x[3] * jnp.sin(x[2]), x[3] * jnp.tan(u[1]) / 0.58, u[0]])


_CAR_F = euler(_ode, 0.1, 100)
_CAR_C = fh.quadratic_running_cost(np.diag([0.3, 0.3, 0, 0.003]), np.diag([1.0, 100.0]), TARGET)
_CAR_PHI = fh.quadratic_terminal_cost(np.diag([2000.0, 2000.0, 0, 20.0]), TARGET)


def _readme_car(x0=CASES[2], **kwargs):
    """The README's snippet (case 2's start: T* = 39 keeps the search short), no terminal policy."""
    return fh.Problem(_CAR_F, _CAR_C, _CAR_PHI, np.asarray(x0, dtype=np.float64), control_dim=2, M=0.1,
                      name=kwargs.pop("name", "readme-car"), **kwargs)


def _unicycle_step(x, u):  # kinematic unicycle, x = (px, py, theta), u = (v, w)
    return x + 0.1 * jnp.stack([u[0] * jnp.cos(x[2]), u[0] * jnp.sin(x[2]), u[1]])


_UNI_C = fh.quadratic_running_cost(np.diag([1.0, 1.0, 0.1]), np.diag([0.1, 0.1]), np.zeros(3))
_UNI_PHI = fh.quadratic_terminal_cost(np.diag([100.0, 100.0, 10.0]), np.zeros(3))


@pytest.fixture(autouse=True)
def _fresh_warnings():
    policy_module._WARNED.clear()  # each test sees the first choice of its problems
    yield


def test_brake_to_rest_is_the_cars_brake():
    rest = BrakeToRest.of(_readme_car())
    brake = car_terminal()
    for x in ([10.005, 5.0, 0.3, 0.09], [10.0, 5.0, 2.0, -0.05], [3.0, 1.0, -1.0, 4.0]):
        x = np.array(x)
        u = rest(x, 0)
        # a = -v / dt stops the car in one step; steering moves nothing once it stands: it stays 0.
        # (the brake's closed form against the policy's arithmetic: round-off of -v / dt, |v| <= 10)
        np.testing.assert_allclose(u, brake(x, 0), rtol=1e-9, atol=1e-8)
        y = _readme_car().step(x, u)
        assert abs(y[3]) <= 1e-12 * (1 + abs(x[3]))
        np.testing.assert_allclose(_readme_car().step(y, np.zeros(2)), y, atol=1e-12)  # at rest after it


def test_brake_to_rest_brakes_as_hard_as_the_box_allows():
    problem = _readme_car(u_min=np.array([-0.5, -0.3]), u_max=np.array([0.5, 0.3]))
    for v in (2.0, -2.0):
        u = BrakeToRest.of(problem)(np.array([10.0, 5.0, 0.2, v]), 0)
        assert u[0] == pytest.approx(-0.5 * np.sign(v), abs=1e-12) and abs(u[1]) <= 1e-8


def test_no_lqr_gives_brake_to_rest_with_one_warning_naming_terminal():
    problem = _readme_car()
    with pytest.raises(NotStabilizableError, match="`terminal=`"):
        lqr_terminal(problem)
    with pytest.warns(TerminalPolicyWarning, match=r"'readme-car'.*not stabilizable.*BrakeToRest.*`terminal=`"):
        chosen = default_terminal(problem)
    assert isinstance(chosen, BrakeToRest)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert isinstance(default_terminal(problem), BrakeToRest)  # once per problem: no second warning


def test_builtin_car_keeps_its_brake_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert isinstance(default_terminal(car(1)), BrakeToStop)


def test_a_given_terminal_policy_warns_nothing():
    problem = _readme_car(name="readme-car-given")
    plan = fh.solve(problem, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert Policy(problem, plan, terminal=car_terminal()).terminal == car_terminal()


def _closed_loop(problem, T, extra):
    # One cold solve at a horizon known to reach Omega_M keeps the test fast; the policy is the same
    # for any search's result.
    res = fh.first_hitting_time(problem, T, rule=dataclasses.replace(fh.AUTHORS_RULE, grid_step=T))
    assert res.T_star == T, res.message
    with pytest.warns(TerminalPolicyWarning, match="`terminal=`"):
        policy = Policy.from_horizon(problem, res)
    assert isinstance(policy.terminal, BrakeToRest)
    traj = fh.simulate(problem, policy, res.T_star + extra)
    T = res.T_star
    assert traj.status.name == "COMPLETED"
    assert traj.entry_time() == T  # no noise: the plant follows the plan into Omega_M at T*
    assert np.all(traj.phi[T:] <= problem.M), traj.phi[T:].max()  # and the brake keeps it there
    return res, traj


def test_readme_car_closed_loop_reaches_omega_m_and_stops():
    problem = _readme_car()
    res, traj = _closed_loop(problem, 40, 60)  # case 2's start: T* = 39, a cold solve at 40 hits
    T = res.T_star
    assert abs(traj.xs[T + 1, 3]) <= 1e-12  # stopped one step after T*
    np.testing.assert_allclose(traj.xs[T + 1:], np.broadcast_to(traj.xs[T + 1], traj.xs[T + 1:].shape), atol=1e-12)


def test_user_unicycle_closed_loop_reaches_omega_m_and_stays():
    problem = fh.Problem(_unicycle_step, _UNI_C, _UNI_PHI, np.array([-1.0, 0.5, 0.3]), control_dim=2, M=0.05,
                         name="my-unicycle")
    res, traj = _closed_loop(problem, 20, 40)  # the 10-step grid's hit from this start
    T = res.T_star
    # A kinematic unicycle rests under zero speeds: the terminal policy is u = 0 and x stays at x_T*.
    np.testing.assert_allclose(traj.us[T:], 0.0, atol=1e-12)
    np.testing.assert_allclose(traj.xs[T:], np.broadcast_to(traj.xs[T], traj.xs[T:].shape), atol=1e-12)


def test_brake_to_rest_uses_the_time_step_of_the_model():
    # The brake the car carries has tau = DT; BrakeToRest finds the same stop from f alone.
    x = np.array([10.0, 5.0, 0.0, 0.07])
    # (one division against the policy's own: an ulp; 1e-9 leaves the clip's arithmetic room)
    assert BrakeToRest.of(car(1))(x)[0] == pytest.approx(-x[3] / DT, rel=1e-9)
