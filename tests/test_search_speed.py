"""The tolerance schedule of the warm chain (``Rule.loose_rtol``): the same T* and J^M as the
tight search, fewer iterations, and a checkpointed sweep under it replays bit for bit."""

import dataclasses
import json
import warnings

import numpy as np
import pytest

import freehorizon as fh
from freehorizon.horizon.checkpoint import CheckpointWarning
from freehorizon.horizon.rule import LOOSE_MARGIN
from freehorizon.systems.car import car

LOOSE = dataclasses.replace(fh.AUTHORS_RULE, loose_rtol=1e-6)
T_MAX = 50  # car case 2 hits at T* = 39 under the authors' rule


@pytest.mark.parametrize("value", [0.0, 1.0, -1e-3, float("nan"), "1e-6"])
def test_a_loose_rtol_outside_the_open_unit_interval_is_refused(value):
    with pytest.raises(ValueError, match="`loose_rtol`"):
        fh.Rule(loose_rtol=value)


def test_the_schedule_is_off_by_default_and_keeps_options_tight_where_it_is_off():
    options = fh.Options()
    assert fh.Rule().loose_rtol is None and fh.Rule().loose_options(options) is None
    loose = LOOSE.loose_options(options)
    assert loose.rtol == 1e-6 and loose.ddp_switch == 0.0
    assert dataclasses.replace(loose, rtol=options.rtol, ddp_switch=options.ddp_switch) == options


def test_the_schedule_gives_the_tight_search_s_t_star_and_j_m_with_fewer_iterations():
    problem = car(2)
    tight = fh.first_hitting_time(problem, T_MAX, rule=fh.AUTHORS_RULE)
    loose = fh.first_hitting_time(problem, T_MAX, rule=LOOSE)
    assert loose.status is tight.status is fh.HorizonStatus.REACHED
    assert loose.T_star == tight.T_star
    # the horizon at T* is solved tight in both (rtol 1e-12) from warm starts that differ by the
    # loose chain: the same optimum, its J to ~1e-12; 1e-9 leaves the branch's conditioning room
    assert loose.J_M == pytest.approx(tight.J_M, rel=1e-9, abs=0)
    assert loose.solution.status is fh.Status.CONVERGED
    # Every horizon near Omega_M (phi <= LOOSE_MARGIN M) is decided by a tight solve: the rows agree there.
    for a, b in zip(loose.table, tight.table):
        assert a.T == b.T
        if b.phi_T <= LOOSE_MARGIN * problem.M:
            # both tight solves of one horizon: phi_T is first order in the plan, which rtol = 1e-12
            # fixes to ~sqrt(1e-12)
            assert a.phi_T == pytest.approx(b.phi_T, rel=1e-6)
    assert sum(r.iterations for r in loose.table) < sum(r.iterations for r in tight.table)
    # Rows solved only to the loose tolerance say so, and lie far from Omega_M.
    marked = [r for r in loose.table if r.start == "warm-loose"]
    assert marked and all(r.phi_T > LOOSE_MARGIN * problem.M for r in marked)
    assert not any(r.start == "warm-loose" for r in tight.table)


def test_a_checkpointed_sweep_under_the_schedule_resumes_bit_for_bit(tmp_path):
    """A sweep cut after T = 30 (as if killed there) resumes from its stored loose rows, and a
    finished one replays its hit: both by re-solving the way the search solved them."""
    problem = car(2)
    fresh = fh.first_hitting_time(problem, T_MAX, rule=LOOSE)
    fh.first_hitting_time(problem, T_MAX, rule=LOOSE, checkpoint_dir=tmp_path)
    sweep = tmp_path / "sweep.json"
    saved = json.loads(sweep.read_text())
    saved["rows"] = saved["rows"][:30]
    sweep.write_text(json.dumps(saved))
    with warnings.catch_warnings():
        warnings.simplefilter("error", CheckpointWarning)  # a stored row that does not reproduce warns
        resumed = fh.first_hitting_time(problem, T_MAX, rule=LOOSE, checkpoint_dir=tmp_path)
        replayed = fh.first_hitting_time(problem, T_MAX, rule=LOOSE, checkpoint_dir=tmp_path)  # re-solves the hit
    for res in (resumed, replayed):
        assert res.T_star == fresh.T_star and res.J_M == fresh.J_M
        assert [r.as_dict() for r in res.table] == [r.as_dict() for r in fresh.table]
        np.testing.assert_array_equal(res.solution.us, fresh.solution.us)


class _LooseProbe:
    """A car for ``first_hitting_time`` that also solves every loose warm solve's plan on to the
    search's tight options and records (T, phi loose, phi tight)."""

    def __init__(self, problem, loose_rtol):
        self.problem, self.loose_rtol, self.records = problem, loose_rtol, []

    def __getattr__(self, name):
        return getattr(self.problem, name)

    def solve(self, T, us_init=None, *, options=None, capacity=None, x0=None, extends=None):
        sol = self.problem.solve(T, us_init, options=options, capacity=capacity, x0=x0, extends=extends)
        if options is not None and options.rtol == self.loose_rtol and sol.status is not fh.Status.NON_FINITE:
            tight = self.problem.solve(T, sol.us, options=fh.Options(), capacity=capacity)
            self.records.append((T, sol.terminal_cost, tight.terminal_cost))
        return sol


@pytest.mark.slow  # 20 car starts, each searched twice and every loose plan solved on: ~2 min
def test_on_random_car_starts_the_schedule_keeps_t_star_and_j_m_and_phi_moves_far_less_than_its_margin():
    """The exactness argument of ``Rule.loose_rtol``, measured: a plan kept at the loose tolerance
    ends at phi > LOOSE_MARGIN M, so a hit is missed only if converging it moved phi by more than
    phi - M (>= M); on these starts the move is a small fraction of that margin."""
    rng = np.random.default_rng(18)
    lo, hi = np.array([0.0, -10.0, -np.pi, -2.0]), np.array([20.0, 15.0, np.pi, 2.0])
    worst = 0.0
    for x0 in rng.uniform(lo, hi, size=(20, 4)):
        problem = car(x0=x0)
        tight = fh.first_hitting_time(problem, 100, rule=fh.AUTHORS_RULE)
        probe = _LooseProbe(problem, LOOSE.loose_rtol)
        loose = fh.first_hitting_time(probe, 100, rule=LOOSE)
        assert loose.T_star == tight.T_star, x0
        if tight.J_M is not None:
            # as in test_the_schedule_gives_the_tight_search_s_t_star_and_j_m_with_fewer_iterations
            assert loose.J_M == pytest.approx(tight.J_M, rel=1e-9, abs=0), x0
        kept = [(T, a, b) for T, a, b in probe.records if a > LOOSE_MARGIN * problem.M]
        worst = max([worst] + [abs(a - b) / (a - problem.M) for _, a, b in kept])
    assert worst < 0.1  # phi moved by under a tenth of its margin above M wherever a plan was kept loose


def test_checkpoints_key_on_the_schedule_only_when_it_is_on(tmp_path):
    """A sweep stored without the schedule resumes under a rule that leaves it off (the key omits
    an unset loose_rtol, so folders written before the field existed stay valid); one with it on
    is another rule and is refused."""
    assert "loose_rtol" not in fh.AUTHORS_RULE.key() and LOOSE.key()["loose_rtol"] == 1e-6
    problem = car(2)
    fh.first_hitting_time(problem, 20, rule=fh.AUTHORS_RULE, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match="`checkpoint_dir`"):
        fh.first_hitting_time(problem, 20, rule=LOOSE, checkpoint_dir=tmp_path)
