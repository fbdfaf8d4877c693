"""iLQR against the Riccati solution, the line search's monotonicity, compile counts."""

import numpy as np
import pytest

import freehorizon as fh
from freehorizon import ilqr
from objective import total_cost
from twins import random_lq, riccati


def rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(1.0, np.max(np.abs(b)))


@pytest.mark.parametrize("unstable", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("T", [1, 7, 40])
def test_lq_equals_riccati_in_two_iterations(seed, unstable, T):
    problem, (A, B, Q, R, S, x0) = random_lq(seed, unstable=unstable)
    sol = fh.solve(problem, T)
    us, xs, K, J, V0 = riccati(A, B, Q, R, S, x0, T)
    assert sol.status is fh.Status.CONVERGED, sol.message
    assert sol.iterations <= 2
    # LQ: the first Newton step is exact; the two recursions differ by round-off amplified by the
    # unstable A (spectral radius 1.3) over T <= 40 steps, ~1e-11 here: 1e-8 leaves room
    assert rel(sol.us, us) < 1e-8
    assert rel(sol.xs, xs) < 1e-8
    assert rel(sol.K, K) < 1e-8
    assert abs(sol.total_cost - J) / abs(J) < 1e-8
    # the optimal cost is the Riccati value function at x0
    assert abs(sol.total_cost - V0) / abs(V0) < 1e-8


@pytest.mark.parametrize("T", [12, 16, 17, 33, 50])
def test_padding_gives_the_same_solution(T):
    """A horizon solved inside a larger capacity (a program that skips blocks of padded stages)
    equals the same horizon solved by a program for T alone: block edges, a partial last block
    and T = capacity."""
    problem, (A, B, Q, R, S, x0) = random_lq(3, unstable=True)
    a = fh.solve(problem, T)
    b = fh.solve(problem, T, capacity=50)
    # the same arithmetic on the live stages; padded ones (identity, zero cost) change only the
    # order of reductions: a few ulps, carried through <= 50 stages
    assert rel(a.us, b.us) < 1e-12 and rel(a.K, b.K) < 1e-12 and rel(a.xs, b.xs) < 1e-12
    assert abs(a.total_cost - b.total_cost) <= 1e-12 * abs(a.total_cost)
    us, xs, K, J, V0 = riccati(A, B, Q, R, S, x0, T)
    # against the textbook recursion: as in test_lq_equals_riccati_in_two_iterations
    assert rel(b.us, us) < 1e-8 and rel(b.K, K) < 1e-8


def test_padded_stages_without_cost_curvature_leave_the_sweep_finite():
    """A backend whose padded stages carry no cost at all (cuu = 0, fu = 0: the MuJoCo backend's)
    has a singular Quu + mu I there at mu = 0; the sweep must still give the unpadded K, k, d1, d2
    (unmasked, 0 * nan would make d1 nan, and every mu = 0 step of a padded MuJoCo solve would be
    rejected)."""
    from freehorizon.ilqr.backend import Derivatives

    rng = np.random.default_rng(4)
    T, Tp, n, m = 6, 10, 3, 5  # m > UNROLLED_CHOLESKY_MAX_M: the factorization a fish's Quu gets
    fx, fu = np.tile(np.eye(n), (Tp, 1, 1)), np.zeros((Tp, n, m))
    fx[:T] += 0.1 * rng.normal(size=(T, n, n))
    fu[:T] = rng.normal(size=(T, n, m))
    cx, cu = np.zeros((Tp, n)), np.zeros((Tp, m))
    cx[:T], cu[:T] = rng.normal(size=(T, n)), rng.normal(size=(T, m))
    cxx, cuu, cux = np.zeros((Tp, n, n)), np.zeros((Tp, m, m)), np.zeros((Tp, m, n))
    cxx[:T], cuu[:T] = np.eye(n), 0.5 * np.eye(m)
    px, pxx = rng.normal(size=n), 10 * np.eye(n)
    padded = Derivatives(fx, fu, cx, cu, cxx, cuu, cux, px, pxx)
    alone = Derivatives(*(a[:T] for a in (fx, fu, cx, cu, cxx, cuu, cux)), px, pxx)
    a, b = ilqr.backward_pass(alone, 0.0, 1.0, T), ilqr.backward_pass(padded, 0.0, 1.0, T)
    assert bool(b.ok) and np.isfinite(float(b.d1)) and np.isfinite(float(b.d2))
    # padded stages contribute exact zeros: only the order of the sums differs (a few ulps)
    assert float(b.d1) == pytest.approx(float(a.d1), rel=1e-13) and float(b.d2) == pytest.approx(float(a.d2), rel=1e-13)
    np.testing.assert_allclose(np.asarray(b.k)[:T], np.asarray(a.k), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.asarray(b.K)[:T], np.asarray(a.K), rtol=1e-13, atol=1e-15)
    assert not np.asarray(b.k)[T:].any()


def test_a_sweep_is_bit_identical_in_any_padded_capacity():
    """Padded programs of different capacities solve each horizon with the same arithmetic:
    stages past T add exact zeros (the running cost is summed in stage order), so a sweep resumed
    or extended with another T_max reproduces its stored rows bit for bit."""
    from freehorizon.systems.car import car

    sweeps = [fh.first_hitting_time(car(2), T_max, rule=fh.AUTHORS_RULE, stop_at_hit=False) for T_max in (30, 50)]
    for a, b in zip(*(s.table for s in sweeps)):
        assert (a.T, a.running, a.phi_T, a.iterations) == (b.T, b.running, b.phi_T, b.iterations)


@pytest.mark.slow
def test_padding_gives_the_same_car_solution():
    """The same on the car (nonlinear, DDP phase): T = 23 alone and inside capacity 100."""
    from freehorizon.systems.car import car

    a = fh.solve(car(1), 23)
    b = fh.solve(car(1), 23, capacity=100)
    assert a.iterations == b.iterations
    # as on the LQ problem, through the car's nonlinear iterations (same count, asserted above)
    assert rel(a.us, b.us) < 1e-10 and abs(a.total_cost - b.total_cost) <= 1e-12 * a.total_cost


def test_one_compilation_across_a_sweep():
    problem, _ = random_lq(4, unstable=False)
    fh.solve(problem, 5, capacity=25)  # compiles (or reuses) the capacity-25 program
    before = ilqr.compile_count()
    for T in range(1, 26):
        fh.solve(problem, T, capacity=25)
    # and a new x0 (same functions) reuses it too
    fh.solve(problem.replace(x0=problem.x0 * 2), 9, capacity=25)
    assert ilqr.compile_count() == before


def test_sweep_compiles_one_program():
    problem, _ = random_lq(5, unstable=True)
    before = ilqr.compile_count()
    res = fh.first_hitting_time(problem, 70, rule=fh.AUTHORS_RULE, stop_at_hit=False)
    assert len(res.table) == 70
    assert ilqr.compile_count() - before <= 1  # 70 horizons, one program (padded to T_max = 70)
    # the default rule adds two programs and no other: the reference's (T = 500) and the
    # screening solves' (the same padded program with Options(max_iter=Rule().screen))
    fh.first_hitting_time(problem.replace(x0=2 * problem.x0), 70, stop_at_hit=False)
    assert ilqr.compile_count() - before <= 3
    assert problem.capacities(70) == [70]  # MuJoCo's ladder 16, 64, 70: tests/test_mujoco.py


def test_line_search_never_increases_the_cost(car1_solution):
    sol = car1_solution
    # exactly: beta = 1, so the host's running + phi is the program's J bit for bit
    costs = [r.cost for r in sol.trace] + [sol.total_cost]
    assert all(b <= a for a, b in zip(costs, costs[1:]))
    for r in sol.trace:
        if r.accepted:
            assert r.alpha > 0 and r.expected_decrease > 0


def test_warm_start_at_the_optimum_stops_immediately():
    problem, (A, B, Q, R, S, x0) = random_lq(6, unstable=True)
    T = 15
    us, *_ = riccati(A, B, Q, R, S, x0, T)
    sol = fh.solve(problem, T, us)
    assert sol.status is fh.Status.CONVERGED and sol.iterations == 1
    # one iteration from the twin's plan moves it by the twin's own round-off (T = 15, unstable A)
    assert rel(sol.us, us) < 1e-10


def test_options_are_validated():
    with pytest.raises(ValueError, match="max_iter"):
        fh.Options(max_iter=0)
    with pytest.raises(ValueError, match="alphas"):
        fh.Options(alphas=(1.5,))
    with pytest.raises(ValueError, match="armijo"):
        fh.Options(armijo=1.0)
    with pytest.raises(TypeError):
        fh.Options(tolerance=1e-3)  # unknown keyword
    with pytest.raises(TypeError):
        fh.Options(50)  # every field is keyword-only


def test_reused_curvature_reaches_the_same_optimum():
    """Keeping the dynamics' second derivatives after small steps (Options.curvature_refresh)
    changes the path, not the limit: the car's plan at T = 40 matches the plan that recomputes
    them after every step, and it is a stationary point (gradient below 1e-9 relative)."""
    import jax
    import jax.numpy as jnp

    from freehorizon.systems.car import car

    problem, T = car(1), 40
    lagged = fh.solve(problem, T)
    every = fh.solve(problem, T, options=fh.Options(curvature_refresh=0.0))
    assert lagged.converged and every.converged
    # two paths to one optimum, each stopped at a relative decrease rtol = 1e-12: J to ~1e-12, the
    # plan to ~sqrt(1e-12) (J is quadratic about the optimum)
    assert abs(lagged.total_cost - every.total_cost) <= 1e-10 * every.total_cost
    assert rel(lagged.us, every.us) < 1e-6
    # The trace says which steps recomputed the curvature: only DDP-phase steps, and fewer of them.
    n_lagged = sum(r.curvature for r in lagged.trace)
    n_every = sum(r.curvature for r in every.trace)
    assert 1 <= n_lagged < n_every
    for prev, r in zip(lagged.trace, lagged.trace[1:]):
        assert not r.second_order or prev.curvature or prev.second_order  # the phase starts with fresh curvature

    g = jax.jit(jax.grad(total_cost(problem)))(jnp.asarray(lagged.us))
    # the DDP phase ends in quadratic convergence: the final step leaves a gradient far below the
    # sqrt(rtol) of a linear rate's stop
    assert float(jnp.max(jnp.abs(g))) < 1e-9 * lagged.total_cost


def test_kept_curvature_is_refreshed_when_convergence_slows():
    """On the cart-pole at T = 80 a curvature kept after small steps went stale and the solver
    crawled (decrease shrinking 0.9x per iteration) into the iteration limit; refreshing it when
    the decrease stops shrinking fast restores convergence to the same optimum."""
    from freehorizon.systems.cartpole import cartpole

    problem = cartpole(wrap=False)  # the unwrapped cost: the case where the kept curvature went stale
    lagged = fh.solve(problem, 80, capacity=96)
    every = fh.solve(problem, 80, capacity=96, options=fh.Options(curvature_refresh=0.0))
    assert every.converged and lagged.converged
    # two paths to one optimum, each stopped at a relative decrease rtol = 1e-12
    assert abs(lagged.total_cost - every.total_cost) <= 1e-9 * every.total_cost


def test_continuation_is_the_warm_start_without_relinearizing():
    """solve(T, extends=prev) reuses prev's derivatives on its stages: the same arithmetic as
    the warm start us_init = [prev.us, 0], so the same plan bit for bit, in the same program."""
    from freehorizon.horizon import extend_controls
    from freehorizon.systems.car import car

    problem = car(1)
    prev = fh.solve(problem, 21, capacity=48)
    before = ilqr.compile_count()
    for T in (21, 22, 33, 48):
        a = fh.solve(problem, T, extend_controls(prev.us, T), capacity=48)
        b = fh.solve(problem, T, extends=prev, capacity=48)
        assert a.iterations == b.iterations and a.total_cost == b.total_cost
        assert np.array_equal(a.us, b.us) and np.array_equal(a.K, b.K)
    assert ilqr.compile_count() == before
    with pytest.raises(ValueError, match="extends"):
        fh.solve(problem, 30, extends=prev, capacity=64)  # another program: its derivatives do not fit
    with pytest.raises(ValueError, match="extends"):
        fh.solve(problem, 20, extends=prev, capacity=48)  # a shorter horizon
    with pytest.raises(ValueError, match="extends"):
        fh.solve(car(2), 30, extends=prev, capacity=48)  # another problem
    with pytest.raises(ValueError, match="capacity"):
        fh.solve(problem, 30, extends=prev)  # a one-horizon program keeps no derivatives
    with pytest.raises(ValueError, match="not both"):
        fh.solve(problem, 30, prev.us[:1].repeat(30, 0), extends=prev, capacity=48)
    # A pickled solution keeps its value and drops the device-side linearization.
    import pickle

    back = pickle.loads(pickle.dumps(prev))
    assert np.array_equal(back.us, prev.us) and back.total_cost == prev.total_cost and back.status is prev.status
    with pytest.raises(ValueError, match="extends"):
        fh.solve(problem, 30, extends=back, capacity=48)


@pytest.mark.parametrize("batch", [1, 3])
def test_trace_counts_line_search_trials(batch):
    """IterationRecord.trials is the number of line-search batches the step tried: a backend
    driven from Python counts its line_search calls, and the compiled solve (batch 1) records
    the same numbers."""
    import jax

    from freehorizon.systems import make

    class Counting(ilqr.JaxBackend):
        traceable = False  # the Python-driven loop (the MuJoCo path) over a JAX system

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.calls = 0
            self.rollout = jax.jit(super().rollout)
            self.derivatives = jax.jit(super().derivatives)
            self._line_search = jax.jit(super().line_search)

        def line_search(self, *args):
            self.calls += 1
            return self._line_search(*args)

    problem, T = make("cartpole"), 50
    options = fh.Options(max_iter=10, second_order=False)
    backend = Counting(problem.dynamics, problem.running_cost, problem.terminal_cost, T, second_order=False)
    backend.batch = batch
    sol = ilqr.solve_backend(backend, problem.x0, T, np.zeros((T, problem.control_dim)), beta=problem.beta, options=options)
    assert sum(r.trials for r in sol.trace) == backend.calls
    assert all(r.trials >= 1 for r in sol.trace if r.accepted)
    if batch == 1:
        assert backend.calls > sol.iterations  # some steps backtracked
        compiled = fh.solve(problem, T, options=options)
        assert [r.trials for r in compiled.trace] == [r.trials for r in sol.trace]
