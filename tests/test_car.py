"""The paper's car: derivatives, stationarity at T*, the search against independent cold solves, Lemma 3."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon.horizon import acocp_cost, acocp_cost_of
from freehorizon.systems.car import CASES, car, car_dynamics, car_running_cost
from objective import total_cost
from twins import car_cold_sweep, central_jacobian, rollout


def test_car_jacobians_equal_central_differences():
    rng = np.random.default_rng(0)
    f = car_dynamics
    for _ in range(3):
        x = jnp.asarray(CASES[1] + rng.normal(size=4))
        u = jnp.asarray(rng.normal(size=2) * 0.3)
        fx, fu = jax.jacfwd(f, argnums=(0, 1))(x, u)
        # central differences have truncation error ~ h^2 |f'''| and round-off ~ eps |f| / h;
        # with |f| ~ 10 and eps = 2.2e-16 both are below 1e-8 at h = 1e-6 (relative to |J| ~ 1..10)
        tol = 1e-7 * max(1.0, float(np.max(np.abs(fx))))
        A_fd, B_fd = central_jacobian(f, x, u, h=1e-6)
        np.testing.assert_allclose(fx, A_fd, atol=tol)
        np.testing.assert_allclose(fu, B_fd, atol=tol * max(1.0, float(np.max(np.abs(fu)))))


def test_plan_at_T_star_is_stationary(car1_search):
    res = car1_search
    sol = res.solution
    J = total_cost(car(1))
    g = jax.grad(J)(jnp.asarray(sol.us))
    # the same sum of positive stage costs in another program: round-off ~T eps, amplified by the
    # rollout's sensitivity; 1e-9 relative leaves it room
    assert abs(float(J(jnp.asarray(sol.us))) - sol.total_cost) < 1e-9 * sol.total_cost
    # the stop at a relative decrease rtol = 1e-12 leaves |g| ~ sqrt(2 rtol lambda_max J), ~1e-6 J here
    assert float(jnp.max(jnp.abs(g))) < 1e-6 * sol.total_cost


@pytest.mark.parametrize("case, expected_grid", [(1, 80), (2, 40)])
def test_paper_grid_first_hitting_time(case, expected_grid):
    res = fh.first_hitting_time(car(case), 150, rule=fh.Rule(grid_step=10))
    assert res.status is fh.HorizonStatus.REACHED
    assert res.T_star == expected_grid
    Ts = [row.T for row in res.table]
    assert Ts == list(range(10, expected_grid + 1, 10))
    assert all(row.phi_T > 0.1 for row in res.table[:-1])


CAR_T_MAX = 100  # conftest's: every car search and solve here runs in the one program of capacity 100
# Horizons below T* compared with independent solves: T*-5..T*, where phi(x^T_T) approaches M.
NEAR = 5


@pytest.mark.parametrize("case", [1, 2])
def test_cold_search_rows_equal_independent_cold_solves(case):
    """Under COLD (``replace(AUTHORS_RULE, warm="cold")``) x^T is the iLQR solve of horizon T from
    zero controls, whatever the search did before it. So each row of a COLD search must equal
    ``fh.solve(problem, T)`` from zero controls (the same compiled program: capacity T_max) bit
    for bit, and the plan of that solve, rolled out by the dynamics alone, must miss Omega_M at
    every T < T* and end in it at T*."""
    p = car(case)
    res = car_cold_sweep(case, CAR_T_MAX)
    T_star = res.T_star
    assert [row.T for row in res.table] == list(range(1, CAR_T_MAX + 1))
    assert all(row.phi_T > p.M for row in res.table[: T_star - 1])  # every shorter horizon solved and missed
    assert res.table[T_star - 1].phi_T <= p.M
    for T in range(max(1, T_star - NEAR), T_star + 1):
        sol = fh.solve(p, T, capacity=CAR_T_MAX)
        row = res.table[T - 1]
        assert (row.J_T, row.phi_T, row.running, row.iterations, row.status) == (
            sol.total_cost, sol.terminal_cost, sol.running_cost, sol.iterations, sol.status), T
        xs = rollout(car_dynamics, p.x0, sol.us)
# the same steps evaluated one at a time: round-off of <= 100 steps amplified by the car's
# sensitivity to its state (|df/dx| ~ 1 per step)
        np.testing.assert_allclose(xs, sol.xs, rtol=1e-10, atol=1e-10)
        assert (p.phi(xs[-1]) <= p.M) is (T == T_star), (T, p.phi(xs[-1]))


@pytest.mark.parametrize("case", [1, 2])
def test_authors_rule_keeps_the_cheaper_of_warm_and_cold_at_restarts(case):
    """Under AUTHORS_RULE x^T is the warm chain's solve, except at the restart horizons (T = 1 and
    multiples of 10), where the solve from zero controls replaces it when its J_T is strictly
    lower. So at every restart horizon T <= T* the row's J_T is at most the cold solve's, and a
    row labelled ``cold`` is that solve bit for bit; T* is the first row in Omega_M."""
    p = car(case)
    res = fh.first_hitting_time(p, CAR_T_MAX, rule=fh.AUTHORS_RULE)
    assert [row.T for row in res.table] == list(range(1, res.T_star + 1))
    assert all(row.phi_T > p.M for row in res.table[:-1]) and res.table[-1].phi_T <= p.M
    for row in res.table:
        if not fh.AUTHORS_RULE.restarts_at(row.T):
            assert row.start == "warm"
            continue
        cold = fh.solve(p, row.T, capacity=CAR_T_MAX)
        assert row.J_T <= cold.total_cost, row
        if row.start == "cold":
            assert (row.J_T, row.phi_T, row.iterations) == (cold.total_cost, cold.terminal_cost, cold.iterations)


def test_default_search_hit_holds_on_the_rolled_out_plan(car1_search, car2_search):
    """Under the default Rule x^T is the warm chain's (with restarts), so a row need not equal a
    cold solve; what must hold is the hit: phi(x_T) > M in every row T < T*, and the returned
    plan, rolled out by the dynamics alone from x0, ends in Omega_M at T* with the row's costs."""
    for res, case in ((car1_search, 1), (car2_search, 2)):
        p = car(case)
        T_star, sol = res.T_star, res.solution
        assert [row.T for row in res.table] == list(range(1, CAR_T_MAX + 1))  # stop_at_hit=False
        assert all(row.phi_T > p.M for row in res.table[: T_star - 1]) and res.table[T_star - 1].phi_T <= p.M
        assert sol.T == T_star and sol.us.shape == (T_star, 2)
        xs = rollout(car_dynamics, p.x0, sol.us)
# the same steps evaluated one at a time: round-off of <= 100 steps amplified by the car's
# sensitivity to its state (|df/dx| ~ 1 per step)
        np.testing.assert_allclose(xs, sol.xs, rtol=1e-10, atol=1e-10)
        phi = p.phi(xs[-1])
        assert phi <= p.M
        running = sum(float(car_running_cost(jnp.asarray(x), jnp.asarray(u))) for x, u in zip(xs[:-1], sol.us))
        row = res.table[T_star - 1]
        # the costs of that rollout: its round-off (above) carried into sums of positive stage costs
        assert abs(running - row.running) <= 1e-9 * row.running and abs(phi - row.phi_T) <= 1e-9
        if res.check.adopted is None:  # the first hit returned as it is: J^M = running + M (phi <= M)
            assert res.J_M == pytest.approx(running + p.M, rel=1e-9)


def test_past_T_star_the_cost_flattens_to_the_reference(car1_search):
    ref = fh.reference_solve(car(1), 500)
    assert ref.status is fh.Status.CONVERGED
    late = [row for row in car1_search.table if row.T >= car1_search.T_star]
    for row in late:
        # a property of the problem, not round-off: past T* the car is parked in the goal region and
        # the remaining stages of the 500-step reference cost below 0.1 % of J_ref
        assert abs(row.J_T - ref.total_cost) <= 1e-3 * ref.total_cost


def test_bellman_equation_along_the_plan(car1_search):
    """Lemma 3: J^M(x0) = sum_{k<40} c(x_k, u_k) + J^M(x_40) on our own plan.

    Both sides come from converged solves (relative accuracy ~1e-12 on J); the two searches
    land on the same branch, so the equation holds to round-off. 1e-8 relative leaves room.
    """
    res = car1_search
    sol = res.solution
    c = car_running_cost
    head = sum(float(c(jnp.asarray(sol.xs[k]), jnp.asarray(sol.us[k]))) for k in range(40))
    tail = fh.first_hitting_time(car(1, x0=sol.xs[40]), 100)
    assert tail.T_star == res.T_star - 40
    assert abs(res.J_M - (head + tail.J_M)) <= 1e-8 * res.J_M


def test_case2_start_is_near_case1_state_at_40():
    """Case 2's x0 is the paper's case-1 state at k = 40; on our grid plan (T = 80) it is close."""
    grid = fh.first_hitting_time(car(1), 80, rule=fh.Rule(grid_step=10))
    x40 = grid.solution.xs[40]
    assert np.max(np.abs(x40 - CASES[2])) < 0.1


def test_acocp_cost_uses_max_phi_M(car2_search):
    sol = car2_search.solution
    # the same two-term sum (running + max(phi, M)) computed twice: equal to an ulp (approx: 1e-6)
    assert car2_search.J_M == pytest.approx(acocp_cost_of(sol, 0.1))
    assert acocp_cost_of(sol, 0.1) == acocp_cost(sol.running_cost, sol.terminal_cost, sol.T, sol.beta, 0.1)
    assert car2_search.J_M == pytest.approx(sol.running_cost + 0.1)  # phi(x_T*) < M


def test_checkpointed_sweep_resumes_to_the_identical_result(tmp_path):
    """Kill after some horizons (simulated by a shorter first run), resume, compare bit for bit."""
    p = car(2)
    full = fh.first_hitting_time(p, 60)
    with pytest.raises(_Killed):
        fh.first_hitting_time(p, 60, checkpoint_dir=tmp_path, progress=_stop_after(20))
    resumed = fh.first_hitting_time(p, 60, checkpoint_dir=tmp_path)
    assert resumed.T_star == full.T_star
    assert [r.as_dict() for r in resumed.table] == [r.as_dict() for r in full.table]
    np.testing.assert_array_equal(resumed.solution.us, full.solution.us)
    assert resumed.J_M == full.J_M
    assert resumed.table[0].status is fh.Status.CONVERGED  # an enum in the row, its name on disk
    assert json.loads((tmp_path / "sweep.json").read_text())["rows"][0]["status"] == "CONVERGED"
    for other in (fh.Rule(restart_every=5), fh.Rule(grid_step=10)):  # another rule: refused, never replayed
        with pytest.raises(ValueError, match="checkpoint_dir"):
            fh.first_hitting_time(p, 60, rule=other, checkpoint_dir=tmp_path)


def test_checkpointed_sweep_extends_to_a_larger_T_max(tmp_path):
    """A sweep that did not reach Omega_M by T_max = 30, rerun with T_max = 60, equals the sweep
    run to 60 at once, bit for bit (a horizon's plan does not depend on T_max)."""
    p = car(2)
    full = fh.first_hitting_time(p, 60)
    short = fh.first_hitting_time(p, 30, checkpoint_dir=tmp_path)
    assert short.T_star is None and full.T_star == 39
    extended = fh.first_hitting_time(p, 60, checkpoint_dir=tmp_path)
    assert [r.as_dict() for r in extended.table] == [r.as_dict() for r in full.table]
    np.testing.assert_array_equal(extended.solution.us, full.solution.us)
    assert extended.T_star == full.T_star and extended.J_M == full.J_M


class _Killed(Exception):
    pass


def _stop_after(n):
    def progress(event):
        if event.data.T >= n:
            raise _Killed
    return progress
