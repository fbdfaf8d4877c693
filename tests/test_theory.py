"""The paper's theory as measured facts: D-ACOCP's discount, LQR terminal ingredients, certificates.

Known answers: a numpy discounted Riccati twin (``twins.riccati``, written from the textbook
recursion, not from the solver), the DARE (scipy), the PBH test; the paper's statements as
inequalities on computed solutions: Theorem 1's two bounds on an LQ problem, Lemma 2 and the
Bellman equation (Lemma 3) of AC-OCP on the car, whose searches start at T = 1. No number the
code produced is asserted; all random problems are seeded.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import freehorizon as fh
from freehorizon import certify, lqr
from freehorizon.certify import COLD
from freehorizon.systems.car import car
from twins import car_cold_sweep, perturbed, random_lq, riccati

# ----------------------------------------------------------------------------- D-ACOCP against the twin


@pytest.mark.parametrize("unstable", [False, True])
def test_discounted_ilqr_equals_riccati_twin(unstable):
    # iLQR on an LQ problem is one Newton step; the only error is round-off in the sweep and the
    # rollout, far below 1e-8 relative (the acceptance bound). beta is traced, so problem.replace(beta=)
    # reuses the compiled program.
    base, (A, B, Q, R, S, x0) = random_lq(3 + int(unstable), unstable=unstable, beta=1.0)
    for beta, T in ((0.9, 25), (0.97, 25), (0.97, 7), (1.0, 25)):
        sol = fh.solve(base.replace(beta=beta), T, capacity=25)
        us, xs, _, _, J = riccati(A, B, Q, R, S, x0, T, beta)  # J: the value function 0.5 x0'P_0 x0
        assert sol.converged, sol.message
        # LQ: the first Newton step is exact; round-off of two recursions over T stages separates them
        assert abs(sol.total_cost - J) <= 1e-8 * abs(J), (beta, T)
        np.testing.assert_allclose(sol.us, us, rtol=1e-8, atol=1e-8 * np.max(np.abs(us)))
        np.testing.assert_allclose(sol.xs, xs, rtol=1e-8, atol=1e-8 * np.max(np.abs(xs)))


# ----------------------------------------------------------------------------- LQR terminal ingredients


@pytest.mark.parametrize("beta", [1.0, 0.95])
def test_dare_terminal_cost_gives_infinite_horizon_lqr_at_every_T(beta):
    # phi = x'Px with P the (discounted) DARE solution is the exact infinite-horizon cost-to-go of
    # the LQ problem, so FH-OCP with it has value x0'P x0 and the stationary control u = -K x at
    # every T (Bellman: P is a fixed point of the Riccati recursion). 1e-8 relative: round-off.
    problem, (A, B, Q, R, S, x0) = random_lq(7, unstable=True, beta=beta)
    ing = lqr.lqr_terminal(problem, np.zeros(4), np.zeros(2))
    # The costs are 0.5 e'Qe + 0.5 u'Ru, so lqr's Q, R (half the Hessians) are Q / 2, R / 2.
    np.testing.assert_allclose(ing.Q, 0.5 * Q, atol=1e-12)
    P_ref = scipy.linalg.solve_discrete_are(np.sqrt(beta) * A, np.sqrt(beta) * B, 0.5 * Q, 0.5 * R)
    # two direct DARE solvers on a well-conditioned small problem: round-off times its condition
    np.testing.assert_allclose(ing.P, P_ref, rtol=1e-10, atol=1e-12)
    assert np.all(np.abs(ing.closed_loop_eigenvalues) * np.sqrt(beta) < 1)
    lqr_problem = ing.apply(problem)
    J_inf = x0 @ ing.P @ x0
    for T in (1, 2, 5, 13, 30):
        sol = fh.solve(lqr_problem, T, capacity=30)
        # phi = the DARE's value: the finite-horizon value equals J_inf for every T (round-off only)
        assert abs(sol.total_cost - J_inf) <= 1e-8 * J_inf, T
        u_lqr = -(ing.K @ sol.xs[:-1].T).T
        np.testing.assert_allclose(sol.us, u_lqr, atol=1e-8 * np.max(np.abs(u_lqr)))


def test_pbh_and_car_not_stabilizable():
    # A controllable pair passes; the car at its target (v = 0) cannot move its heading or its
    # lateral position to first order: PBH fails at lambda = 1 and the error names the problem.
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    assert lqr.uncontrollable_modes(A, np.array([[0.0], [0.1]])) == []
    assert lqr.uncontrollable_modes(A, np.array([[0.1], [0.0]])) != []
    with pytest.raises(lqr.NotStabilizableError, match=r"car-case1.*not stabilizable.*quadratic_terminal_cost"):
        lqr.lqr_terminal(car(1))


def test_lqr_rejects_non_equilibrium():
    from freehorizon.systems import pendulum

    problem = pendulum.pendulum()
    with pytest.raises(ValueError, match="not an equilibrium"):
        lqr.lqr_terminal(problem, np.array([1.0, 0.0]), np.zeros(1))


@pytest.mark.parametrize("name", ["pendulum", "pendulum-75deg", "cartpole"])
def test_registered_systems_and_lqr_tail(name):
    # The LQR policy from the goal's neighbourhood converges (closed-loop eigenvalues < 1), and on
    # the nonlinear system its tail cost from a state near the goal agrees with phi = e'Pe to
    # second order: |tail - phi| = O(|e|^3), so at |e| = 1e-3 the relative gap is below 1e-2.
    from freehorizon import systems
    from freehorizon.systems import cartpole, pendulum

    problem = systems.make(name)
    ing = cartpole.cartpole_lqr(1.0) if name == "cartpole" else pendulum.pendulum_lqr(1.0)
    np.testing.assert_array_equal(problem.terminal_cost.S, ing.terminal_cost.S)  # phi = the LQR cost-to-go
    # phi and pi wrap the angle exactly where c does (the cart-pole's pole angle; the pendulum: none)
    assert problem.terminal_cost.wrap == ing.policy.wrap == problem.running_cost.wrap
    assert np.all(np.abs(ing.closed_loop_eigenvalues) < 1)
    rng = np.random.default_rng(0)
    e = 1e-3 * rng.normal(size=problem.state_dim)
    x = ing.x_goal + e
    costs = fh.simulate(problem, ing.policy, 400, x0=x, jit=True).c
    phi = problem.phi(x)
    # not round-off: the linearization at the goal, |e| = 1e-3, leaves O(|e|) relative error in the
    # quadratic cost-to-go of the nonlinear closed loop
    assert abs(costs.sum() - phi) <= 1e-2 * phi


def test_pendulum_lqr_terminal_reaches_long_horizon_cost():
    # The predecessor's claim, measured: a short transfer with the LQR terminal cost plus its LQR
    # tail costs what the long horizon costs. T = 20 is within 1e-3 relative of the 150-step
    # swing-up reference (docs/theory.md: 96.7513 vs 96.7513; T = 10 is 2.3e-4 above).
    from freehorizon.experiments import theory as th

    sw = th.system_sweep("pendulum", Ts=(5, 20), T_ref=40, tail_steps=300)
    by_T = {r.T: r for r in sw.rows}
    assert by_T[20].total <= (1 + 1e-3) * sw.J_ref
    assert by_T[5].total > by_T[20].total  # too short: the tail leaves the linear regime
    assert sw.T_short is not None and sw.T_short <= 20


# ----------------------------------------------------------------------------- Theorem 1 on an LQ problem


def test_acocp_cost_converges_to_the_dare_value_as_M_shrinks():
    """Theorem 1 on a linear-quadratic problem, where J*(x) = 0.5 x'Px is known (the DARE) and
    iLQR solves every FH-OCP globally. With x^T the plan at the first hit T*(M) and x* the
    infinite-horizon optimal trajectory (u = -K x), the two halves of the paper's proof read

        J^M - J*  >=  M - 0.5 x_T*' P x_T*                   (the plan, then the optimal tail)
        J^M - J*  <=  M + phi(x*_T*) - 0.5 x*_T*' P x*_T* - phi(x_T*)   (x* cut at T*, in FH-OCP)

    so |J^M - J*| <= M + phi(x*_T*) + 0.5 x_T*' P x_T* -> 0 as M -> 0; and T*(M) grows as M
    shrinks (Omega_M shrinks; under the cold rule x^T does not depend on M). 1e-9 relative:
    round-off of a Newton step."""
    T_max = 25
    base, (A, B, Q, R, S, x0) = random_lq(5, unstable=True)
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    J_star = 0.5 * x0 @ P @ x0
    x_opt = [x0]
    for _ in range(T_max):
        x_opt.append((A - B @ K) @ x_opt[-1])
    sweep = fh.first_hitting_time(base, T_max, rule=COLD, stop_at_hit=False)
    tol = 1e-9 * J_star
    T_prev, widths = 0, []
    for M in (1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 1e-8):
        hit = next(row for row in sweep.table if row.phi_T <= M)
        assert hit.T >= T_prev  # T*(M) is monotone
        T_prev = hit.T
        sol = fh.solve(base, hit.T, capacity=T_max)
        assert sol.running_cost == hit.running
        J_M = hit.running + M  # acocp_cost: phi(x_T*) <= M
        xT, xs_T = sol.xs[-1], x_opt[hit.T]
        gap = J_M - J_star
        assert gap >= M - 0.5 * xT @ P @ xT - tol, M
        assert gap <= M + 0.5 * xs_T @ S @ xs_T - 0.5 * xs_T @ P @ xs_T - 0.5 * xT @ S @ xT + tol, M
        widths.append(M + 0.5 * xs_T @ S @ xs_T + 0.5 * xT @ P @ xT)
        assert abs(gap) <= widths[-1] + tol
    assert widths[-1] < 1e-6 * J_star  # the bound itself goes to 0: J^M -> J*


# ----------------------------------------------------------------------------- certificates on the car

# The car searches and fresh searches run the cold rule of the certificates (certify.COLD: every T
# from zero controls alone) from T = 1, so no hit below the searched range can hide; T_MAX is the
# capacity of conftest's car searches, so all of them run in one compiled program.
T_MAX = 100


@pytest.fixture(scope="module", params=[1, 2], ids=["case1", "case2"])
def car_plan(request):
    case = request.param
    problem = car(case)
    result = car_cold_sweep(case, T_MAX)
    T = result.T_star
    steps = (0, T // 4, T // 2, 3 * T // 4, T - 2)
    samples = certify.fresh_values(problem, result, steps=steps, T_max=T_MAX)
    return problem, result, samples


def test_the_car_sweep_hits_first_at_T_star(car_plan):
    # Lemma 1 / Lemma 2's T(Omega_M): every horizon T = 1..T*-1 was solved and missed Omega_M.
    problem, result, _ = car_plan
    rows = result.table
    assert [row.T for row in rows] == list(range(1, T_MAX + 1))
    assert all(row.phi_T > problem.M for row in rows[: result.T_star - 1])
    assert rows[result.T_star - 1].phi_T <= problem.M and result.J_M == rows[result.T_star - 1].running + problem.M


def test_bellman_and_clf_certificates_pass_on_the_car(car_plan):
    problem, result, samples = car_plan
    bell = certify.bellman_certificate(problem, result, samples=samples)
    assert bell.passed, bell.message
    assert bell.max_relative < 1e-6
    # The fresh search from xs[k+1] (from T = 1) finds the plan's own remaining horizon
    # (principle of optimality: the plan's tail is the FH-OCP optimum of the shorter horizon).
    assert bell.fresh_T_star == tuple(result.T_star - k - 1 for k in samples.steps)
    clf = certify.clf_certificate(problem, result, samples=samples)
    assert clf.passed, clf.message
    assert all(d > 0 for d in clf.decrease)


def test_certificates_fail_on_a_perturbed_plan(car_plan):
    # A wrong first control: the plan's tail is no longer optimal from the new x_1, so the plan's
    # value V_0 exceeds the Bellman backup c_0 + J^M(x_1) by far more than the tolerance.
    problem, result, _ = car_plan
    bad = perturbed(result, problem, [0.2, 0.02])
    bell = certify.bellman_certificate(problem, bad, steps=(0,), T_max=T_MAX)
    assert not bell.passed
    assert bell.residual[0] > 1e-3 * bell.V[0]


def _lemma2_costs(sweep, M):
    """J^M(T) = running + max(phi, M) of every feasible row (phi <= M), computed from the rows."""
    return {row.T: row.running + max(row.phi_T, M) for row in sweep.table if row.phi_T <= M}


@pytest.mark.parametrize("case", [1, 2])
def test_hitting_time_certificate_at_the_papers_M(case):
    # Lemma 2 at the paper's M = 0.1 (Table I) on the cold sweep T = 1..T_MAX: the first hit is
    # the cheapest feasible horizon, and the certificate says so with the rows' own costs.
    problem, sweep = car(case), car_cold_sweep(case, T_MAX)
    rep = certify.hitting_time_certificate(problem, T_MAX, sweep=sweep)
    costs = _lemma2_costs(sweep, problem.M)
    assert rep.T_star == min(costs) == sweep.T_star and rep.J_star == costs[rep.T_star] == sweep.J_M
    assert rep.passed, rep.message
    assert rep.J_star <= min(costs.values()) * (1 + rep.rtol)


def test_hitting_time_certificate_reports_a_failure():
    # At M = 10 the case-1 sweep first enters Omega_M on its early, expensive branch while a later
    # feasible horizon is cheaper: Lemma 2 does not hold for these local optima, and the
    # certificate must say so. Under the cold rule the rows do not depend on M (checked on the
    # search up to the first hit), so the M = 0.1 sweep serves M = 10.
    problem, sweep = car(1, M=10.0), car_cold_sweep(1, T_MAX)
    short = fh.first_hitting_time(problem, T_MAX, rule=COLD)
    assert [r.as_dict() for r in short.table] == [r.as_dict() for r in sweep.table[: short.T_star]]
    rep = certify.hitting_time_certificate(problem, T_MAX, sweep=sweep)
    costs = _lemma2_costs(sweep, problem.M)
    assert rep.T_star == min(costs) == short.T_star and rep.J_star == costs[rep.T_star]
    assert rep.J_best == min(costs.values()) < rep.J_star * (1 - rep.rtol)
    assert not rep.passed and "Lemma 2 fails" in rep.message


def test_m_convergence_report_on_case2():
    # Theorem 1 on case 2, from the cold sweep T = 1..T_MAX: T*(M) only grows as M shrinks
    # (Omega_M shrinks and the rows do not depend on M), T*(0.1) is the sweep's own first hit,
    # and J^M at the smallest M lies within the report's default rtol = 1e-2 of the horizon-500
    # reference (docs/theory.md: the gap plateaus below that, short of Theorem 1's limit).
    problem = car(2)
    sweep = car_cold_sweep(2, T_MAX)
    rep = certify.m_convergence(problem, (0.1, 0.01, 0.001), T_max=T_MAX, T_ref=500, sweep=sweep)
    assert rep.passed, rep.message
    assert rep.T_star[0] == sweep.T_star
    assert list(rep.T_star) == sorted(rep.T_star)
    for M, T, J in zip(rep.M, rep.T_star, rep.J_M):
        assert T == min(_lemma2_costs(sweep, M)) and J == _lemma2_costs(sweep, M)[T]


# ----------------------------------------------------------------------------- slow: the full searches


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_full_certificates_on_the_car(case):
    # T_max = 150 and fresh searches from T = 1 at every 10th step; the first hit is the fast
    # sweep's (a row does not depend on T_max under the cold rule).
    cert = certify.certify(car(case), 150, rule=COLD, every=10)
    assert cert.T_star == car_cold_sweep(case, T_MAX).T_star
    assert cert.bellman.passed, cert.bellman.message
    assert cert.clf.passed, cert.clf.message
    assert cert.hitting_time.passed, cert.hitting_time.message
    assert cert.m_convergence.passed, cert.m_convergence.message
