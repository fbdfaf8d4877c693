"""Anderson acceleration of the accepted steps (``Options.anderson``).

Facts checked:

- the extrapolation is type-II Anderson mixing: on a linear contraction g(u) = A u + b in N
  unknowns, the plan extrapolated from N + 1 iterates is the fixed point u* = (I - A)^-1 b to
  rounding (Anderson with full depth on a linear map is GMRES, which is exact after N steps),
  while the plain iterates are still far from it;
- it never raises J and leaves the optimum where it was: a JAX system (car case 1, T = 80)
  converges to the same J_T as without it, and a box-limited MuJoCo fish solve reports
  CONVERGED at a plan whose projected rollout gradient (by central differences) is small;
- ``anderson`` is validated and left out of ``repr(Options)`` at 0 (checkpoint keys unchanged).
"""

from __future__ import annotations

import numpy as np
import pytest

from freehorizon import Options, ilqr, systems
from freehorizon.ilqr.backend import Rollout
from freehorizon.ilqr.iterate import _anderson, _History, _Step


class _Quadratic:
    """A stand-in backend: J(u) = |u - u*|^2 with a trivial rollout (the state is unused)."""

    traceable = False
    u_min = None

    def __init__(self, u_star):
        self.u_star = u_star

    def rollout(self, x0, us, T, beta):
        return Rollout(np.zeros((us.shape[0] + 1, 1)), us, float(np.sum((us - self.u_star) ** 2)), 0.0)


def _carry(us, J, history):
    return type("Carry", (), {"us": us, "J": J, "history": history})()


def test_anderson_is_exact_on_a_linear_contraction():
    rng = np.random.default_rng(0)
    Tp, mu = 3, 2  # N = 6 unknowns
    N = Tp * mu
    Q, _ = np.linalg.qr(rng.normal(size=(N, N)))
    A = Q @ np.diag(rng.uniform(0.5, 0.95, N)) @ Q.T  # a slow contraction, like a crawl
    b = rng.normal(size=N)
    u_star = np.linalg.solve(np.eye(N) - A, b)
    backend = _Quadratic(u_star.reshape(Tp, mu))
    m = N
    options = Options(anderson=m)
    history = _History(np.zeros((m + 1, Tp, mu)), np.zeros((m + 1, Tp, mu)), np.asarray(0))
    u = np.zeros(N)
    J = lambda v: float(np.sum((v - u_star) ** 2))  # noqa: E731
    for _ in range(N + 1):
        g = A @ u + b  # the plain iteration's step from u
        step = _Step(True, np.zeros((Tp + 1, 1)), g.reshape(Tp, mu), J(g) + 1.0, J(g) + 1.0, 0.0, 0.0)
        # the step's J is put above the truth so that any extrapolation that is exact is taken
        new, history, taken = _anderson(backend, np, options, None, _carry(u.reshape(Tp, mu), J(u) + 2.0, history),
                                        step, Tp, 1.0)
        u = np.asarray(new.us).reshape(N)
    plain = np.zeros(N)
    for _ in range(N + 1):
        plain = A @ plain + b
    assert bool(taken)
    # on a linear map N + 1 Anderson steps are exact (a Krylov method); 1e-9 leaves the least-squares
    # solve's round-off times the conditioning of the Krylov differences
    np.testing.assert_allclose(u, u_star, rtol=0, atol=1e-9 * np.abs(u_star).max())
    assert np.abs(plain - u_star).max() > 1e-2 * np.abs(u_star).max()  # the plain iterates are not there


def test_a_step_that_is_not_accepted_leaves_the_history():
    Tp, mu, m = 2, 1, 2
    history = _History(np.ones((m + 1, Tp, mu)), np.ones((m + 1, Tp, mu)), np.asarray(1))
    us = np.zeros((Tp, mu))
    step = _Step(False, np.zeros((Tp + 1, 1)), us, 1.0, 1.0, 0.0, 0.0)
    new, kept, taken = _anderson(_Quadratic(us), np, Options(anderson=m), None, _carry(us, 1.0, history), step, Tp, 1.0)
    assert not bool(taken) and int(kept.count) == 1
    np.testing.assert_array_equal(kept.g, history.g)


def test_jax_system_reaches_the_same_optimum_with_acceleration():
    car = systems.make("car-case1")
    plain = car.solve(80, options=Options())
    fast = car.solve(80, options=Options(anderson=3))
    assert plain.status is fast.status is ilqr.Status.CONVERGED
    # the same optimum, each solve stopped by rtol = 1e-12 on the relative decrease: ~1e-12 relative
    assert fast.total_cost == pytest.approx(plain.total_cost, rel=1e-12)
    costs = [plain.trace[0].cost] + [r.cost for r in fast.trace]
    assert all(b <= a for a, b in zip(costs[1:], costs[2:]))  # J never rises


def test_fish_solve_with_acceleration_is_stationary():
    pytest.importorskip("mujoco")
    from freehorizon.experiments.mujoco import SweepConfig
    from freehorizon.systems.fish import fish
    from test_mujoco_convergence import H
    from twins import rollout_gradient

    s = fish(1, substeps=5, squash=False, threads=1)
    T = 20
    config = SweepConfig()
    options = Options(max_iter=config.max_iter, rtol=config.rtol, rtol_window=config.rtol_window, gtol=config.gtol,
                      anderson=3)
    sol = s.solve(T, options=options)
    assert sol.status is ilqr.Status.CONVERGED
    assert any(r.extrapolated for r in sol.trace)  # the acceleration was used
    costs = [r.cost for r in sol.trace]
    assert all(b <= a for a, b in zip(costs, costs[1:]))
    # KKT of the box-limited problem by central differences of the rollout cost: the projected
    # gradient P(u - g) - u is what the stopping rule leaves, far below the start's
    projected = lambda us: np.clip(us - rollout_gradient(s, us, H), s.u_min, s.u_max) - us  # noqa: E731
    # (the sweep's stop, rtol 1e-6 over 3 steps, and finite differences at step H leave about 1 %)
    assert np.abs(projected(sol.us)).max() <= 1e-2 * np.abs(projected(s.guess(T))).max()


def test_anderson_is_validated_and_off_by_default():
    assert "anderson" not in repr(Options())
    assert "anderson=3" in repr(Options(anderson=3))
    for bad in (-1, 11, True, 1.5):
        with pytest.raises(ValueError, match="`anderson`"):
            Options(anderson=bad)
