"""The tutorial (docs/tutorial.md) runs as written, and what its text states is true.

Its ```python blocks are executed in order in one namespace, with the compilation cache in a
temporary folder (``FREEHORIZON_CACHE_DIR``); each test below checks one statement of the
page against the objects the page built.
"""

from __future__ import annotations

import io
import re
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

TUTORIAL = Path(__file__).resolve().parent.parent / "docs" / "tutorial.md"
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def python_blocks(text: str) -> list[str]:
    """The ```python fenced blocks of a Markdown page, in order."""
    return BLOCK.findall(text)


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    """The tutorial's namespace after its blocks ran, and what they printed."""
    from freehorizon import cache

    folder = tmp_path_factory.mktemp("tutorial-cache")
    namespace: dict = {"__name__": "tutorial"}
    out = io.StringIO()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FREEHORIZON_CACHE_DIR", str(folder))
        try:
            with redirect_stdout(out):
                for i, block in enumerate(python_blocks(TUTORIAL.read_text())):
                    exec(compile(block, f"{TUTORIAL.name}, python block {i + 1}", "exec"), namespace)
        finally:
            cache.disable()
    namespace["_folder"], namespace["_stdout"] = folder, out.getvalue()
    return namespace


def test_blocks_found():
    # the page's code is what runs: a change in its fences must not silently run nothing
    assert len(python_blocks(TUTORIAL.read_text())) >= 8


def test_cache_keeps_programs_in_the_folder(page):
    assert page["cache_folder"] == str(page["_folder"])
    assert any(page["_folder"].iterdir()), "no compiled program was written to the cache folder"


def test_problem_has_the_stated_limits_and_hover(page):
    problem = page["problem"]
    np.testing.assert_array_equal(problem.u_min, [0.0, 0.0])
    np.testing.assert_array_equal(problem.u_max, [4.0, 4.0])
    # the running cost's target is an equilibrium: the hover thrust holds the hover
    # (an exact equilibrium: what is left is the rounding of thrust = m g over one step)
    np.testing.assert_allclose(problem.step(page["x_hover"], page["u_hover"]), page["x_hover"], atol=1e-12)


def test_lqr_terminal_cost_is_the_riccati_cost_to_go(page):
    lqr, problem = page["lqr"], page["problem"]
    assert np.abs(lqr.closed_loop_eigenvalues).max() < 1.0
    e = np.random.default_rng(0).normal(size=6)
    # (the same quadratic form in two evaluations: a few ulps)
    assert problem.phi(page["x_hover"] + e) == pytest.approx(e @ lqr.P @ e, rel=1e-12)
    # the DARE: P = Q + A'PA - (A'PB)(R + B'PB)^-1 (B'PA)
    A, B, Q, R, P = lqr.A, lqr.B, lqr.Q, lqr.R, lqr.P
    rhs = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    # (the DARE's residual at the solver's P: its round-off times the problem's condition)
    np.testing.assert_allclose(P, rhs, rtol=1e-9, atol=1e-12)


def test_first_hitting_time_as_stated(page):
    import freehorizon as fh

    res, problem, plan = page["res"], page["problem"], page["plan"]
    assert res.status is fh.HorizonStatus.REACHED
    assert res.T_star is not None and res.T_star < 30
    assert problem.phi(plan.xs[-1]) <= problem.M
    assert plan.xs.shape == (res.T_star + 1, 6) and plan.us.shape == (res.T_star, 2)
    # every shorter horizon missed Omega_M
    shorter = [row for row in res.table if row.T < res.T_star]
    assert [row.T for row in shorter] == list(range(1, res.T_star))
    assert all(row.phi_T > problem.M for row in shorter)
    # J^M = running costs + max(phi(x_T*), M)
    c, _ = problem.stage_costs(plan.xs, plan.us)
    # (stage costs recomputed from the plan and summed in another order)
    assert res.J_M == pytest.approx(c.sum() + max(problem.phi(plan.xs[-1]), problem.M), rel=1e-9)


def test_plan_respects_and_uses_the_limits(page):
    us = page["plan"].us
    assert us.min() >= 0.0 and us.max() <= 4.0
    assert np.isclose(us.max(), 4.0), "the text says a rotor is held at its 4 N limit"


def test_default_terminal_policy_is_the_lqr_policy(page):
    policy, same, lqr, res = page["policy"], page["same"], page["lqr"], page["res"]
    x = page["x_hover"] + 0.01 * np.arange(6)
    k = res.T_star + 3
    expected = np.clip(lqr.policy(x), 0.0, 4.0)
    # (the same affine map and clip, composed in another order: a few ulps)
    np.testing.assert_allclose(policy(x, k), expected, rtol=1e-12)
    np.testing.assert_allclose(same(x, k), expected, rtol=1e-12)


def test_car_has_no_lqr_and_brings_its_own_terminal_policy(page):
    assert "car:" in page["_stdout"]  # the block's except branch ran: lqr_terminal raised
    assert page["car"](1).terminal_policy is not None


def test_closed_loop_as_stated(page):
    traj, res, plan, problem = page["traj"], page["res"], page["plan"], page["problem"]
    T = res.T_star
    assert traj.status.name == "COMPLETED"
    # (the policy replays the plan: the simulator's steps equal the solver's up to round-off over T)
    np.testing.assert_allclose(traj.xs[: T + 1], plan.xs, atol=1e-9)
    assert traj.entry_time() == T
    assert traj.fraction_in_set_after(T) == 1.0
    assert np.all(traj.phi[T:] <= problem.M)
    # (phi <= M there: its rounding is below eps M)
    assert np.all(np.diff(traj.phi[T:]) <= 1e-15)  # phi keeps falling under the LQR policy
    assert np.abs(traj.xs[-1] - page["x_hover"]).max() < 1e-4
    assert traj.us.min() >= 0.0 and traj.us.max() <= 4.0


def test_another_start_compiles_nothing(page):
    assert page["other"].T_star is not None
    assert page["compile_count"]() - page["before"] == 0


def test_heuristic_phi_leaves_its_terminal_set(page):
    res_h, traj_h, heuristic = page["res_h"], page["traj_h"], page["heuristic"]
    assert res_h.T_star is not None
    assert traj_h.phi[res_h.T_star] <= heuristic.M
    assert traj_h.phi[res_h.T_star:].max() > 10 * heuristic.M  # "climbs well above M"
    assert np.abs(traj_h.xs[-1] - page["x_hover"]).max() < 1e-3  # "converges to hover anyway"
