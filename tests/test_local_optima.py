"""Local optima of the search: the starts of a Rule, and the consistency check after a search.

The start ``BAD`` was found by benchmarks/local_optima.py (seeded random starts of the car): from
it, the cold start alone lands on a branch with J^M about 50 % above the one a hard steer reaches,
and that branch enters Omega_M 12 steps later.
"""

import dataclasses

import numpy as np
import pytest

import freehorizon as fh
from freehorizon.horizon.check import consistency_check
from freehorizon.horizon.search import Candidate
from freehorizon.systems.car import CORNER_STARTS, car

BAD = np.array([16.65, 0.94, 2.73, -2.56])  # behind the target, facing away from it, reversing
ZERO_ONLY = fh.AUTHORS_RULE


@pytest.fixture(scope="module")
def bad_searches():
    problem = car(x0=BAD)
    return problem, fh.first_hitting_time(problem, 150, rule=ZERO_ONLY), fh.first_hitting_time(problem, 150)


def test_default_rule_finds_the_cheaper_branch(bad_searches):
    problem, zero, default = bad_searches
    assert zero.status is fh.HorizonStatus.REACHED and default.status is fh.HorizonStatus.REACHED
    assert default.J_M < 0.75 * zero.J_M  # a different branch, not round-off
    assert default.T_star < zero.T_star
    # the answer is a genuine hit of the rule: its plan ends in Omega_M, and J^M is its AC-OCP cost
    sol = default.solution
    assert sol.terminal_cost <= problem.M
    # the same two-term sum computed twice: an ulp
    assert default.J_M == pytest.approx(sol.running_cost + max(sol.terminal_cost, problem.M), rel=1e-12)
    # the branch came from one of the car's own starts, at a restart horizon
    labels = {row.start for row in default.table}
    assert labels & {s.label for s in CORNER_STARTS}


def test_zero_only_rule_is_the_authors_rule_bit_for_bit():
    """AUTHORS_RULE solves what the warm chain plus cold restarts solve."""
    problem = car(2)
    res = fh.first_hitting_time(problem, 60, rule=ZERO_ONLY)
    assert res.T_star == 39
    assert {row.start for row in res.table} <= {"warm", "cold"}
    restarts = [row.T for row in res.table if row.start == "cold"]
    assert all(T % 10 == 0 for T in restarts)


def test_check_flags_a_planted_cheaper_plan(bad_searches):
    problem, zero, default = bad_searches
    planted = default.solution  # a plan of the cheaper branch, passed as the "reference"
    res = fh.first_hitting_time(problem, 150, rule=ZERO_ONLY, reference=planted)
    assert res.T_star == zero.T_star and res.J_M == zero.J_M  # the rule's answer is unchanged ...
    assert res.status is fh.HorizonStatus.CHEAPER_FOUND  # ... and reported as beaten
    best = res.check.cheaper[0]
    assert best.source == "reference" and best.T <= planted.T
    assert best.cost < 0.75 * zero.J_M
    assert "cheaper" in res.status.message and str(best.T) in res.check.message
    # with adopt_cheaper the plan is re-solved and returned
    adopted = fh.first_hitting_time(problem, 150, rule=dataclasses.replace(ZERO_ONLY, adopt_cheaper=True),
                                    reference=planted)
    assert adopted.status is fh.HorizonStatus.REACHED and adopted.check.adopted is not None
    assert adopted.T_star == best.T and adopted.J_M <= best.cost * (1 + 1e-9)
    assert adopted.solution.terminal_cost <= problem.M


def test_check_counts_only_plans_in_omega_cheaper_by_rtol():
    problem = car(1)
    J_M, T_star = 100.0, 50
    M = problem.M

    def cand(T, running, phi):
        return Candidate(T, running, phi, running + phi, "x", True, np.zeros((T, 2)))

    seen = [cand(50, 99.0, 0.05),  # the answer's own horizon: never counted
            cand(40, 98.0, 0.05),  # in Omega_M, 1.9 % cheaper: counted
            cand(41, 99.5, 0.05),  # in Omega_M, 0.4 % cheaper: below rtol
            cand(30, 10.0, 5.0)]  # far cheaper but outside Omega_M
    check = consistency_check(problem, J_M, T_star, (), seen, (), T_max=150, rtol=0.01)
    assert [p.T for p in check.cheaper] == [40]
    # one addition: exact to an ulp (approx: 1e-6)
    assert check.cheaper[0].cost == pytest.approx(98.0 + M)
    assert check.compared == 4
    none = consistency_check(problem, None, None, (), seen[1:2], (), T_max=150)
    assert none.cheaper and none.cheaper[0].T == 40  # any plan in Omega_M beats "not reached"


def test_reference_cut_costs_match_the_plan():
    """The check's cut of a reference at T costs what the plan's first T stages cost."""
    problem = car(1)
    ref = fh.reference_solve(problem, 200)
    c, phi = problem.stage_costs(ref.xs, ref.us)
    # 200 positive stage costs summed in another order: <= 200 eps
    assert c.sum() == pytest.approx(ref.running_cost, rel=1e-12)
    assert phi[-1] == pytest.approx(problem.phi(ref.xs[-1]), rel=1e-12)
    T = 120
    cut = fh.solve(problem, T, ref.us[:T], options=fh.Options(max_iter=1))  # the cut, rolled out
    # the same controls rolled out by another program: the states' round-off over 120 car steps
    assert cut.trace[0].cost == pytest.approx(c[:T].sum() + phi[T], rel=1e-10)


def test_starts_are_deterministic_values():
    problem = car(1)
    r = fh.RandomStart(scale=(1.0, 0.1), seed=3)
    long, short = r.controls(problem, 30, None), r.controls(problem, 12, None)
    np.testing.assert_array_equal(long[:12], short)  # horizon T gets the first T rows of one draw
    np.testing.assert_array_equal(r.controls(problem, 30, None), long)
    corners = fh.corner_starts((2.0, 0.5), 10)
    assert len(corners) == 4 and len({s.label for s in corners}) == 4
    assert {s.u for s in corners} == {(2.0, 0.5), (2.0, -0.5), (-2.0, 0.5), (-2.0, -0.5)}
    us = corners[0].controls(problem, 15, None)
    assert (us[:10] == corners[0].u).all() and (us[10:] == 0).all()


def test_rule_validates_its_starts():
    with pytest.raises(ValueError, match="`starts`"):
        fh.Rule(starts=())
    with pytest.raises(ValueError, match="`starts`"):
        fh.Rule(starts=("zero",))
    with pytest.raises(ValueError, match="`check_rtol`"):
        fh.Rule(check_rtol=1.5)
    with pytest.raises(ValueError, match="`u`"):
        fh.ConstantStart((1.0, 2.0, 3.0), 5).controls(car(1), 10, None)


def test_checkpoint_refuses_other_starts(tmp_path):
    problem = car(2)
    fh.first_hitting_time(problem, 12, rule=ZERO_ONLY, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match="`checkpoint_dir`"):
        fh.first_hitting_time(problem, 12, rule=dataclasses.replace(ZERO_ONLY, system_starts=True),
                              checkpoint_dir=tmp_path)


def test_closed_loop_uses_the_same_rule(bad_searches):
    """MPC with the rule's starts leaves the bad start on the cheaper branch the search found;
    a re-solving Policy built from the search re-solves under the search's own rule."""
    problem, zero, default = bad_searches
    plain = fh.run_mpc(problem, 60, 60)
    ruled = fh.run_mpc(problem, 60, 60, rule=fh.Rule(starts=fh.ZERO_ONLY))  # cold start + the car's corners
    assert ruled.steps[0].predicted_cost < 0.9 * plain.steps[0].predicted_cost
    assert ruled.trajectory.cost_to(60) < plain.trajectory.cost_to(60)
    policy = fh.Policy.from_horizon(problem, default, resolve=fh.policy.Resolve(drift_tol=1e-9, T_max=150,
                                                                               max_resolves=1))
    assert policy.rule == default.rule
