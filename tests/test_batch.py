"""freehorizon.batch: a chunk of starts equals each start's search alone; LQ against the Riccati
twin; statuses, not failures, for unreached and invalid starts; the value function on a grid.

Known answers: ``first_hitting_time`` on each start alone (the definition of the batch); for
LQ problems the textbook Riccati recursion (``twins.riccati``), whose x^T is the unique FH-OCP
optimum at every T, so T* and J^M follow from it for any Rule.
"""

from __future__ import annotations

import numpy as np
import pytest

import freehorizon as fh
from freehorizon.batch import BatchResult, BatchStatus, GridSpec
from freehorizon.batch.lanes import solve_chunk, solve_chunk_slow, valid_starts
from freehorizon.horizon import AUTHORS_RULE, ReferenceStart, Rule, ZeroStart
from freehorizon.systems.car import car

from twins import random_lq, riccati

# The default Rule with a shorter reference plan (T_ref = 60 instead of 500): the same rule
# structure (cold start, reference cut, the car's corner starts, screening, adoption) at CI cost.
DEFAULT_SHORT_REFERENCE = Rule(starts=(ZeroStart(), ReferenceStart(T_ref=60)))


def car_starts(k: int, seed: int) -> np.ndarray:
    """k seeded car starts over the map of issue 15 (x in [0, 20], y in [-10, 15], any heading, |v| <= 2)."""
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(0, 20, k), rng.uniform(-10, 15, k), rng.uniform(-np.pi, np.pi, k),
                     rng.uniform(-2, 2, k)], axis=1)


def near_case2(k: int, seed: int) -> np.ndarray:
    """Car case 2's start (T* = 39) and k - 1 seeded perturbations of it (centimetres, 0.05 rad)."""
    rng = np.random.default_rng(seed)
    x0 = car(2).x0
    return np.vstack([x0, x0 + rng.normal(size=(k - 1, 4)) * np.array([0.05, 0.05, 0.05, 0.05])])


def per_start(system, x0s, T_max, rule):
    """The searches one by one: T*, J^M, phi(x_T*), status codes, iterations over the table."""
    out = []
    for x0 in x0s:
        r = fh.first_hitting_time(system.replace(x0=x0), T_max, rule=rule)
        out.append((-1 if r.T_star is None else r.T_star, np.nan if r.J_M is None else r.J_M,
                    np.nan if r.T_star is None else r.phi_T_star, BatchStatus.of(r.status).code,
                    sum(row.iterations for row in r.table), None if r.T_star is None else r.solution.us))
    return out


def assert_equals_per_start(batch: BatchResult, expected, rows=None) -> None:
    """The batch's rows (all, or ``rows``) equal the one-by-one searches: T*, status, iterations
    exactly; J^M and phi(x_T*) to 1e-12 relative (equal bit for bit on the loop path)."""
    rows = range(len(batch)) if rows is None else rows
    for i, (T_star, J_M, phi, status, iterations, us) in zip(rows, expected):
        assert batch.T_star[i] == T_star, i
        assert batch.status[i] == status, i
        assert batch.iterations[i] == iterations, i
        np.testing.assert_allclose(batch.J_M[i], J_M, rtol=1e-12, equal_nan=True)
        np.testing.assert_allclose(batch.phi_T_star[i], phi, rtol=1e-12, atol=1e-15, equal_nan=True)
        if batch.plans is not None:
            assert (batch.plans[i] is None) == (us is None), i
            if us is not None:
                np.testing.assert_allclose(batch.plans[i], us, rtol=1e-12, atol=1e-12)


RULES = pytest.mark.parametrize("rule", [AUTHORS_RULE, DEFAULT_SHORT_REFERENCE], ids=["authors", "default"])


@pytest.mark.parametrize("k", [5, pytest.param(20, marks=pytest.mark.slow)])
@RULES
def test_chunk_equals_each_start_alone_on_car_starts(rule, k):
    # T_max = 4: no start reaches Omega_M (a centimetre ball), but every search runs its horizons,
    # the first a restart one (every start of the rule), the check and the statuses.
    x0s = car_starts(k, seed=15)
    batch = solve_chunk(car(1), x0s, 4, rule=rule, keep_plans=True)
    assert_equals_per_start(batch, per_start(car(1), x0s, 4, rule))
    assert batch.T_max == 4 and batch.M == car(1).M and batch.beta == 1.0


@pytest.mark.parametrize("rule", [AUTHORS_RULE, pytest.param(DEFAULT_SHORT_REFERENCE, marks=pytest.mark.slow)],
                         ids=["authors", "default"])
def test_chunk_equals_each_start_alone_on_reached_car_starts(rule):
    x0s = near_case2(2, seed=2)
    batch = solve_chunk(car(1), x0s, 45, rule=rule, keep_plans=True)
    assert batch.reached.all(), batch.counts()
    assert_equals_per_start(batch, per_start(car(1), x0s, 45, rule))


@pytest.mark.slow
def test_chunk_equals_each_start_alone_on_20_random_car_starts_default_rule():
    x0s = car_starts(20, seed=20)
    for rule in (AUTHORS_RULE, Rule()):
        batch = solve_chunk(car(1), x0s, 100, rule=rule)
        assert_equals_per_start(batch, per_start(car(1), x0s, 100, rule))


@pytest.mark.parametrize("beta", [1.0, 0.97])
def test_lq_chunk_equals_riccati_first_hit(beta):
    # LQ: x^T is the unique FH-OCP optimum at each T (the Riccati solution), for any Rule. So
    # T* = min {T : 0.5 x_T'S x_T <= M} along the Riccati plans and J^M = running + beta^T* max(phi, M).
    problem, (A, B, Q, R, S, _) = random_lq(7, unstable=False, beta=beta, M=1e-2)
    rng = np.random.default_rng(8)
    x0s = rng.normal(size=(6, 4)) * 3
    T_max = 30
    batch = solve_chunk(problem, x0s, T_max, rule=AUTHORS_RULE)
    for i, x0 in enumerate(x0s):
        for T in range(1, T_max + 1):
            sol = riccati(A, B, Q, R, S, x0, T, beta)
            phi = 0.5 * sol.xs[T] @ S @ sol.xs[T]
            if phi <= problem.M:
                break
        assert abs(phi - problem.M) > 1e-6 * problem.M, "a start at the boundary of Omega_M: pick another seed"
        assert batch.T_star[i] == T, i
        assert batch.status[i] == BatchStatus.REACHED.code
        J_M = sol.J - beta**T * phi + beta**T * max(phi, problem.M)
        assert abs(batch.J_M[i] - J_M) <= 1e-8 * abs(J_M), i
        assert abs(batch.phi_T_star[i] - phi) <= 1e-8 * problem.M, i


def test_a_start_that_never_reaches_omega_is_a_status_and_the_others_are_intact():
    problem, (A, B, Q, R, S, _) = random_lq(7, unstable=False, M=1e-2)
    near, far = np.full(4, 0.5), np.full(4, 1e3)  # far: phi(x_T) > M for every T <= 3
    T_max = 3
    batch = solve_chunk(problem, np.stack([near, far, near]), T_max, rule=AUTHORS_RULE)
    for T in range(1, T_max + 1):
        sol = riccati(A, B, Q, R, S, far, T)
        assert 0.5 * sol.xs[T] @ S @ sol.xs[T] > problem.M  # the far start indeed cannot reach by T_max
    assert batch.statuses[1] is BatchStatus.NOT_REACHED
    assert batch.T_star[1] == -1 and np.isnan(batch.J_M[1]) and np.isnan(batch.phi_T_star[1])
    assert batch.iterations[1] > 0  # it was searched, all T_max horizons
    assert_equals_per_start(batch, per_start(problem, [near, near], T_max, AUTHORS_RULE), rows=[0, 2])
    assert batch.counts()["NOT_REACHED"] == 1


def test_nan_start_is_invalid_and_leaves_the_others_intact():
    problem, _ = random_lq(7, unstable=True, M=1e-2)
    x0s = np.random.default_rng(3).normal(size=(3, 4))
    bad = x0s.copy()
    bad[1, 2] = np.nan
    batch = solve_chunk(problem, bad, 30, rule=AUTHORS_RULE, keep_plans=True)
    assert batch.statuses[1] is BatchStatus.INVALID
    assert batch.T_star[1] == -1 and np.isnan(batch.J_M[1]) and batch.iterations[1] == 0
    assert batch.plans[1] is None
    assert batch.reached[[0, 2]].all()
    assert_equals_per_start(batch, per_start(problem, x0s[[0, 2]], 30, AUTHORS_RULE), rows=[0, 2])


def test_rows_of_the_wrong_length_are_all_invalid_and_nothing_is_solved():
    x0s, valid = valid_starts(np.zeros((2, 3)), 4)
    assert not valid.any()
    batch = solve_chunk_slow(car(1), np.zeros((2, 3)), 10, rule=AUTHORS_RULE)
    assert all(s is BatchStatus.INVALID for s in batch.statuses)
    with pytest.raises(ValueError, match="`x0s`"):
        solve_chunk(car(1), np.zeros((2, 2, 4)), 10)
    with pytest.raises(TypeError, match="`rule`"):
        solve_chunk(car(1), np.zeros((1, 4)), 10, rule="authors")


def test_progress_reports_every_start():
    events = []
    solve_chunk(car(1), np.array([[np.nan] * 4, [np.inf] * 4]), 10, progress=events.append)
    assert [(e.stage, e.done, e.total) for e in events] == [("start", 1, 2), ("start", 2, 2)]


def _linear_batch(a: float, b: np.ndarray) -> BatchResult:
    """A BatchResult on a 2-D grid (x, y) whose J^M = a + b . (x, y) (a function linear in the grid)."""
    grid = GridSpec(dims=(0, 1), values=(np.linspace(0.0, 4.0, 5), np.array([-1.0, 0.0, 0.5, 2.0])),
                    base=np.array([0.0, 0.0, 0.3, 0.0]))
    x0s = grid.starts()
    J = a + x0s[:, :2] @ b
    N = len(x0s)
    return BatchResult(x0s, np.full(N, 7), J, np.zeros(N), np.zeros(N, int), np.ones(N, int), 20, 0.1, 1.0, grid=grid)


def test_value_function_is_exact_on_a_function_linear_in_the_grid():
    a, b = 3.0, np.array([2.0, -0.5])
    vf = _linear_batch(a, b).value_function()
    rng = np.random.default_rng(0)
    pts = np.stack([rng.uniform(0, 4, 50), rng.uniform(-1, 2, 50), rng.normal(size=50), rng.normal(size=50)], axis=1)
    np.testing.assert_allclose(vf(pts), a + pts[:, :2] @ b, rtol=1e-13, atol=1e-13)
    assert vf(pts[0]) == pytest.approx(a + pts[0, :2] @ b, rel=1e-13)
    assert vf.loo_error["points"] == 5 * 4 - 4  # every point but the 4 corners is interior along an axis
    assert vf.loo_error["max"] <= 1e-13
    assert np.isnan(vf(np.array([5.0, 0.0, 0.0, 0.0])))  # outside the grid: NaN, not an extrapolation


def test_value_function_leave_one_out_sees_curvature():
    # J = x^2 on the grid: linear interpolation from the two neighbours errs by h^2 at every interior point.
    grid = GridSpec(dims=(0,), values=(np.linspace(0.0, 1.0, 6),), base=np.zeros(4))
    x0s = grid.starts()
    N = len(x0s)
    batch = BatchResult(x0s, np.full(N, 7), x0s[:, 0] ** 2, np.zeros(N), np.zeros(N, int), np.ones(N, int), 20, 0.1,
                        1.0, grid=grid)
    loo = batch.value_function().loo_error
    assert loo["points"] == 4 and loo["max"] == pytest.approx(0.2**2, rel=1e-12)


def test_solve_fixed_vmapped_equals_one_solve_per_start():
    # The vmapped program is the one-horizon program of freehorizon.solve; lanes that stop early
    # keep their carry, so each lane is its own solve: same iterations and status, numbers to
    # round-off (batched kernels: not bit for bit).
    from freehorizon.batch.fixed import solve_fixed
    from freehorizon.systems import make

    problem = make("unicycle")
    rng = np.random.default_rng(4)
    x0s = np.column_stack([rng.uniform(-2, 2, 5), rng.uniform(-2, 2, 5), rng.uniform(-np.pi, np.pi, 5)])
    batch = solve_fixed(problem, 30, x0s, lanes=2)  # 3 calls, the last padded
    for i, x0 in enumerate(x0s):
        sol = problem.solve(30, x0=x0)
        assert batch.iterations[i] == sol.iterations and batch.status[i] == sol.status.value, i
        assert abs(batch.total[i] - sol.total_cost) <= 1e-12 * abs(sol.total_cost), i
        np.testing.assert_allclose(batch.us[i], sol.us, rtol=0, atol=1e-10 * (1 + np.max(np.abs(sol.us))))
        np.testing.assert_allclose(batch.xs[i], sol.xs, rtol=0, atol=1e-10 * (1 + np.max(np.abs(sol.xs))))
    assert batch.converged.all()
    with pytest.raises(ValueError, match="`x0s`"):
        solve_fixed(problem, 30, np.array([[np.nan, 0.0, 0.0]]))
