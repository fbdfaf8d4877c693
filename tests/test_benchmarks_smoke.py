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
    # (each solver stops by its own rule on the same optimum: 1e-6 relative is above what either
    # stopping rule leaves in J and far below what a different local optimum costs)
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
    """Tiny size: the benchmark's split of the exact search into warm and cold solves (its timing
    wrapper's bookkeeping) accounts for every row of the search's own table (the library's
    bookkeeping, a search run here): each row's kept solve is one of the split's solves of the
    start the row names, and every solve the table does not keep cost at least one iteration.
    Brute force and the exact scan agree with a scan of cold solves written out here.
    """
    from benchmarks import horizon_search

    t_max = 41
    out = horizon_search.main(["--case", "2", "--t-max", str(t_max), "--repeats", "1", "--no-append"],
                              results=tmp_path / "R.md")
    r = out[2]
    p = carmod.car(2)
    rows = fh.first_hitting_time(p, t_max, rule=horizon_search.EXACT_RULE).table  # deterministic: the same search
    # the wrapper calls a solve cold when it starts from zero controls: the restarts (the zero
    # start, the rule's only one) and the first horizon's warm solve, which has no plan to extend
    kind = ["cold"] + ["warm" if row.start == "warm" else "cold" for row in rows[1:]]
    for start, solves, iterations in (("warm", r.warm_solves, r.warm_iterations), ("cold", r.cold_solves, r.cold_iterations)):
        kept = [row for row, k in zip(rows, kind) if k == start]
        assert solves >= len(kept) and iterations >= sum(row.iterations for row in kept), start
    extra_solves = r.warm_solves + r.cold_solves - len(rows)
    assert r.exact_iterations == sum(row.iterations for row in rows)
    assert r.warm_iterations + r.cold_iterations - r.exact_iterations >= extra_solves >= 0
    # brute force: the first T whose cold solve ends in Omega_M, the same T* as the exact scan
    first_cold = next(T for T in range(1, t_max + 1) if fh.solve(p, T, capacity=t_max).terminal_cost <= p.M)
    assert r.T_brute == first_cold == r.T_exact == rows[-1].T
    assert 0 < r.warm_s + r.cold_s <= r.split_s  # the split's solves lie inside its run
    assert not (tmp_path / "R.md").exists()


def test_local_optima_summaries_of_hand_made_starts():
    """The per-rule summary of three starts whose J^M are written out, its shares and gaps worked
    by hand: best J^M 100, 50, 200; the authors' rule misses start B (inf)."""
    from benchmarks import local_optima
    from benchmarks.local_optima import StartResult

    names = list(local_optima.RULES)  # authors, zero+reference, all starts converged, default
    assert names == ["authors", "zero+reference", "all starts, converged", "default"]
    J = {"A": (100.0, 100.5, 100.0, 103.0), "B": (np.inf, 50.0, 50.0, 50.0), "C": (210.0, 200.0, 220.0, 200.0)}
    starts = [StartResult((0.0,), {n: (None if np.isinf(j) else 40) for n, j in zip(names, Js)},
                          dict(zip(names, Js)), {n: ("CHEAPER_FOUND" if key == "C" and n == "default" else "HIT")
                                                 for n in names}, dict(zip(names, (1.0, 2.0, 3.0, 4.0))))
              for key, Js in J.items()]
    rows = {r.rule: r for r in local_optima._summaries(starts)}
    # gaps (J^M / best - 1), by start A, B, C: authors 0, inf, .05; zero+reference .005, 0, 0;
    # all starts 0, 0, .1; default .03, 0, 0. worse: gap > GAP = 0.01.
    assert {n: rows[n].worse_share for n in names} == {names[0]: 2 / 3, names[1]: 0.0, names[2]: 1 / 3, names[3]: 1 / 3}
    # worst gaps over reached starts: decimal ratios, exact to a rounding of the division (1e-15)
    worst = {names[0]: 0.05, names[1]: 0.005, names[2]: 0.1, names[3]: 0.03}
    assert all(rows[n].worst_gap == pytest.approx(worst[n], abs=1e-15) for n in names)
    assert [rows[n].not_reached for n in names] == [1, 0, 0, 0]
    assert [rows[n].flagged for n in names] == [0, 0, 0, 1]
    assert [rows[n].time_ratio for n in names] == [1.0, 2.0, 3.0, 4.0]  # seconds / the authors' (3 s)


@pytest.mark.slow  # a car search per rule on several starts: ~55 s of the CI budget
def test_local_optima_benchmark_runs(tmp_path):
    """Two random starts, no peer: the table reports the library's own searches."""
    from benchmarks import local_optima

    res = local_optima.main(["--starts", "2", "--ipopt", "0", "--no-append"], results=tmp_path / "R.md")
    assert len(res.starts) == 2 and [r.rule for r in res.rules] == list(local_optima.RULES)
    # the authors' rule on the first start, searched here: the same T* and J^M (the search is deterministic)
    s = res.starts[0]
    own = fh.first_hitting_time(carmod.car(x0=np.array(s.x0)), local_optima.T_MAX, rule=local_optima.RULES["authors"])
    assert s.T_star["authors"] == own.T_star
    assert s.J_M["authors"] == (np.inf if own.J_M is None else own.J_M)
    assert res.ipopt == () and res.ipopt_share is None
    assert not (tmp_path / "R.md").exists()
