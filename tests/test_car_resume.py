"""`solve car` resumes: a run stopped mid-search, called again on its checkpoint folder, gives the
result of a run that was never stopped (every row, T*, J^M and the plan, bit for bit).

The fast test stops the library call from its progress callback; the slow one kills the
command line process with SIGKILL and reruns it.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import freehorizon as fh
from freehorizon.experiments import car as car_experiment

REPO = Path(fh.__file__).resolve().parents[1]
CASE, T_MAX = 2, 20  # T* = 39 > 20: every horizon of both passes is solved and stored


class Stop(Exception):
    pass


def _stop_after(rows: int):
    def progress(event):
        if event.stage == "horizon" and event.done >= rows:
            raise Stop
    return progress


def _facts(exp) -> dict:
    return {"exact": [r.as_dict() for r in exp.exact.table], "grid": [r.as_dict() for r in exp.grid.table],
            "T_star": exp.exact.T_star, "J_M": exp.exact.J_M, "status": exp.exact.status,
            "T_star_grid": exp.T_star_grid, "J_ref": exp.reference.total_cost}


def test_a_stopped_run_resumes_from_its_checkpoint(tmp_path):
    fresh = car_experiment.run(CASE, T_max=T_MAX, checkpoint_dir=tmp_path / "fresh")
    with pytest.raises(Stop):
        car_experiment.run(CASE, T_max=T_MAX, checkpoint_dir=tmp_path / "stopped", progress=_stop_after(7))
    assert not (tmp_path / "stopped" / "grid").exists()  # stopped in the exact search
    solved = []
    resumed = car_experiment.run(CASE, T_max=T_MAX, checkpoint_dir=tmp_path / "stopped",
                                 progress=lambda e: solved.append(e.done) if e.stage == "horizon" else None)
    assert solved and min(solved) > 7, "the stored horizons were solved again"
    assert _facts(resumed) == _facts(fresh)
    assert np.array_equal(resumed.exact.solution.us, fresh.exact.solution.us)


def test_t_max_below_the_grid_step_is_refused_before_any_solve():
    with pytest.raises(ValueError, match="`T_max`"):
        car_experiment.run(CASE, T_max=9, progress=_stop_after(0))  # a solve would raise Stop


def _cli(out: Path, cache: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FREEHORIZON_CACHE_DIR": str(cache), "JAX_PLATFORMS": "cpu"}
    return subprocess.Popen([sys.executable, "-m", "freehorizon", "solve", "car", "--case", str(CASE), "--t-max", "40",
                             "--out", str(out), "--json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env,
                            text=True)


def _payload(proc: subprocess.Popen) -> dict:
    stdout, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0
    payload = json.loads(stdout)
    for key in ("seconds", "files"):
        payload.pop(key)
    return payload


@pytest.mark.slow
def test_a_killed_command_resumes_bit_for_bit(tmp_path):
    out, cache = tmp_path / "killed", tmp_path / "jax"
    proc = _cli(out, cache)
    stored = out / "checkpoint" / "exact"
    deadline = time.monotonic() + 600
    while len(list(stored.glob("us_*"))) < 5 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "result.json").exists(), "a killed run must not look complete"
    resumed = _payload(_cli(out, cache))
    fresh = _payload(_cli(tmp_path / "fresh", cache))
    # The consistency check compares the plans the process holds; a resumed run holds fewer (the
    # replayed horizons' plans stay on disk), so only its verdict, not its count, must agree.
    assert resumed.pop("check").split(" (")[0] == fresh.pop("check").split(" (")[0]
    assert resumed == fresh and resumed["T_star"] == 39  # the paper's T* of case 2 (Table I)
