"""The paper's theory as measured facts: D-ACOCP's discount, LQR terminal ingredients, certificates.

Known answers: a numpy discounted Riccati twin (``twins.riccati``, written from the textbook
recursion, not from the solver), the DARE (scipy), the PBH test, the Bellman equation of AC-OCP.
All random problems are seeded.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import freehorizon as fh
from freehorizon import certify, lqr
from freehorizon.systems.car import car
from twins import perturbed, random_lq, riccati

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
    np.testing.assert_allclose(ing.P, P_ref, rtol=1e-10, atol=1e-12)
    assert np.all(np.abs(ing.closed_loop_eigenvalues) * np.sqrt(beta) < 1)
    lqr_problem = ing.apply(problem)
    J_inf = x0 @ ing.P @ x0
    for T in (1, 2, 5, 13, 30):
        sol = fh.solve(lqr_problem, T, capacity=30)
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
    assert np.all(np.abs(ing.closed_loop_eigenvalues) < 1)
    rng = np.random.default_rng(0)
    e = 1e-3 * rng.normal(size=problem.state_dim)
    x = ing.x_goal + e
    costs = fh.simulate(problem, ing.policy, 400, x0=x, jit=True).c
    phi = problem.phi(x)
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


# ----------------------------------------------------------------------------- certificates on the car

# The fast tests search a window of horizons: T* from T_min = T*_known - 7 (cold rule: every T from
# zero controls; the first hits 77 and 39 were measured with the full cold search from T = 1,
# docs/theory.md), and every fresh search from T* - k - 1 - 3. The full searches run in the slow tests
# and in `freehorizon certify car`.
T_MAX = 90
WINDOW = 3


@pytest.fixture(scope="module", params=[(1, 70, 77), (2, 32, 39)], ids=["case1", "case2"])
def car_plan(request):
    case, T_min, T_expected = request.param
    problem = car(case)
    result = fh.first_hitting_time(problem, T_MAX, rule=fh.Rule(warm="cold", T_min=T_min))
    assert result.T_star == T_expected
    steps = (0, T_expected // 4, T_expected // 2, 3 * T_expected // 4, T_expected - 2)
    samples = certify.fresh_values(problem, result, steps=steps, T_max=T_MAX, rule=fh.Rule(warm="cold"),
                                   window=WINDOW)
    return problem, result, samples


def test_bellman_and_clf_certificates_pass_on_the_car(car_plan):
    problem, result, samples = car_plan
    bell = certify.bellman_certificate(problem, result, samples=samples)
    assert bell.passed, bell.message
    assert bell.max_relative < 1e-6
    # The fresh search from xs[k+1] finds the plan's own remaining horizon (principle of optimality).
    assert bell.fresh_T_star == tuple(result.T_star - k - 1 for k in samples.steps)
    clf = certify.clf_certificate(problem, result, samples=samples)
    assert clf.passed, clf.message
    assert all(d > 0 for d in clf.decrease)


def test_certificates_fail_on_a_perturbed_plan(car_plan):
    # A wrong first control: the plan's tail is no longer optimal from the new x_1, so the plan's
    # value V_0 exceeds the Bellman backup c_0 + J^M(x_1) by far more than the tolerance.
    problem, result, _ = car_plan
    bad = perturbed(result, problem, [0.2, 0.02])
    bell = certify.bellman_certificate(problem, bad, steps=(0,), T_max=T_MAX, rule=fh.Rule(warm="cold"),
                                       window=WINDOW)
    assert not bell.passed
    assert bell.residual[0] > 1e-3 * bell.V[0]


def test_hitting_time_certificate_on_case2():
    # Lemma 2 under the cold rule on T = 32..60: the first hit T* = 39 is the cheapest feasible T
    # (docs/theory.md lists the margins).
    rep = certify.hitting_time_certificate(car(2), T_MAX, rule=fh.Rule(warm="cold", T_min=32))
    assert rep.T_star == 39 and rep.passed, rep.message
    assert abs(rep.J_star - 4.805) < 1e-3


def test_hitting_time_certificate_reports_a_failure():
    # A rule under which a later horizon is cheaper must be reported as a failure: M large enough
    # that the first hit is on the expensive early part of the case-1 sweep (T = 24, phi = 9.4,
    # J^M = 300.9) while later feasible horizons cost down to about 297.2 (running 287.2 + M).
    rep = certify.hitting_time_certificate(car(1, M=10.0), 90, rule=fh.Rule(warm="cold", T_min=20))
    assert rep.T_star == 24
    assert not rep.passed and rep.J_best < rep.J_star - 1


def test_m_convergence_report_on_case2():
    # Theorem 1 on case 2: J^M(x0) approaches the horizon-500 reference as M decreases; at
    # M = 1e-3 the gap is 5.8e-3 relative, inside the report's default rtol = 1e-2 (it plateaus
    # there: docs/theory.md explains why and that this disagrees with Theorem 1's limit). Fast test: the cold sweep starts at
    # T = 32 (below the measured first hit 39 of the largest M; under the cold rule T*(M) only grows
    # as M shrinks, so the window loses no hit); the full sweep from T = 1 is the slow test.
    problem = car(2)
    sweep = fh.first_hitting_time(problem, T_MAX, rule=fh.Rule(warm="cold", T_min=32), stop_at_hit=False)
    rep = certify.m_convergence(problem, (0.1, 0.01, 0.001), T_max=T_MAX, T_ref=500, sweep=sweep)
    assert rep.passed, rep.message
    assert rep.T_star[0] == 39
    assert list(rep.T_star) == sorted(rep.T_star)  # T*(M) is monotone in M under the cold rule


# ----------------------------------------------------------------------------- slow: the full searches


@pytest.mark.slow
@pytest.mark.parametrize("case,T_expected", [(1, 77), (2, 39)])
def test_full_certificates_on_the_car(case, T_expected):
    cert = certify.certify(car(case), 150, rule=fh.Rule(warm="cold"), every=10)
    assert cert.T_star == T_expected
    assert cert.bellman.passed, cert.bellman.message
    assert cert.clf.passed, cert.clf.message
    assert cert.hitting_time.passed, cert.hitting_time.message
    assert cert.m_convergence.passed, cert.m_convergence.message
