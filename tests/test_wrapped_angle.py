"""Wrapped angle errors: the cart-pole's (its default) and the pendulum's (``wrap=True``) c, phi, pi.

    e(x)_i = wrap_angle(x_i - x_target_i) for i in ``wrap``,  wrap_angle(d) = atan2(sin d, cos d)

Facts checked: the wrapped cost is the plain one, bit for bit, while the angle is within pi of
the target, and 2 pi-periodic in the angle; its derivatives (autodiff) are those of the
periodic function (central differences, tolerance from the difference step); it has a kink on
the ridge |d| = pi; a pole a full turn from upright, at rest, is in Omega_M; the wrapped
swing-up can only be cheaper (|wrap(d)| <= |d| and phi is the same near the goal); the LQR
policy brings the pole from 2 pi + small to 2 pi at the cost it brings it from small to 0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon import costs
from freehorizon.fingerprint import fingerprint
from freehorizon.systems import cartpole, make, pendulum

TWO_PI = 2.0 * np.pi
EPS = np.finfo(np.float64).eps

# name, module, angle index, upright angle; each pair (wrapped, plain) of running costs
SYSTEMS = [
    ("cartpole", cartpole, cartpole.THETA, 0.0),
    ("pendulum", pendulum, pendulum.THETA, np.pi),
]


def _lqr(module, *, wrap=True):
    return (module.cartpole_lqr if module is cartpole else module.pendulum_lqr)(1.0, wrap=wrap)


def _plain(module):
    """The system with the plain angle error in c and phi (the pendulum's default)."""
    return module.cartpole(wrap=False) if module is cartpole else module.pendulum(wrap=False)


def _wrapped(module):
    """The system with the wrapped angle error in c and phi (the cart-pole's default)."""
    return module.cartpole(wrap=True) if module is cartpole else module.pendulum(wrap=True)


def _price(problem, us):
    """(sum_k c(x_k, u_k), phi(x_T)) of the controls ``us`` [T, m] rolled out from x0 (one scan)."""
    def step(x, u):
        return problem.dynamics(x, u), problem.running_cost(x, u)

    x_T, c = jax.jit(lambda x0, us: jax.lax.scan(step, x0, us))(jnp.asarray(problem.x0), jnp.asarray(us))
    return float(jnp.sum(c)), float(problem.terminal_cost(x_T))


def _random_states(rng, n_states, goal, index, half_width):
    """States with the angle within ``half_width`` of its upright value, the rest N(0, 1)."""
    xs = rng.normal(size=(n_states, goal.shape[0]))
    xs[:, index] = goal[index] + rng.uniform(-half_width, half_width, size=n_states)
    return xs


@pytest.mark.parametrize("name, module, index, upright", SYSTEMS, ids=[s[0] for s in SYSTEMS])
def test_wrapped_cost_is_the_plain_one_near_upright(name, module, index, upright):
    # On (-pi, pi) wrap_angle(d) = d - 2 pi * 0 = d exactly, so value, gradient and Hessian are
    # the plain cost's bit for bit (not merely to round-off).
    rng = np.random.default_rng(0)
    xs = jnp.asarray(_random_states(rng, 20, module.GOAL, index, np.pi - 1e-6))
    us = jnp.asarray(rng.normal(size=(20, 1)))

    def expansion(c):  # c, (c_x, c_u), ((c_xx, c_xu), (c_ux, c_uu)) at every (x, u)
        parts = (c, jax.grad(c, argnums=(0, 1)), jax.hessian(c, argnums=(0, 1)))
        return jax.jit(jax.vmap(lambda x, u: [f(x, u) for f in parts]))

    wrapped, plain = expansion(module._running_cost(True))(xs, us), expansion(module._running_cost(False))(xs, us)
    for a, b in zip(jax.tree_util.tree_leaves(wrapped), jax.tree_util.tree_leaves(plain)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("name, module, index, upright", SYSTEMS, ids=[s[0] for s in SYSTEMS])
def test_wrapped_costs_are_periodic_and_autodiff_matches_differences(name, module, index, upright):
    # c, phi and pi are 2 pi-periodic in the angle: a turn moves the angle's error only by the
    # round-off of adding 2 pi k (delta ~ a few eps |y_i|), so the values move by at most
    # |df/dx_i| delta. jax.grad and jax.hessian of the periodic function match central
    # differences at states several turns away (h = 1e-5; the costs are quadratic on each side of
    # the ridge, so the difference error is round-off alone, ~ eps |f| / h, and the states stay
    # 1e-3 off the ridge so no difference straddles it).
    rng = np.random.default_rng(1)
    ing = _lqr(module)
    h, n, turns = 1e-5, module.GOAL.shape[0], np.array([-2, 1, 3])
    xs = _random_states(rng, 6, module.GOAL, index, np.pi - 1e-3)  # [6, n]
    us = jnp.asarray(rng.normal(size=(6, 1)))
    ys = np.repeat(xs[:, None], turns.size, axis=1)  # [6, 3, n]: each state a few turns away
    ys[..., index] += TWO_PI * turns
    delta = 8 * EPS * (np.abs(ys[..., index]) + TWO_PI)  # the round-off of adding the turns
    for x, y_turns in zip(xs, ys):  # pi: NumPy in, NumPy out
        for y in y_turns:
            np.testing.assert_allclose(ing.policy(y), ing.policy(x), rtol=0,
                                       atol=np.max(np.abs(ing.K[:, index])) * delta.max() + 1e-15)
    steps = h * np.concatenate([np.eye(n), -np.eye(n)])  # y + h e_i, y - h e_i
    for f in (module._running_cost(True), lambda z, u: ing.terminal_cost(z)):
        per_state = jax.jit(jax.vmap(jax.vmap(lambda z, u: (f(z, u), jax.grad(f)(z, u), jax.hessian(f)(z, u)),
                                              in_axes=(0, None))))
        pm = ys[:, :, None, :] + steps  # [6, 3, 2n, n]
        k = turns.size
        out = per_state(jnp.asarray(np.concatenate([xs[:, None], ys, pm.reshape(6, -1, n)], axis=1)), us)
        f_x, g_x = (np.asarray(a)[:, 0] for a in out[:2])
        f_y, g_y, H_y = (np.asarray(a)[:, 1:1 + k] for a in out)
        f_pm, g_pm = (np.asarray(a)[:, 1 + k:].reshape(6, k, 2 * n, *a.shape[2:]) for a in out[:2])
        moved = np.abs(f_y - f_x[:, None])  # periodic: only by the slope times the turns' round-off
        assert np.all(moved <= np.abs(g_x[:, None, index]) * delta + 8 * EPS * np.abs(f_x)[:, None])
        fd_g = (f_pm[:, :, :n] - f_pm[:, :, n:]) / (2 * h)  # [6, 3, n]
        fd_H = (g_pm[:, :, :n] - g_pm[:, :, n:]) / (2 * h)  # [6, 3, n, n]
        tol = 1e2 * EPS * (1.0 + np.abs(f_y)) * (1 + np.abs(turns) * TWO_PI) / h  # [6, 3]
        assert np.all(np.abs(g_y - fd_g) <= tol[..., None])
        assert np.all(np.abs(H_y - fd_H) <= (tol * (1 + np.abs(H_y).max(axis=(2, 3))))[..., None, None])


def test_the_ridge_is_a_kink_and_non_finite_errors_stay_infinite():
    # |d| = pi: the value is continuous, the gradient jumps from +Q pi to -Q pi (the error jumps
    # from pi to -pi); a diverged angle keeps an infinite error (wrap_angle does not turn it
    # into NaN), so a diverged state is non-finite as with the plain cost.
    c = cartpole.cartpole_running_cost
    q = float(cartpole.Q[cartpole.THETA, cartpole.THETA])
    u = jnp.zeros(1)

    def at(theta):
        return jnp.array([0.0, 0.0, theta, 0.0])

    h = 1e-7
    below, above = float(c(at(np.pi - h), u)), float(c(at(np.pi + h), u))
    assert abs(below - above) <= 2 * q * np.pi * h + 1e3 * EPS
    g_below = float(jax.grad(c)(at(np.pi - h), u)[2])
    g_above = float(jax.grad(c)(at(np.pi + h), u)[2])
    # (the wrapped error's gradient in closed form: a few ulps)
    np.testing.assert_allclose([g_below, g_above], [q * (np.pi - h), -q * (np.pi - h)], rtol=1e-12)
    plain = cartpole.cartpole_running_cost_unwrapped
    assert float(costs.state_error(at(np.inf), cartpole.GOAL, (2,))[2]) == np.inf
    assert not np.isfinite(float(c(at(np.inf), u))) and not np.isfinite(float(plain(at(np.inf), u)))
    assert costs.wrap_angle(np.inf) == np.inf and np.isnan(costs.wrap_angle(np.nan))
    # NumPy in, NumPy out; the same numbers as JAX and as atan2(sin, cos) off the ridge.
    d = np.random.default_rng(2).uniform(-20, 20, size=200)
    d = d[np.abs(np.abs(np.mod(d, TWO_PI) - np.pi)) > 1e-6]
    w = costs.wrap_angle(d)
    assert isinstance(w, np.ndarray)
    np.testing.assert_allclose(w, np.arctan2(np.sin(d), np.cos(d)), rtol=0, atol=1e2 * EPS * 20)
    np.testing.assert_array_equal(np.asarray(costs.wrap_angle(jnp.asarray(d))), w)


@pytest.mark.parametrize("name, start", [("cartpole", np.array([0.0, 0.0, TWO_PI, 0.0])),
                                         ("pendulum", np.array([3 * np.pi, 0.0])),
                                         ("pendulum", np.array([-np.pi, 0.0]))])
def test_a_full_turn_at_rest_is_in_omega_M(name, start):
    # phi(x) = e'Pe with e the wrapped error: a full turn (or theta = -pi for the pendulum,
    # upright the other way round) at rest is the goal itself up to the round-off of 2 pi.
    module = cartpole if name == "cartpole" else pendulum
    problem = _wrapped(module)
    assert problem.phi(start) <= 1e-25 and problem.in_terminal_set(start)
    plain = _plain(module)
    assert not plain.in_terminal_set(start)  # the plain error counts the turn
    assert problem.phi(module.GOAL + 0.01) == plain.phi(module.GOAL + 0.01)  # the same phi near the goal


@pytest.mark.parametrize("name", ["cartpole", "pendulum"])
def test_lqr_policy_stabilizes_a_full_turn_from_upright(name):
    # The dynamics are 2 pi-periodic in the angle (sin, cos), and so are the wrapped c and pi: the
    # closed loop from the goal's copy 2 pi + e is the loop from e shifted by 2 pi, with the same
    # costs (to round-off) and the same value ~ phi(e) (second order in |e| = 1e-3). The plain
    # policy from 2 pi + e swings the pole a full turn back or loses it: far costlier.
    module = cartpole if name == "cartpole" else pendulum
    index = module.THETA
    problem, plain = _wrapped(module), _plain(module)
    ing, ing_plain = _lqr(module), _lqr(module, wrap=False)
    e = 1e-3 * np.random.default_rng(3).normal(size=problem.state_dim)
    x_near, x_turned = module.GOAL + e, module.GOAL + e
    x_turned[index] += TWO_PI
    near = fh.simulate(problem, ing.policy, 400, x0=x_near, jit=True)
    turned = fh.simulate(problem, ing.policy, 400, x0=x_turned, jit=True)
    # the closed loop converges geometrically (eigenvalues < 1) for 400 steps: the rest state to far
    # below 1e-8; the two runs differ by the angle's 2 pi shift in floats (~1e-15 of |x|)
    assert abs(turned.xs[-1][index] - module.GOAL[index] - TWO_PI) < 1e-8  # at rest at the goal's copy
    assert np.max(np.abs(np.delete(turned.xs[-1] - module.GOAL, index))) < 1e-8
    np.testing.assert_allclose(turned.c, near.c, rtol=1e-6, atol=1e-9 * near.c.sum())
    assert abs(turned.c.sum() - problem.phi(x_near)) <= 1e-2 * problem.phi(x_near)
    lost = fh.simulate(plain, ing_plain.policy, 400, x0=x_turned, jit=True)
    assert not np.isfinite(lost.c.sum()) or lost.c.sum() > 100 * turned.c.sum()


def test_wrap_is_structure_and_is_checked():
    # wrap is pytree metadata: not a leaf (the weights stay data), part of the compiled program's
    # key and of the checkpoint fingerprint, so wrapped and plain problems never share either.
    c_w, c_p = cartpole.cartpole_running_cost, cartpole.cartpole_running_cost_unwrapped
    assert len(jax.tree_util.tree_leaves(c_w)) == len(jax.tree_util.tree_leaves(c_p)) == 4
    assert jax.tree_util.tree_structure(c_w) != jax.tree_util.tree_structure(c_p)
    assert fingerprint(c_w) != fingerprint(c_p)
    assert make("cartpole").running_cost.wrap == make("cartpole").terminal_cost.wrap == (cartpole.THETA,)
    assert make("pendulum").running_cost.wrap == make("pendulum").terminal_cost.wrap == ()  # its default: plain
    assert fingerprint(make("cartpole")) != fingerprint(cartpole.cartpole(wrap=False))
    assert costs.quadratic_running_cost(np.eye(3), np.eye(1), np.zeros(3), wrap=[2, 0]).wrap == (0, 2)
    with pytest.raises(TypeError, match="`wrap`.*wrap=\\(2,\\)"):
        costs.quadratic_running_cost(np.eye(3), np.eye(1), np.zeros(3), wrap=2)
    with pytest.raises(ValueError, match=r"`wrap` indices must lie in \[0, 3\)"):
        costs.quadratic_terminal_cost(np.eye(3), np.zeros(3), wrap=(3,))
    with pytest.raises(ValueError, match="`wrap` must not repeat"):
        costs.quadratic_terminal_cost(np.eye(3), np.zeros(3), wrap=(1, 1))
    with pytest.raises(TypeError, match="`wrap` must be True"):
        cartpole.cartpole(wrap=(2,))


@pytest.mark.parametrize("name, T", [("cartpole", 40), ("pendulum", 20)])
def test_the_wrapped_swing_up_is_no_costlier(name, T):
    # The same plans are feasible for both costs; |wrap(d)| <= |d| with the diagonal Q lowers
    # every running cost, and at an end state within pi of upright phi is the same function.
    # So the plain optimum U, priced by the wrapped cost, costs no more, and iLQR on the wrapped
    # problem started from U (a descent method) ends no higher: J_wrapped <= J_plain(U).
    module = cartpole if name == "cartpole" else pendulum
    problem, plain = _wrapped(module), _plain(module)
    sol_p = fh.solve(plain, T)
    assert sol_p.converged, sol_p.message
    assert abs(sol_p.xs[-1][module.THETA] - module.GOAL[module.THETA]) < np.pi  # the premise: ends near upright
    running, phi_T = _price(problem, sol_p.us)  # the plain plan, wrapped costs
    tol = 1e-12 * sol_p.total_cost  # the Python rollout against the compiled one: round-off
    assert abs(phi_T - sol_p.terminal_cost) <= tol
    assert running <= sol_p.running_cost + tol
    sol_w = fh.solve(problem, T, sol_p.us)
    assert sol_w.total_cost <= running + phi_T + tol
