"""The quadratic costs' closed-form derivatives (what the solver uses) equal autodiff's.

``QuadraticRunningCost.derivatives`` and ``QuadraticTerminalCost.derivatives`` replace
``jax.grad`` / ``jax.hessian`` inside the solver (``ilqr.backend.cost_derivatives``); here they
are checked against autodiff of the cost itself and against central differences, with wrapped
angles on both sides of the ridge, and a solve with them against one that differentiates the
same cost by autodiff.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon.costs import QuadraticRunningCost, QuadraticTerminalCost, quadratic_running_cost, quadratic_terminal_cost
from freehorizon.ilqr.backend import cost_derivatives, terminal_derivatives
from freehorizon.systems import make


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def _autodiff(c, x, u):
    cx, cu = jax.grad(c, argnums=(0, 1))(x, u)
    (cxx, _), (cux, cuu) = jax.hessian(c, argnums=(0, 1))(x, u)
    return cx, cu, cxx, cuu, cux


@pytest.mark.parametrize("wrap", [(), (1,), (0, 2)])
def test_running_cost_derivatives_equal_autodiff_and_differences(wrap):
    rng = np.random.default_rng(7)
    n, m = 4, 2
    c = quadratic_running_cost(_spd(rng, n), _spd(rng, m), rng.normal(size=n), rng.normal(size=m), wrap=wrap)
    for _ in range(5):
        x = rng.normal(size=n) * 4.0  # wrapped errors beyond +-pi: the wrap is exercised
        u = rng.normal(size=m)
        own = cost_derivatives(c, jnp.asarray(x), jnp.asarray(u))
        auto = _autodiff(c, jnp.asarray(x), jnp.asarray(u))
        for a, b in zip(own, auto):
            # closed forms against JAX's autodiff of the same cost: the same arithmetic in another order,
            # a few ulps of terms of size |x|^2 ~ 1e2 (atol 1e-12 covers the entries near 0)
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-12)
        h = 1e-6  # the gradient against central differences of the cost itself
        for i in range(n):
            e = np.zeros(n); e[i] = h
            fd = (float(c(jnp.asarray(x + e), jnp.asarray(u))) - float(c(jnp.asarray(x - e), jnp.asarray(u)))) / (2 * h)
            # central differences at h = 1e-6: truncation h^2 |c'''| ~ 1e-12 and round-off eps |c| / h ~ 1e-8
            assert abs(fd - float(own[0][i])) < 1e-6 * max(1.0, abs(fd))


def test_terminal_cost_derivatives_equal_autodiff():
    rng = np.random.default_rng(8)
    phi = quadratic_terminal_cost(_spd(rng, 3), rng.normal(size=3), wrap=(2,))
    for _ in range(5):
        x = jnp.asarray(rng.normal(size=3) * 4.0)
        px, pxx = terminal_derivatives(phi, x)
        # closed forms against autodiff: the same arithmetic in another order (a few ulps)
        np.testing.assert_allclose(np.asarray(px), np.asarray(jax.grad(phi)(x)), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(np.asarray(pxx), np.asarray(jax.hessian(phi)(x)), rtol=1e-13, atol=1e-12)


def test_asymmetric_weights_differentiate_as_their_symmetric_part():
    """A cost built directly (not through the checking constructor) with an asymmetric Q: the
    closed form uses 0.5 (Q + Q'), which is what autodiff of 0.5 e'Qe gives."""
    rng = np.random.default_rng(9)
    Q = rng.normal(size=(3, 3)) + 4 * np.eye(3)
    R = np.eye(2) + 0.3 * np.array([[0.0, 1.0], [0.0, 0.0]])
    c = QuadraticRunningCost(jnp.asarray(Q), jnp.asarray(R), jnp.zeros(3), jnp.zeros(2))
    x, u = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=2))
    for a, b in zip(cost_derivatives(c, x, u), _autodiff(c, x, u)):
        # closed forms against autodiff: the same arithmetic in another order (a few ulps)
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-13)
    phi = QuadraticTerminalCost(jnp.asarray(Q), jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(terminal_derivatives(phi, x)[1]), np.asarray(jax.hessian(phi)(x)), rtol=1e-14)


class _Plain:
    """The same cost as a plain callable: the solver differentiates it by autodiff. Its
    ``derivatives``, deliberately wrong, must never be used: only the library's classes are trusted."""

    def __init__(self, cost):
        self.cost = cost

    def __call__(self, *args):
        return self.cost(*args)

    def derivatives(self, *args):
        raise AssertionError("a user cost's own `derivatives` was called")


def test_a_solve_with_closed_form_derivatives_equals_the_autodiff_solve():
    p = make("car-case1")
    twin = p.replace(running_cost=_Plain(p.running_cost), terminal_cost=_Plain(p.terminal_cost))
    a, b = fh.solve(p, 30), fh.solve(twin, 30)
    assert a.converged and b.converged and a.iterations == b.iterations
    # derivatives equal to a few ulps steer the same iterations (asserted above); what differs is their
    # round-off carried through 30 stages and the iterations: 1e-12 in J, and in the plan the
    # square root of it (J is quadratic about the optimum), bounded by 1e-8
    np.testing.assert_allclose(a.total_cost, b.total_cost, rtol=1e-12)
    np.testing.assert_allclose(a.us, b.us, rtol=1e-8, atol=1e-10)
