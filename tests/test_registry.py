"""One contract over every registered system (dm_control's domains_test in spirit).

For each system: finite outputs at x0 and along a short random rollout, determinism bit for
bit, a derivative check against central finite differences in the tangent space, and named
parts (a name, and for JAX systems a valid Problem).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from freehorizon import systems
from freehorizon.problem import Problem

NAMES = systems.names()


class Interface:
    """step / linearize / difference / integrate / costs, the same for JAX and MuJoCo systems."""

    def __init__(self, sys):
        self.sys = sys
        if isinstance(sys, Problem):
            f = sys.dynamics
            self.step = lambda x, u: np.asarray(f(jnp.asarray(x), jnp.asarray(u)))
            jac = jax.jit(jax.jacfwd(f, argnums=(0, 1)))
            self.linearize = lambda x, u: tuple(np.asarray(a) for a in jac(jnp.asarray(x), jnp.asarray(u)))
            self.difference = lambda a, b: np.asarray(b) - np.asarray(a)
            self.integrate = lambda x, dx: np.asarray(x) + dx
            self.running = lambda x, u: float(sys.running_cost(jnp.asarray(x), jnp.asarray(u)))
            self.phi = lambda x: float(sys.terminal_cost(jnp.asarray(x)))
            self.tangent_dim = sys.state_dim
            self.exact = True  # autodiff: compare with a tight, step-derived tolerance
        else:
            self.step, self.linearize = sys.step, sys.linearize
            self.difference, self.integrate = sys.difference, sys.integrate
            self.running, self.phi = sys.running, sys.phi
            self.tangent_dim = sys.tangent_dim
            self.exact = False  # its own derivatives are finite differences (mjd_transitionFD)


@pytest.fixture(scope="module", params=NAMES)
def system(request):
    return request.param, Interface(systems.make(request.param))


def _random_controls(m, T, seed=0):
    return np.random.default_rng(seed).uniform(-0.3, 0.3, size=(T, m))


def test_registry_is_not_empty():
    assert {"car-case1", "car-case2"} <= set(NAMES)


def test_named_parts(system):
    name, it = system
    assert isinstance(it.sys.name, str) and it.sys.name
    assert it.sys.M > 0 and 0 < it.sys.beta <= 1
    assert it.sys.control_dim >= 1
    assert np.all(np.isfinite(it.sys.x0))


def test_finite_and_deterministic(system):
    name, it = system
    us = _random_controls(it.sys.control_dim, 10)

    def roll():
        x, out = np.asarray(it.sys.x0, float), []
        for u in us:
            out.append((x.copy(), it.running(x, u)))
            x = it.step(x, u)
        return x, out, it.phi(x)

    a, b = roll(), roll()
    assert np.all(np.isfinite(a[0])) and np.isfinite(a[2])
    assert all(np.isfinite(c) for _, c in a[1])
    np.testing.assert_array_equal(a[0], b[0])  # bit for bit
    assert a[2] == b[2]


def test_derivatives_match_central_differences(system):
    name, it = system
    x = np.asarray(it.sys.x0, float)
    u = _random_controls(it.sys.control_dim, 1, seed=1)[0]
    A, B = it.linearize(x, u)
    n, m = it.tangent_dim, it.sys.control_dim
    assert A.shape == (n, n) and B.shape[1] == m
    h = 1e-6
    A_fd = np.empty((n, n))
    B_fd = np.empty((n, m))
    y = it.step(x, u)
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        A_fd[:, i] = (it.difference(y, it.step(it.integrate(x, e), u)) - it.difference(y, it.step(it.integrate(x, -e), u))) / (2 * h)
    for j in range(m):
        e = np.zeros(m)
        e[j] = h
        B_fd[:, j] = (it.difference(y, it.step(x, u + e)) - it.difference(y, it.step(x, u - e))) / (2 * h)
    scale = max(1.0, np.abs(A_fd).max(), np.abs(B_fd).max())
    # central differences: error ~ h^2 f''' + eps |f| / h ~ 1e-10 relative for h = 1e-6; the
    # MuJoCo systems' own derivatives are forward differences of mjd_transitionFD (error ~ h f''
    # / |f'|), and the fluid and joint-limit models are only piecewise smooth; the largest
    # measured gap is 1.1e-3 of the largest entry (swimmer6, one entry): 5e-3 for them.
    tol = 1e-7 if it.exact else 5e-3
    np.testing.assert_allclose(A, A_fd, atol=tol * scale)
    np.testing.assert_allclose(B, B_fd, atol=tol * scale)
