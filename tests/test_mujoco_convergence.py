"""The stopping rule for finite-difference derivatives, continuations, and the swimmer's target.

Stopping rule (:class:`freehorizon.experiments.mujoco.SweepConfig`): CONVERGED when the plan is
stationary, -d1 = -sum k'Qu <= gtol (1 + |J|), or after ``rtol_window`` consecutive accepted steps
whose true and predicted relative decreases are both below rtol.

Stationarity, checked independently of the solver: at a plan with -d1 <= gtol (1 + |J|) and k = 0
there, Qu_k is the gradient g_k = dJ/du_k of the shooting cost (Vx is then the costate), and
-d1 = sum_k Qu_k' (Quu_k)^-1 Qu_k >= sum_k |g_k|^2 / lambda_max(Quu_k). So central differences of
the rollout cost (step h = 1e-5: truncation O(h^2 J''') ~ 1e-8 and rounding 1e-16 J / h ~ 1e-9 on
each component, far below the bound's sqrt of 1e-4) must satisfy
sum_k |g_k|^2 / lambda_max(Quu_k) <= 2 gtol (1 + |J|), the factor 2 covering the O(|k|) terms by
which Vx differs from the costate at the last iterate (measured at T = 10: 0.59 of the bound,
and 5e-6 of the same measure at the gait seed, against the 1e-3 asserted).
"""

from __future__ import annotations

import numpy as np
import pytest

from freehorizon import ilqr
from freehorizon.experiments.mujoco import SweepConfig
from freehorizon.systems.fish import fish
from freehorizon.systems.swimmer import swimmer
from twins import rollout_gradient

H = 1e-5


def test_converged_fish_is_stationary():
    s = fish(1, substeps=5, threads=1)
    config = SweepConfig()
    T = 10
    sol = s.solve(T, options=config.options())
    assert sol.status is ilqr.Status.CONVERGED
    last = sol.trace[-1]
    assert not last.accepted and last.trials == 0  # it stopped on the stationarity test
    D = s.backend(T).derivatives(sol.xs, sol.us, T)
    bw = ilqr.backward_pass(D, 0.0, 1.0, T)
    bound = config.gtol * (1 + abs(sol.total_cost))
    assert 0 <= -float(bw.d1) <= bound
    g = rollout_gradient(s, sol.us, H)
    g0 = rollout_gradient(s, s.guess(T), H)
    Quu_max = _quu_lambda_max(D, T)
    measure = float(np.sum(np.sum(g**2, axis=1) / Quu_max))
    assert measure <= 2 * bound
    assert measure <= 1e-3 * float(np.sum(np.sum(g0**2, axis=1) / Quu_max))  # and far from where it started


def _quu_lambda_max(D, T: int) -> np.ndarray:
    """lambda_max of each stage's Quu = cuu + fu' Vxx fu [T], Vxx by the Gauss-Newton sweep (mu = 0)."""
    fx, fu = np.asarray(D.fx)[:T], np.asarray(D.fu)[:T]
    cxx, cuu, cux = np.asarray(D.cxx)[:T], np.asarray(D.cuu)[:T], np.asarray(D.cux)[:T]
    Vxx = np.asarray(D.pxx)
    out = np.empty(T)
    for k in reversed(range(T)):
        Quu = cuu[k] + fu[k].T @ Vxx @ fu[k]
        Qux = cux[k] + fu[k].T @ Vxx @ fx[k]
        Qxx = cxx[k] + fx[k].T @ Vxx @ fx[k]
        out[k] = np.linalg.eigvalsh(0.5 * (Quu + Quu.T)).max()
        K = -np.linalg.solve(Quu, Qux)
        Vxx = Qxx + K.T @ Quu @ K + K.T @ Qux + Qux.T @ K
        Vxx = 0.5 * (Vxx + Vxx.T)
    return out


def test_rtol_window_stops_after_that_many_small_steps():
    s = fish(1, substeps=5, squash=False, threads=1)
    config = SweepConfig(rtol=1e-3, gtol=0.0)  # loose: the rule, not the optimum, is under test
    sol = s.solve(25, options=config.options())
    assert sol.status is ilqr.Status.CONVERGED
    J = [r.cost for r in sol.trace] + [sol.total_cost]

    def small(i):
        r = sol.trace[i]
        return r.accepted and (J[i] - J[i + 1]) < config.rtol * abs(J[i]) and r.expected_decrease < config.rtol * abs(J[i])

    accepted = [i for i, r in enumerate(sol.trace) if r.accepted]
    assert accepted[-1] == len(sol.trace) - 1  # the last iteration was an accepted step
    assert all(small(i) for i in accepted[-config.rtol_window:])
    runs = 0
    for i in accepted[:-1]:  # no earlier run of rtol_window small accepted steps
        runs = runs + 1 if small(i) else 0
        assert runs < config.rtol_window


@pytest.mark.parametrize("squash", [True, False])
def test_continuation_reuses_derivatives_with_the_same_result(squash):
    s = fish(1, substeps=5, squash=squash, threads=1)
    opts = ilqr.Options(max_iter=3)
    a = s.solve(20, options=opts, capacity=64)
    b = s.backend(256)
    before = b.stats["derivative_stages"]
    cont = s.solve(21, options=opts, capacity=256, extends=a)  # another capacity: the prefix is copied
    reused = b.stats["derivative_stages"] - before
    us = np.zeros((21, s.control_dim))
    us[:20] = a.us
    before = b.stats["derivative_stages"]
    cold = s.solve(21, us, options=opts, capacity=256)
    assert b.stats["derivative_stages"] - before - reused == 20  # one linearization of the 20 shared stages
    np.testing.assert_array_equal(cont.us, cold.us)
    np.testing.assert_array_equal(cont.xs, cold.xs)
    assert cont.total_cost == cold.total_cost and cont.iterations == cold.iterations


def test_continuation_of_another_start_recomputes():
    s = fish(1, substeps=5, threads=1)
    a = s.solve(12, options=ilqr.Options(max_iter=2))
    other = s.replace(x0=s.x0 + np.r_[np.zeros(1), 0.01, np.zeros(s.state_dim - 2)])
    assert other._shared_stages(other.backend(13), a, other.x0, np.zeros((13, 5))) == 0  # another system
    assert s._shared_stages(s.backend(13), a, s.x0, np.vstack([a.us, np.zeros((1, 5))])) == 12
    moved = np.vstack([a.us, np.zeros((1, 5))])
    moved[3] += 1e-3
    assert s._shared_stages(s.backend(13), a, s.x0, moved) == 0


SWIMMER3_T = 2500  # 50 s of plan: the 3-link swimmer covers its 1.46 m at a few cm/s


@pytest.mark.slow
def test_swimmer3_reaches_its_target():
    """Box limits, three budgets of 100 iterations at T = 2500, each from the last one's plan
    (docs/mujoco.md: the nose 9.4, 5.8, then 4.2 cm from the target)."""
    s = swimmer(3, squash=False)
    options = SweepConfig().options()
    sol = s.solve(SWIMMER3_T, options=options)
    for _ in range(2):
        nxt = s.solve(SWIMMER3_T, sol.us, options=options)
        assert nxt.total_cost <= sol.total_cost  # a restart from a plan never ends above it
        sol = nxt
    assert sol.terminal_cost <= s.M  # the nose within 5 cm of the target


def test_least_squares_benchmark_runs():
    """The optimality-check benchmark on a short horizon: the residual reproduces freehorizon's J_T
    (it raises otherwise), and least squares started from freehorizon's plan cannot end above it
    (Levenberg-Marquardt accepts only decreasing steps)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from benchmarks.mujoco_least_squares import run

    res = run(1, 8, None, 2, 1, False)
    fh, seed, from_fh = res.rows
    assert from_fh.J_T <= fh.J_T * (1 + 1e-12)
    assert res.J_ls_best == min(seed.J_T, from_fh.J_T)
    assert res.passed == (fh.J_T <= 1.01 * res.J_ls_best)


def test_sweep_benchmark_runs():
    """benchmarks/mujoco_sweep.py --quick: three sweeps of two grid horizons each; the rows carry
    the sweeps' own counts and the baseline row is the ratio's unit."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from benchmarks.mujoco_sweep import configs, run

    names = [name for name, _, _ in configs(1, True)]
    assert [c.anderson for _, _, c in configs(1, False)] == [0, 0, 3] and configs(1, False)[0][2].max_iter == 30
    b = run(1, True)
    assert [r.name for r in b.rows] == names and b.ratio(b.rows[0]) == 1.0
    for r in b.rows:
        assert r.horizons == 2 and 1 <= r.iterations <= 2 * 3 and 0 <= r.converged <= r.horizons
    assert b.rows[0].squash and not b.rows[1].squash


def test_a_padded_capacity_gives_the_same_solve():
    """A horizon solved inside a larger capacity (as the sweeps' capacity buckets do) is the same
    solve as at its own capacity, bit for bit: padded stages are no-ops, including at mu = 0."""
    s = fish(1, substeps=5, threads=1)
    options = ilqr.Options(max_iter=6)
    a, b = s.solve(20, options=options, capacity=20), s.solve(20, options=options, capacity=64)
    assert a.total_cost == b.total_cost and a.iterations == b.iterations
    np.testing.assert_array_equal(a.us, b.us)
    assert all(r.accepted for r in b.trace)  # no step lost to the padding
