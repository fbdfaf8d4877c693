"""The benchmarks run on tiny sizes, and their peers state the same problems as ours.

No timing is asserted (timings live in benchmarks/RESULTS.md). The peers (crocoddyl, casadi)
are optional: `pip install -e .[bench]`; without them these tests skip with that message.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax.numpy as jnp  # noqa: E402

import freehorizon as fh  # noqa: E402
from freehorizon.systems import make  # noqa: E402
from freehorizon.systems import car as carmod  # noqa: E402

NEEDS = "not installed: `pip install -e .[bench]` (crocoddyl, casadi) to run the benchmarks"


def test_unicycle_is_crocoddyls_action_model():
    """f, c and phi equal crocoddyl's calc (running node and terminal node) at random points.

    Both evaluate the same few float64 operations, so they agree to round-off (1e-12 relative).
    """
    crocoddyl = pytest.importorskip("crocoddyl", reason=f"crocoddyl {NEEDS}")
    model = crocoddyl.ActionModelUnicycle()
    data = model.createData()
    problem = make("unicycle")
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, u = rng.normal(size=3), rng.normal(size=2)
        model.calc(data, x, u)
        np.testing.assert_allclose(np.asarray(problem.dynamics(jnp.asarray(x), jnp.asarray(u))), data.xnext, rtol=1e-12)
        np.testing.assert_allclose(float(problem.running_cost(jnp.asarray(x), jnp.asarray(u))), data.cost, rtol=1e-12)
        model.calc(data, x)
        np.testing.assert_allclose(float(problem.terminal_cost(jnp.asarray(x))), data.cost, rtol=1e-12)


def test_unicycle_validates_arguments():
    with pytest.raises(ValueError, match="cost_weights"):
        make("unicycle", cost_weights=(10.0, 0.0))
    with pytest.raises(ValueError, match="dt"):
        make("unicycle", dt=-0.1)


def test_ipopt_model_rolls_out_freehorizons_car():
    """CasADi's F (100 Euler substeps, unrolled) equals freehorizon's car step to round-off."""
    pytest.importorskip("casadi", reason=f"casadi {NEEDS}")
    from benchmarks.car_ipopt import IpoptCar

    T = 3
    nlp = IpoptCar(T, carmod.CASES[1])
    us = np.array([[0.5, 0.1], [-0.2, -0.05], [0.0, 0.2]])
    xs = [carmod.CASES[1]]
    for u in us:
        xs.append(np.asarray(carmod.car_dynamics(jnp.asarray(xs[-1]), jnp.asarray(u))))
    np.testing.assert_allclose(nlp.rollout(us), np.array(xs), rtol=1e-12, atol=1e-12)


def test_unicycle_benchmark_runs(tmp_path):
    pytest.importorskip("crocoddyl", reason=f"crocoddyl {NEEDS}")
    from benchmarks import unicycle

    out = tmp_path / "RESULTS.md"
    res = unicycle.run(5, repeats=1, warmup=0, profile=True, default_options_row=False, append=True, results=out)
    assert res.crocoddyl_missing is None
    # Same problem, same local optimum: the final costs agree (the benchmark's requirement).
    assert max(r.rel_diff for r in res.rows) < 1e-6
    text = out.read_text()
    assert "Unicycle T = 5" in text and "Machine:" in text and "Command:" in text


def test_car_ipopt_benchmark_runs(tmp_path):
    pytest.importorskip("casadi", reason=f"casadi {NEEDS}")
    from benchmarks import car_ipopt

    out = tmp_path / "RESULTS.md"
    res = car_ipopt.run(20, repeats=1, warmup=0, profile=False, append=True, results=out)
    assert res.casadi_missing is None
    # At T = 20 both reach the same optimum (cost 308.09...), and IPOPT started at freehorizon's
    # solution stays there: both minimize the same function (IPOPT tol 1e-10 -> 1e-6 is loose).
    assert max(r.rel_diff for r in res.rows) < 1e-6
    assert "CasADi + IPOPT" in out.read_text()


def test_acocp_benchmark_runs(tmp_path):
    pytest.importorskip("casadi", reason=f"casadi {NEEDS}")
    from benchmarks import acocp_vs_ipopt, car_ipopt

    out = tmp_path / "RESULTS.md"
    # TIGHT at capacity 20 is the program the car test above compiled: no second compile.
    res = acocp_vs_ipopt.run(20, repeats=1, brute_repeats=1, options=car_ipopt.TIGHT, append=True, results=out)
    assert len(res.rows) == 4  # default rule, authors' rule, brute force, IPOPT
    assert res.rows[0].T == res.rows[1].T == res.rows[2].T
    assert res.rows[2].horizons_solved == 20
    assert "Free final time" in out.read_text()


def test_horizon_search_benchmark_runs(tmp_path):
    """Tiny size: the benchmark's counts of warm and cold solves and their iterations are those of
    the searches it times, checked against the rows of the same searches run here.

    Under AUTHORS_RULE the first horizon T_min has no warm start (its solve is the cold start),
    every later horizon one warm solve, each restart horizon (a multiple of 10) one more solve from
    zero controls; a row keeps the cheaper one, so the cold solve's iterations come from solving it
    here when the warm solve won the row. Brute force is a cold solve of every T up to T_max.
    """
    from benchmarks import horizon_search

    t_max = 41
    out = horizon_search.main(["--case", "2", "--t-max", str(t_max), "--repeats", "1", "--no-append"],
                              results=tmp_path / "R.md")
    r = out[2]
    p = carmod.car(2)
    exact = fh.first_hitting_time(p, t_max, rule=horizon_search.EXACT_RULE)
    rows = exact.table
    restarts = [row for row in rows[1:] if horizon_search.EXACT_RULE.restarts_at(row.T)]
    cold = {row.T: fh.solve(p, row.T, capacity=t_max) for row in restarts}  # zero controls, the same program
    assert (r.warm_solves, r.cold_solves) == (len(rows) - 1, 1 + len(restarts))
    won_cold = [row for row in restarts if row.start == "cold"]
    assert r.cold_iterations == rows[0].iterations + sum(c.iterations for c in cold.values())
    warm_rows = sum(row.iterations for row in rows[1:] if row.start == "warm")
    if won_cold:  # the warm solve that lost such a row is not in the rows: at least one iteration each
        assert r.warm_iterations >= warm_rows + len(won_cold)
    else:
        assert r.warm_iterations == warm_rows
    # brute force: the first T whose cold solve ends in Omega_M, the same T* as the exact scan here
    first_cold = next(T for T in range(1, t_max + 1) if fh.solve(p, T, capacity=t_max).terminal_cost <= p.M)
    assert r.T_brute == first_cold and r.T_exact == exact.T_star
    assert 0 < r.warm_s + r.cold_s <= r.split_s  # the split's solves lie inside its run
    assert not (tmp_path / "R.md").exists()


@pytest.mark.slow  # a car search per rule on several starts: ~55 s of the CI budget
def test_local_optima_benchmark_runs(tmp_path):
    """Two random starts, no peer: the table reports the library's own searches, and its gaps are
    those of the per-start J^M it lists."""
    from benchmarks import local_optima

    res = local_optima.main(["--starts", "2", "--ipopt", "0", "--no-append"], results=tmp_path / "R.md")
    assert len(res.starts) == 2 and [r.rule for r in res.rules] == list(local_optima.RULES)
    # the authors' rule on the first start, searched here: the same T* and J^M (the search is deterministic)
    s = res.starts[0]
    own = fh.first_hitting_time(carmod.car(x0=np.array(s.x0)), local_optima.T_MAX, rule=local_optima.RULES["authors"])
    assert s.T_star["authors"] == own.T_star
    assert s.J_M["authors"] == (np.inf if own.J_M is None else own.J_M)
    for r in res.rules:  # each rule's share and largest gap follow from the listed J^M
        gaps = [s.J_M[r.rule] / min(s.J_M.values()) - 1 for s in res.starts]
        assert r.worse_share == np.mean([g > local_optima.GAP for g in gaps])
        reached = [g for g, s in zip(gaps, res.starts) if np.isfinite(s.J_M[r.rule])]
        assert r.worst_gap == pytest.approx(max(reached)) if reached else np.isnan(r.worst_gap)
        assert r.not_reached == sum(s.T_star[r.rule] is None for s in res.starts)
    assert res.ipopt == () and res.ipopt_share is None
    assert not (tmp_path / "R.md").exists()
