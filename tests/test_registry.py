"""One contract over every registered system (dm_control's domains_test in spirit).

Every system is a :class:`freehorizon.problem.System`, JAX and MuJoCo alike, and is tested
through that protocol alone (only the derivative tolerance depends on how a system differentiates:
autodiff or finite differences): finite outputs at x0 and along a short random rollout, determinism
bit for bit, a derivative check against central finite differences in the tangent space, and
named parts.
"""

import numpy as np
import pytest

from freehorizon import systems
from freehorizon.problem import Problem, System
from twins import central_jacobian

NAMES = systems.names()


@pytest.fixture(scope="module", params=NAMES)
def system(request):
    return request.param, systems.make(request.param)


def _random_controls(m, T, seed=0):
    return np.random.default_rng(seed).uniform(-0.3, 0.3, size=(T, m))


def test_registry_is_not_empty():
    assert {"car-case1", "car-case2"} <= set(NAMES)


def test_named_parts(system):
    name, s = system
    assert isinstance(s, System)
    assert isinstance(s.name, str) and s.name
    assert s.M > 0 and 0 < s.beta <= 1
    assert s.control_dim >= 1
    assert np.all(np.isfinite(s.x0))


def test_finite_and_deterministic(system):
    name, s = system
    us = _random_controls(s.control_dim, 10)

    def roll():
        x, out = np.asarray(s.x0, float), []
        for u in us:
            out.append((x.copy(), s.running(x, u)))
            x = s.step(x, u)
        return x, out, s.phi(x)

    a, b = roll(), roll()
    assert np.all(np.isfinite(a[0])) and np.isfinite(a[2])
    assert all(np.isfinite(c) for _, c in a[1])
    np.testing.assert_array_equal(a[0], b[0])  # bit for bit
    assert a[2] == b[2]


def test_derivatives_match_central_differences(system):
    name, s = system
    x = np.asarray(s.x0, float)
    u = _random_controls(s.control_dim, 1, seed=1)[0]
    A, B = s.linearize(x, u)
    n, m = s.tangent_dim, s.control_dim
    assert A.shape == (n, n) and B.shape[1] == m
    A_fd, B_fd = central_jacobian(s.step, x, u, difference=s.difference, integrate=s.integrate, h=1e-6)
    scale = max(1.0, np.abs(A_fd).max(), np.abs(B_fd).max())
    # central differences: error ~ h^2 f''' + eps |f| / h ~ 1e-10 relative for h = 1e-6. A JAX
    # Problem's own derivatives are autodiff (exact): 1e-7. The MuJoCo systems' are forward
    # differences of mjd_transitionFD (error ~ h f'' / |f'|), and the fluid and joint-limit models
    # are only piecewise smooth; the largest measured gap is 1.1e-3 of the largest entry
    # (swimmer6, one entry): 5e-3 for them.
    tol = 1e-7 if isinstance(s, Problem) else 5e-3
    np.testing.assert_allclose(A, A_fd, atol=tol * scale)
    np.testing.assert_allclose(B, B_fd, atol=tol * scale)
