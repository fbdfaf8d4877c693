"""The box-limit benchmarks run on tiny sizes, and their peers solve the same bounded problems.

No timing is asserted (timings live in benchmarks/RESULTS.md). The peers (casadi, crocoddyl)
are optional: `pip install -e .[bench]`; without them these tests skip with that message.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

NEEDS = "not installed: `pip install -e .[bench]` (crocoddyl, casadi) to run the benchmarks"
SAME_COST = 1e-6  # the benchmarks' requirement: the same bounded optimum, relative


def test_box_ipopt_benchmark_runs(tmp_path):
    """Car T = 20 with |delta| <= 0.03 rad: the limit is active, both plans keep to it, and IPOPT
    started at freehorizon's solution stays at its cost (both minimize the same bounded problem)."""
    pytest.importorskip("casadi", reason=f"casadi {NEEDS}")
    from benchmarks import box_ipopt

    out = tmp_path / "RESULTS.md"
    res = box_ipopt.run(**box_ipopt.QUICK, append=True, results=out)
    assert res.casadi_missing is None
    fh_row, from_zero, from_fh = res.rows
    assert res.unbounded_max_abs_delta > res.steer_max  # active: the unbounded plan steers past it
    assert fh_row.max_abs_delta <= res.steer_max  # the forward pass clamps: exactly inside
    # (the clamp writes the limit itself: equal to the ulp of the table's arithmetic; approx: 1e-6)
    assert fh_row.max_abs_delta == pytest.approx(res.steer_max)  # and uses the limit
    # IPOPT relaxes every bound by bound_relax_factor * max(1, |bound|) (its default 1e-8).
    assert max(from_zero.max_abs_delta, from_fh.max_abs_delta) <= res.steer_max + 1e-8 * (1 + 1e-6)
    assert from_fh.rel_diff < SAME_COST
    assert res.ratio_same_guess > 0 and res.ratio_same_basin > 0
    text = out.read_text()
    assert "box iLQR vs CasADi + IPOPT" in text and "Machine:" in text and "Command:" in text


def test_box_crocoddyl_benchmark_runs(tmp_path):
    """Unicycle T = 20 with |v|, |w| <= 1 from both starts: crocoddyl BoxFDDP and BoxDDP reach
    freehorizon's cost, every plan keeps to the bounds, and the bounds bind."""
    pytest.importorskip("crocoddyl", reason=f"crocoddyl {NEEDS}")
    from benchmarks import box_crocoddyl

    out = tmp_path / "RESULTS.md"
    res = box_crocoddyl.run(**box_crocoddyl.QUICK, append=True, results=out)
    assert res.crocoddyl_missing is None
    assert set(res.ratios) == set(box_crocoddyl.STARTS)
    assert len(res.rows) == 3 * len(box_crocoddyl.STARTS)  # freehorizon, BoxFDDP, BoxDDP per start
    for row in res.rows:
        assert row.converged, row
        assert row.rel_diff < SAME_COST, row
        assert np.all(np.asarray(row.max_abs_u) <= np.asarray(res.u_max)), row
    turning = [r for r in res.rows if r.start.startswith("turning")]
    for row in turning:  # this start must turn: both bounds bind
        # (each solver's forward pass clamps to the box: a bound that binds is met to an ulp)
        np.testing.assert_allclose(row.max_abs_u, res.u_max, rtol=1e-12)
    assert "freehorizon box iLQR vs crocoddyl BoxFDDP" in out.read_text()


@pytest.mark.parametrize("module", ["box_ipopt", "box_crocoddyl"])
def test_quick_mode_appends_nothing(module, monkeypatch, tmp_path):
    """``--quick`` is a smoke run: the parser maps it to the tiny sizes and turns appending off."""
    import importlib

    bench = importlib.import_module(f"benchmarks.{module}")
    seen = {}
    monkeypatch.setattr(bench, "run", lambda T, **kw: seen.update(kw, T=T))
    bench.main(["--quick"])
    assert seen["T"] == bench.QUICK["T"] and seen["repeats"] == 1 and seen["append"] is False
    bench.main(["--repeats", "3"])
    assert seen["repeats"] == 3 and seen["append"] is True
