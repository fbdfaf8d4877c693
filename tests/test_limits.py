"""Control limits downstream of the solver: the AC-OCP search, the policy, simulation, MuJoCo.

The box-constrained sweep itself (KKT conditions, the scipy twin) is tested in test_box.py;
here: the car with an active steering limit (issue 13's acceptance), saturation of the policy
and the simulated actuator, and the fish with its ctrlrange as box limits.
"""

from __future__ import annotations

import numpy as np
import pytest

import freehorizon as fh
from freehorizon.systems.car import car

STEER = 0.03  # rad: the unbounded case 1 plan steers up to 0.047 rad, so this limit is active


@pytest.fixture(scope="module")
def unbounded():
    return fh.first_hitting_time(car(1), 150)


@pytest.fixture(scope="module")
def limited():
    return fh.first_hitting_time(car(1, steer_max=STEER), 300)


def test_unbounded_plan_violates_the_limit(unbounded):
    """The limit is active: the unbounded optimum steers past it."""
    assert np.max(np.abs(unbounded.solution.us[:, 1])) > STEER * 1.2


def test_car_with_a_steering_limit_reaches_within_the_box(limited, unbounded):
    assert limited.status is fh.HorizonStatus.REACHED, limited.message
    us = limited.solution.us
    assert np.all(np.abs(us[:, 1]) <= STEER)  # exactly inside: the forward pass clips
    assert np.max(np.abs(us[:, 1])) == pytest.approx(STEER)  # and the limit is used
    # A weaker actuator cannot do better: every plan of the box is a plan of the open problem.
    # (Both are local optima; the open one's is the better local optimum found by the same rule.)
    assert limited.J_M >= unbounded.J_M
    assert limited.phi_T_star <= limited.M


def test_policy_saturates_and_follows_the_limited_plan(limited):
    problem = car(1, steer_max=STEER)
    policy = fh.Policy.from_horizon(problem, limited)
    traj = fh.simulate(problem, policy, limited.T_star + 20)
    # the policy replays the plan (k + K dx with dx = 0 up to round-off): the simulator's steps equal
    # the solver's to the round-off of <= 100 car steps
    np.testing.assert_allclose(traj.xs[: limited.T_star + 1], limited.solution.xs, atol=1e-9)
    assert np.all(np.abs(traj.us[:, 1]) <= STEER)
    # A perturbed start: the feedback would push the steering past the limit; the policy clips it.
    kick = np.array([0.0, 0.0, 0.3, 0.0])
    u = policy(limited.solution.xs[5] + kick, 5)
    assert abs(u[1]) <= STEER


def test_simulated_actuator_saturates():
    problem = car(1, accel_max=1.0, steer_max=STEER)
    traj = fh.simulate(problem, lambda x, k: np.array([5.0, -1.0]), 3)
    np.testing.assert_array_equal(traj.us, np.tile([1.0, -STEER], (3, 1)))
    jitted = fh.simulate(problem, lambda x, k: np.array([5.0, -1.0]), 3, jit=True)
    np.testing.assert_array_equal(jitted.us, traj.us)


def test_fish_with_ctrlrange_keeps_every_control_in_range():
    pytest.importorskip("dm_control")
    from freehorizon.systems.fish import fish

    system = fish(1, substeps=5, threads=1).replace(squash=False)
    lo, hi = system.model.actuator_ctrlrange.T
    np.testing.assert_array_equal(system.u_min, lo)
    np.testing.assert_array_equal(system.u_max, hi)
    guess = 3.0 * np.ones((12, system.control_dim))  # outside the range: projected
    sol = system.solve(12, guess, options=fh.Options(max_iter=5))
    assert np.all(sol.us >= lo) and np.all(sol.us <= hi)
    assert np.isfinite(sol.total_cost)


def test_bellman_certificate_holds_on_the_limited_plan(limited):
    """Lemma 3 with limits: the tail of a box-constrained optimum is the box-constrained optimum
    of the shorter horizon, so a fresh limited search from x_{k+1} reproduces the plan's value."""
    from freehorizon import certify

    problem = car(1, steer_max=STEER)
    T = limited.T_star
    steps = (0, T // 2)
    bell = certify.bellman_certificate(problem, limited, steps=steps, T_max=300, rule=limited.rule, window=2)
    assert bell.passed, bell.message
    assert bell.fresh_T_star == tuple(T - k - 1 for k in steps)
    # The perturbed twin fails: the first acceleration (not limited) pushed off the plan.
    from tests.twins import perturbed

    bad = perturbed(limited, problem, [0.2, 0.0])
    assert not certify.bellman_certificate(problem, bad, steps=(0,), T_max=300, rule=limited.rule, window=2).passed
