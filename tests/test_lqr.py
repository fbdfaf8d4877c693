"""LQR terminal ingredients as data: the terminal cost and the policy are registered pytrees.

phi = e'Pe is ``costs.quadratic_terminal_cost(2 P, x_goal)`` (the 1/2 convention of
freehorizon.costs), so a new LQR terminal cost is new *data* for the compiled solver, not a new
program; pi = u_goal - K (x - x_goal) is one :class:`~freehorizon.lqr.LinearPolicy`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import freehorizon as fh
from freehorizon import ilqr
from freehorizon.costs import QuadraticTerminalCost, quadratic_running_cost
from freehorizon.lqr import LinearPolicy, lqr_terminal
from freehorizon.systems import cartpole


def test_lqr_terminal_cost_is_the_quadratic_pytree_with_the_half_convention():
    ing = cartpole.cartpole_lqr(1.0)
    assert isinstance(ing.terminal_cost, QuadraticTerminalCost)
    np.testing.assert_array_equal(ing.terminal_cost.S, 2.0 * ing.P)
    e = jnp.array([0.1, -0.2, 0.05, 0.3])
    # 0.5 e'(2P)e = e'Pe exactly: scaling by a power of two commutes with every rounding.
    assert float(ing.terminal_cost(ing.x_goal + e)) == float(e @ (jnp.asarray(ing.P) @ e))


def test_linear_policy_is_a_pytree_and_ignores_k():
    ing = cartpole.cartpole_lqr(1.0)
    pi = ing.policy
    assert isinstance(pi, LinearPolicy)
    assert len(jax.tree_util.tree_leaves(pi)) == 3  # K, x_goal, u_goal are data
    x = ing.x_goal + 0.01
    np.testing.assert_array_equal(pi(x), pi(x, 7))
    np.testing.assert_array_equal(pi(x), ing.u_goal - ing.K @ (x - ing.x_goal))
    traced = jax.jit(lambda p, x: p(x, 0))(pi, jnp.asarray(x))
    # a compiled program may fuse the matrix-vector product: a few ulps
    np.testing.assert_allclose(np.asarray(traced), pi(x), rtol=1e-14, atol=1e-15)


def test_new_lqr_terminal_costs_compile_nothing_new():
    base = cartpole.cartpole()
    options = fh.Options(max_iter=5)
    fh.solve(base, 20, options=options)  # compiles this program (or finds it compiled)
    before = ilqr.compile_count()
    for q in (0.2, 0.3):  # two new LQR terminal costs: the DARE of two other running costs
        running = quadratic_running_cost(q * np.eye(4), cartpole.R, cartpole.GOAL, wrap=(cartpole.THETA,))
        lqr = lqr_terminal(base.replace(running_cost=running))
        assert not np.array_equal(lqr.P, cartpole.cartpole_lqr(1.0).P)
        sol = fh.solve(lqr.apply(base), 20, options=options)
        assert np.isfinite(sol.total_cost)
    assert ilqr.compile_count() == before
