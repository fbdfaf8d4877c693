"""docs/mujoco.md's "Your own model" runs as written, and its plan at T* is a KKT point.

The block builds a model that is not one of the registry's: a torque-limited planar 2-link arm
under gravity whose fingertip site must come within r = 3 cm of a target (phi = 0.5 S |p - p*|^2,
S = 2 M / r^2), motors kept in their ctrlrange by the box QP (``squash=False``), derivatives by
finite differences. Facts checked:

- the AC-OCP search is exact: T* is the first horizon whose plan ends in Omega_M (every row
  before it ends outside), and every horizon is CONVERGED under the stopping rule for
  finite-difference derivatives (``SweepConfig().options()``), as the page says;
- the plan at T* satisfies the KKT conditions of the box-limited FH-OCP, checked against central
  differences of the rollout cost g = dJ/du, independent of the solver's model: the projected
  gradient P(u - g) - u vanishes (relative to the gradient at the initial guess), i.e. g = 0 on
  free controls, g <= 0 on controls at their upper limit and g >= 0 at their lower one.
"""

from __future__ import annotations

import io
import re
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from twins import rollout_gradient  # noqa: E402

PAGE = Path(__file__).resolve().parent.parent / "docs" / "mujoco.md"
SECTION = "## Your own model"
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
H = 1e-6  # central-difference step of the KKT check


@pytest.fixture(scope="module")
def page():
    """The namespace after the section's python block ran, and what it printed."""
    text = PAGE.read_text()
    assert SECTION in text
    block = BLOCK.findall(text.split(SECTION, 1)[1].split("\n## ", 1)[0])
    assert len(block) == 1, "the section holds one python block"
    namespace: dict = {"__name__": "mujoco_page"}
    out = io.StringIO()
    with redirect_stdout(out):
        exec(compile(block[0], f"{PAGE.name}, {SECTION}", "exec"), namespace)
    namespace["_stdout"] = out.getvalue()
    return namespace


def test_the_page_prints_what_it_says(page):
    res = page["res"]
    assert page["_stdout"].split() == [str(res.T_star), str(round(res.J_M, 2)), res.status.name]
    assert (res.T_star, round(res.J_M, 1), res.status.name) == (29, 18.9, "REACHED")  # the comment in the block
    assert len(res.table) == 29 and all(r.status.name == "CONVERGED" for r in res.table)
    assert int(np.sum(res.solution.clamped)) == 48 and res.solution.us.size == 58
    np.testing.assert_array_equal(page["arm"].u_min, [-6.0, -3.0])  # the ctrlrange, as the box
    # (the step the page states, read from the model: a decimal to a few ulps; approx: 1e-6)
    assert page["arm"].dt == pytest.approx(0.02)


def test_first_hit_and_kkt_at_t_star(page):
    arm, res = page["arm"], page["res"]
    rows = {r.T: r for r in res.table}
    assert rows[res.T_star].phi_T <= arm.M
    assert all(r.phi_T > arm.M for r in res.table if r.T < res.T_star)  # the first hit
    us = np.asarray(res.solution.us)
    assert np.all(us >= arm.u_min) and np.all(us <= arm.u_max)
    g = rollout_gradient(arm, us, H)
    scale = np.abs(rollout_gradient(arm, arm.guess(res.T_star), H)).max()
    projected = np.clip(us - g, arm.u_min, arm.u_max) - us
    assert np.abs(projected).max() <= 1e-3 * scale
    at_upper, at_lower = us == arm.u_max, us == arm.u_min
    assert at_upper.any() and at_lower.any()  # the limits are active: the box QP is exercised
    assert np.all(g[at_upper] <= 1e-3 * scale) and np.all(g[at_lower] >= -1e-3 * scale)
