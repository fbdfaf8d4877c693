"""`solve car`'s grid sweep: where it stops, its progress, Ctrl-C and resume; the car figures.

The sweep runs to ``grid_to`` (default 2 T* rounded up to the grid, at most T_max), reports one
"grid sweep" event per solved horizon, and a KeyboardInterrupt out of it leaves a checkpoint
that a rerun resumes to the result of a run never stopped. The figures: the total cost has a
linear panel of the gap to the reference with J^M at T* on it; the plan and the reference are
drawn differently; the path's title says T* only when Omega_M was reached.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from freehorizon.experiments import car as car_experiment
from freehorizon.experiments.car import GRID_STAGE, default_grid_to
from freehorizon.report.plots import car as car_plots

CASE, T_MAX = 2, 20  # T* = 39 > 20: the exact search tries every horizon; the grid sweep T = 10, 20


def test_default_grid_to_is_twice_t_star_on_the_grid_within_t_max():
    assert default_grid_to(77, 150, 10) == 150  # case 1: 160 cut to T_max, the paper's sweep
    assert default_grid_to(77, 5000, 10) == 160  # a large T_max costs nothing past 2 T*
    assert default_grid_to(39, 150, 10) == 80  # case 2: the grid hit (40) and as much again
    assert default_grid_to(3, 150, 10) == 10  # at least the grid's first horizon
    assert default_grid_to(None, 150, 10) == 150  # no T*: the whole range, as the exact search


def test_grid_to_outside_the_search_is_refused_before_any_solve():
    def solves(event):
        raise AssertionError("nothing may be solved")

    for bad in (5, T_MAX + 10):
        with pytest.raises(ValueError, match="`grid_to`"):
            car_experiment.run(CASE, T_max=T_MAX, grid_to=bad, progress=solves)
    with pytest.raises(ValueError, match="`x0`"):
        car_experiment.run(CASE, x0=[1.0, 2.0, np.nan, 0.0], progress=solves)


def _facts(exp) -> dict:
    return {"exact": [r.as_dict() for r in exp.exact.table], "grid": [r.as_dict() for r in exp.grid.table],
            "T_star": exp.exact.T_star, "T_star_grid": exp.T_star_grid, "grid_to": exp.grid_to}


def test_grid_sweep_is_visible_cancellable_and_resumes(tmp_path):
    events = []
    fresh = car_experiment.run(CASE, T_max=T_MAX, checkpoint_dir=tmp_path / "fresh", progress=events.append)
    grid = [e for e in events if e.stage == GRID_STAGE]
    assert [e.done for e in grid] == [0, 1, 2] and {e.total for e in grid} == {2}  # one step per horizon
    assert [r.T for r in fresh.grid.table] == [10, 20] and fresh.grid_to == T_MAX  # no T*: to T_max

    def interrupt(event):  # Ctrl-C after the grid's first horizon
        if event.stage == GRID_STAGE and event.done >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        car_experiment.run(CASE, T_max=T_MAX, checkpoint_dir=tmp_path / "stopped", progress=interrupt)
    resumed_events = []
    resumed = car_experiment.run(CASE, T_max=T_MAX, checkpoint_dir=tmp_path / "stopped",
                                 progress=resumed_events.append)
    assert _facts(resumed) == _facts(fresh)
    # Cut: a shorter grid_to replays the stored horizons up to it.
    cut = car_experiment.run(CASE, T_max=T_MAX, grid_to=10, checkpoint_dir=tmp_path / "stopped")
    assert [r.as_dict() for r in cut.grid.table] == [fresh.grid.table[0].as_dict()] and cut.grid_to == 10


def _rows(Ts, J):
    return [types.SimpleNamespace(T=T, J_T=J(T), phi_T=1.0 / T) for T in Ts]


def test_total_cost_figure_shows_the_gap_to_the_reference_on_a_linear_axis():
    J_ref = 250.0
    rows = _rows(range(1, 60), lambda T: J_ref * (1.0 + 50.0 / T**2))
    fig = car_plots.cost_vs_T(rows, [], J_ref, T_star=40, J_M=J_ref * 1.02)
    overview, gap = fig.axes
    assert overview.get_yscale() == "log" and gap.get_yscale() == "linear"
    star = [line for line in gap.get_lines() if line.get_marker() == "*"][0]
    # the plotted percentage is computed from the written costs: equal up to their rounding (approx: 1e-6)
    assert star.get_xdata()[0] == 40 and star.get_ydata()[0] == pytest.approx(2.0)  # J^M / J_ref - 1 in %
    drawn = [line for line in gap.get_lines() if line.get_marker() == "."][0]
    # Only rows within 2 J_ref are drawn, in percent of the reference.
    assert min(drawn.get_xdata()) == 8 and max(drawn.get_ydata()) <= 100.0


def test_plan_and_reference_are_drawn_apart():
    xs = np.column_stack([np.linspace(0, 10, 31), np.linspace(0, 5, 31), np.zeros(31), np.zeros(31)])
    fig = car_plots.car_path(xs, xs.copy())
    ax = fig.axes[0]
    by_label = {line.get_label().split(" (")[0]: line for line in ax.get_lines()}
    plan, reference = by_label["AC-OCP plan"], by_label["reference"]
    assert plan.get_linestyle() != reference.get_linestyle() and plan.get_color() != reference.get_color()
    assert plan.get_marker() not in (None, "None", "")  # markers along the plan
    assert "plan's end x_T" in by_label


def test_path_title_says_t_star_only_when_reached(tmp_path, monkeypatch):
    titles = []
    monkeypatch.setattr(car_plots, "car_path", lambda *a, title="", **k: titles.append(title))
    xs = np.zeros((11, 4))
    for T_star in (None, 10):
        exact = types.SimpleNamespace(T_star=T_star, J_M=None if T_star is None else 1.0, M=0.1, T_max=10,
                                      table=_rows(range(1, 11), lambda T: 10.0), solution=types.SimpleNamespace(xs=xs))
        exp = types.SimpleNamespace(exact=exact, grid=types.SimpleNamespace(table=[]), label="case 2",
                                    reference=types.SimpleNamespace(total_cost=5.0, xs=xs))
        car_plots.save_figures(exp, tmp_path)
    assert titles == ["Car case 2: Omega_M not reached by T = 10", "Car case 2: path (T* = 10)"]
