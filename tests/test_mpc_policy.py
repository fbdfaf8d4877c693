"""Policy (plan + feedback + terminal), the simulator loop, MPC-N, and the Table II experiment.

Fast tests use car case 2 at T = N = 40 with one compiled capacity (40) shared by the plan and
by MPC-40 (same dynamics, costs, capacity and Options -> one program), plus a small linear
system whose LQR answer is known. Case 1 and the full Table II are marked slow.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import freehorizon as fh
from freehorizon.costs import quadratic_running_cost, quadratic_terminal_cost
from freehorizon.horizon import Rule
from freehorizon.lqr import lqr_terminal
from freehorizon.mpc import MPC, MPCStatus, run_mpc
from freehorizon.policy import Policy, Resolve, default_terminal, lqr_terminal_policy
from freehorizon.simulate import SimStatus, simulate
from freehorizon.systems.car import BrakeToStop, car, car_terminal

T_PLAN = 40  # case 2 enters Omega_M at T = 39 (1-step) / 40 (grid); a cold solve at 40 hits.


@pytest.fixture(scope="module")
def case2():
    problem = car(2)
    plan = fh.solve(problem, T_PLAN, capacity=T_PLAN)
    assert plan.converged, plan.message
    assert plan.terminal_cost <= problem.M  # precondition: the plan ends in Omega_M
    return problem, plan


# ----------------------------------------------------------------------------- a linear-quadratic system

DT = 0.1
A_DI = np.array([[1.0, DT], [0.0, 1.0]])
B_DI = np.array([[0.5 * DT**2], [DT]])
Q_DI = np.diag([1.0, 0.1])
R_DI = np.array([[0.5]])
# Discrete ARE of (A, B, Q, R): cost sum x'Qx + u'Ru has value x'Px; with the 0.5 factors of
# quadratic_running_cost the value is 0.5 x'Px, so phi = 0.5 x'Px is the exact cost-to-go.
P_DI = scipy.linalg.solve_discrete_are(A_DI, B_DI, Q_DI, R_DI)
K_DI = -np.linalg.solve(R_DI + B_DI.T @ P_DI @ B_DI, B_DI.T @ P_DI @ A_DI)


def _di_dynamics(x, u):
    return jnp.asarray(A_DI) @ x + jnp.asarray(B_DI) @ u


# Module-level functions: every double-integrator problem below shares one compiled program per capacity.
_DI_COST = quadratic_running_cost(Q_DI, R_DI, np.zeros(2))
_DI_PHI = quadratic_terminal_cost(P_DI, np.zeros(2))


def _double_integrator(M=1e-3):
    return fh.Problem(_di_dynamics, _DI_COST, _DI_PHI, np.array([1.0, 0.0]), control_dim=1, M=M, name="double-integrator")


def test_lqr_terminal_is_the_dare_gain_and_fixed_point_of_ilqr():
    problem = _double_integrator()
    term = lqr_terminal_policy(problem)
    # Known answer: scipy's DARE; tolerance: both are direct solves of a well-conditioned 2x2 DARE.
    # freehorizon.lqr expands c to second order (Q = c_xx / 2), so its value matrix is P_DI / 2.
    np.testing.assert_allclose(lqr_terminal(problem).P, 0.5 * P_DI, rtol=1e-10, atol=1e-12)
    x = np.array([0.3, -0.7])
    np.testing.assert_allclose(term(x, 0), K_DI @ x, rtol=1e-10, atol=1e-12)
    # With phi = 0.5 x'Px the Riccati recursion is at its fixed point: every iLQR gain is K_lqr
    # (python-control's "finite horizon with the DARE terminal cost reproduces LQR").
    sol = fh.solve(problem, 20, capacity=60)  # capacity 60: the program of the re-solve test
    # phi is the exact cost-to-go, so every stage's Riccati gain is the DARE's; the backward pass
    # reaches it after one Newton step, to its round-off times the 2x2 DARE's small condition number
    np.testing.assert_allclose(sol.K, np.broadcast_to(K_DI, sol.K.shape), rtol=1e-8, atol=1e-10)
    # And the optimal value is 0.5 x0'P x0 (LQ: iLQR is exact in one Newton step).
    x0 = problem.x0
    # the value function at x0: the same Bellman identity, to round-off over 20 stages
    assert abs(sol.total_cost - 0.5 * x0 @ P_DI @ x0) <= 1e-10 * (0.5 * x0 @ P_DI @ x0)
    assert default_terminal(problem).K.shape == (1, 2)


def test_car_has_no_lqr_terminal_policy():
    problem = car(2)
    with pytest.raises(ValueError, match="not stabilizable"):
        lqr_terminal_policy(problem, np.array([10.0, 5.0, 0.0, 0.0]))
    assert isinstance(default_terminal(problem), BrakeToStop)
    assert problem.terminal_policy == car_terminal()  # the car brings its own terminal policy


def test_car_names_its_case_only_for_the_case_start():
    assert car(1).name == "car-case1" and car(2).name == "car-case2"
    assert car(1, x0=np.array([9.0, 5.0, 0.0, 0.0])).name == "car"


def test_brake_to_stop_stops_in_one_step():
    problem = car(2)
    x = np.array([10.001, 4.999, 1.2, -0.09])
    u = car_terminal()(x, 0)
    x1 = np.asarray(problem.dynamics(x, u))
    # Euler with the input held: v_1 = v + dt a = 0 exactly (up to the 100-substep sum's round-off).
    assert abs(x1[3]) <= 1e-14
    # Distance travelled while braking: forward Euler over 100 substeps of h = dt / 100 sums
    # h v (1 - i/100) for i < 100, i.e. |v| dt (1 + 1/100) / 2 (the exact ODE gives |v| dt / 2).
    assert abs(np.linalg.norm(x1[:2] - x[:2]) - 0.5 * 0.09 * 0.1 * 1.01) <= 1e-12
    assert x1[2] == pytest.approx(x[2], abs=1e-15)  # steering 0 and v -> 0: the heading is held


# ----------------------------------------------------------------------------- policy on the car


def test_policy_reproduces_the_open_loop_plan(case2):
    problem, plan = case2
    traj = simulate(problem, Policy(problem, plan), T_PLAN)
    assert traj.status is SimStatus.COMPLETED
    # Same f in the plant as in the planner, x_k = xs[k], so the feedback term is zero. The
    # planner's rollout is a compiled scan, the plant a jitted single step: equal to round-off.
    np.testing.assert_allclose(traj.xs, plan.xs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(traj.us, plan.us, rtol=0, atol=1e-9)
    assert abs(traj.cost_to(T_PLAN) - plan.total_cost) <= 1e-9 * plan.total_cost


def test_policy_feedback_rejects_a_small_perturbation(case2):
    problem, plan = case2
    dx = np.array([1e-3, -1e-3, 1e-3, 1e-3])
    closed = simulate(problem, Policy(problem, plan), T_PLAN, x0=plan.xs[0] + dx)
    opened = simulate(problem, Policy(problem, plan, feedback=False), T_PLAN, x0=plan.xs[0] + dx)
    # TVLQR about the plan: the closed-loop end error is smaller than the open-loop one.
    err_closed = np.linalg.norm(closed.xs[-1] - plan.xs[-1])
    err_open = np.linalg.norm(opened.xs[-1] - plan.xs[-1])
    assert err_closed < err_open


def test_policy_outside_its_plan_is_the_terminal_policy(case2):
    problem, plan = case2
    term = car_terminal()
    pol = Policy(problem, plan, terminal=term)
    x = plan.xs[-1] + 1e-3
    for k in (T_PLAN, T_PLAN + 1, 10 * T_PLAN):
        np.testing.assert_array_equal(pol(x, k), term(x, k))
    np.testing.assert_array_equal(pol(plan.xs[5], 5), plan.us[5])  # inside the plan: feedforward
    with pytest.raises(ValueError, match="`k`"):
        pol(x, -1)


def test_brake_terminal_keeps_the_car_in_omega_m_for_500_steps(case2):
    problem, plan = case2
    traj = simulate(problem, Policy(problem, plan), T_PLAN + 500)
    assert np.all(traj.phi[T_PLAN:] <= problem.M)
    # (the brake's v -> 0 is exact up to the rounding of the last Euler substep's v + dt a)
    assert traj.xs[-1, 3] == 0.0 or abs(traj.xs[-1, 3]) < 1e-14  # at rest
    assert traj.entry_time() <= T_PLAN


def test_tail_of_the_plan_is_optimal_for_the_tail_problem(case2):
    """Bellman: from xs[j] over the remaining T - j steps, the plan's tail is already stationary."""
    problem, plan = case2
    j = 10
    tail = fh.solve(problem, T_PLAN - j, plan.us[j:], capacity=T_PLAN, x0=plan.xs[j])
    assert tail.converged
    # The tail starts at a stationary point; iLQR's stopping tolerances (rtol 1e-12) bound the change.
    np.testing.assert_allclose(tail.us, plan.us[j:], rtol=0, atol=1e-6)
    tail_cost = plan.terminal_cost + sum(float(problem.running_cost(x, u)) for x, u in zip(plan.xs[j:-1], plan.us[j:]))
    # the tail's cost against the plan's stage costs: the plan change above, squared (J is
    # stationary in u), plus the round-off of summing positive stage costs
    assert abs(tail.total_cost - tail_cost) <= 1e-9 * tail_cost


# ----------------------------------------------------------------------------- MPC


def test_mpc_with_n_at_least_t_star_follows_the_plan_cost(case2):
    problem, plan = case2
    steps = 120  # MPC-40 settles in Omega_M at k = 88 on this case
    res = run_mpc(problem, T_PLAN, steps)
    traj = res.trajectory
    assert res.status in (MPCStatus.CONVERGED, MPCStatus.BUDGET), res.message
    # Step 0 solves exactly the plan's problem from the same zero controls: the same input.
    # (another compiled program for the same problem: round-off only)
    np.testing.assert_allclose(traj.us[0], plan.us[0], rtol=0, atol=1e-12)
    # Later steps re-plan over a horizon receding past T*, so the closed loop leaves the plan
    # (it enters Omega_M at 43, not 40) but its score once settled in Omega_M is again within M of
    # the plan's cost: both are costs of reaching Omega_M from x0, and past the first hitting time
    # the optimal cost moves by less than the terminal level (Lemma 2; measured here:
    # J^40 - J_ref(T = 500, phi = 0) = 0.045 < M = 0.1).
    assert traj.phi[-1] <= problem.M
    assert abs(traj.cost_to(steps) - plan.total_cost) <= problem.M


def test_mpc_is_deterministic(case2):
    problem, _ = case2
    a = run_mpc(problem, T_PLAN, 12)
    b = run_mpc(problem, T_PLAN, 12)
    np.testing.assert_array_equal(a.trajectory.xs, b.trajectory.xs)
    np.testing.assert_array_equal(a.trajectory.us, b.trajectory.us)
    assert [s.iterations for s in a.steps] == [s.iterations for s in b.steps]


def test_mpc_controller_warm_starts_by_shifting(case2):
    problem, _ = case2
    mpc = MPC(problem, T_PLAN)
    u0 = mpc(problem.x0, 0)
    warm = mpc._us_warm
    sol = fh.solve(problem, T_PLAN, capacity=T_PLAN)
    np.testing.assert_array_equal(u0, sol.us[0])
    np.testing.assert_array_equal(warm[:-1], sol.us[1:])
    np.testing.assert_array_equal(warm[-1], sol.us[-1])
    with pytest.raises(ValueError, match="`N`"):
        MPC(problem, 0)
    with pytest.raises(TypeError, match="max_iter"):  # one way to set the budget: Options(max_iter=...)
        MPC(problem, 5, max_iter=3, options=fh.Options())


def test_plant_noise_is_injected_and_seeded(case2):
    problem, plan = case2
    ws = 1e-3 * np.random.default_rng(0).standard_normal((T_PLAN, 4))
    a = simulate(problem, Policy(problem, plan), T_PLAN, ws=ws)
    b = simulate(problem, Policy(problem, plan), T_PLAN, ws=ws)
    np.testing.assert_array_equal(a.xs, b.xs)
    # (a kick of the noise's size moves the states by far more than any round-off)
    assert np.max(np.abs(a.xs - plan.xs)) > 1e-4  # the noise did reach the plant
    with pytest.raises(ValueError, match="`ws`"):
        simulate(problem, Policy(problem, plan), T_PLAN, ws=ws[:-1])


def test_trajectory_scores():
    problem = _double_integrator(M=0.05)
    term = lqr_terminal_policy(problem)
    traj = simulate(problem, term, 60)
    # cost_to is sum_{k<T} c + phi(x_T); phi = 0.5 x'Px is the exact LQR cost-to-go, so under the
    # LQR policy cost_to(T) is constant in T (Bellman equation of the LQ problem).
    values = [traj.cost_to(T) for T in range(61)]
    # (the identity holds exactly in real arithmetic: what is left is 60 steps of round-off)
    np.testing.assert_allclose(values, values[0], rtol=1e-12)
    e = traj.entry_time()
    assert traj.phi[e] <= problem.M and np.all(traj.phi[:e] > problem.M)
    eg = traj.entry_time(grid_step=10)
    assert eg % 10 == 0 and eg >= e


def test_compiled_simulation_matches_the_loop():
    problem = _double_integrator(M=0.05)
    term = lqr_terminal_policy(problem)
    ws = 1e-3 * np.random.default_rng(1).standard_normal((60, 2))
    loop = simulate(problem, term, 60, ws=ws)
    scan = simulate(problem, term, 60, ws=ws, jit=True)
    assert scan.status is SimStatus.COMPLETED
    # The same recursion, one compiled scan against NumPy steps: equal to round-off.
    for name in ("xs", "us", "c", "phi"):
        # (a stable 2x2 closed loop over 60 steps: a few ulps carried, not amplified)
        np.testing.assert_allclose(getattr(scan, name), getattr(loop, name), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(scan.policy_seconds, 0.0)


def test_compiled_simulation_stops_recording_at_a_non_finite_state():
    problem = _double_integrator()
    unstable = lqr_terminal_policy(problem)
    unstable = type(unstable)(-1e3 * unstable.K, unstable.x_goal, unstable.u_goal)  # u = +1e3 K x: diverges
    last = []
    for jit in (False, True):
        traj = simulate(problem, unstable, 400, jit=jit)
        assert traj.status is SimStatus.NON_FINITE
        # k: the first step whose cost or next state is not finite; it is recorded, nothing after it.
        k = int(np.argmin(np.isfinite(traj.c) & np.all(np.isfinite(traj.xs[1:]), axis=1)))
        assert np.all(np.isfinite(traj.us[: k + 1])) and np.all(np.isnan(traj.us[k + 1 :]))
        assert np.all(np.isnan(traj.c[k + 1 :])) and np.all(np.isnan(traj.xs[k + 2 :]))
        last.append(k)
    assert last[0] == last[1]


def test_event_triggered_resolve_on_drift():
    problem = _double_integrator(M=0.05)
    result = fh.first_hitting_time(problem, 60)
    assert result.T_star is not None
    kick = np.zeros((60, 2))
    kick[3] = [0.5, 0.0]  # a push the plan does not know about
    pol = Policy.from_horizon(problem, result, resolve=Resolve(drift_tol=0.1, T_max=60))
    traj = simulate(problem, pol, 60, ws=kick)
    assert [e.reason for e in pol.events][:1] == ["drift"]
    assert pol.events[0].k == 4 and pol.events[0].T_star is not None
    assert pol.events[0].status is fh.HorizonStatus.REACHED
    assert traj.phi[-1] <= problem.M
    # For an LQ problem with phi = the exact cost-to-go, every iLQR gain is K_lqr and us[k] =
    # K_lqr xs[k]: the plan's feedback policy is already u = K_lqr x, optimal from any state, so
    # re-solving from the kicked state gives the same closed loop (to iLQR's one-Newton-step round-off).
    plain = simulate(problem, Policy.from_horizon(problem, result, resolve=None), 60, ws=kick)
    # (that round-off: the K_lqr of both solves to ~1e-10, times |x| <= ~10 over 60 stable steps)
    np.testing.assert_allclose(plain.xs, traj.xs, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- slow: the paper's numbers


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_table2_transfer_times_match_the_paper(case):
    from freehorizon.experiments.mpc import PAPER_TRANSFER_TIMES, table2

    result = table2(case)
    rows = {r.name: r for r in result.rows}
    for name, paper in PAPER_TRANSFER_TIMES[case].items():
        assert rows[name].entry_grid == paper, (name, rows[name].entry_grid, paper)
    # Every policy's score at T = 200 is at least the infinite-horizon reference, up to the
    # reference's own terminal gap (it has phi = 0, the scores add phi(x_200) >= 0).
    for r in result.rows:
        assert r.cost_final >= result.reference_cost - 1e-3


@pytest.mark.slow
def test_brake_terminal_keeps_case1_in_omega_m_for_500_steps():
    problem = car(1)
    for result in (fh.first_hitting_time(problem, 200, rule=Rule(grid_step=10)),
                   fh.first_hitting_time(problem, 150, rule=Rule(T_min=10))):
        T = result.T_star
        traj = simulate(problem, Policy.from_horizon(problem, result), T + 500)
        assert np.all(traj.phi[T:] <= problem.M)


@pytest.mark.slow
def test_cli_mpc_and_disturbance(tmp_path):
    import json

    from typer.testing import CliRunner

    from freehorizon.cli import app

    runner = CliRunner()
    out = tmp_path / "mpc"
    r = runner.invoke(app, ["experiment", "mpc", "--case", "2", "--horizons", "20", "--json", "--out", str(out)])
    assert r.exit_code == 0, r.output
    payload = json.loads(r.stdout)
    assert {p.split("/")[-1] for p in payload["files"]} >= {"table.md", "table.csv", "costs.png", "result.json"}
    out = tmp_path / "dist"
    r = runner.invoke(
        app,
        ["experiment", "disturbance", "--case", "2", "--trials", "1", "--levels", "0.001", "--horizons", "20",
         "--json", "--out", str(out)],
    )
    assert r.exit_code == 0, r.output
    payload = json.loads(r.stdout)
    assert len(payload["rows"]) == 3 and (out / "disturbance.png").exists()
