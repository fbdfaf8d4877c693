"""The resume contract, one test per clause, over every store of partial work.

The subjects: a JAX problem's sweep (``first_hitting_time`` with ``checkpoint_dir``: the car of
case 2), a MuJoCo system's sweep (the fish) and the batch store (``first_hitting_times`` with
``out``: chunks of car starts). For each:

- a run stopped (an exception out of its progress) after k stored units (rows, chunks) and
  called again equals an uninterrupted run, bit for bit, and solves only the units not stored;
- a run killed with SIGKILL in a child process, wherever it is (solving or writing), and called
  again equals an uninterrupted run, bit for bit, and leaves no temporary file;
- a folder holding the work of other settings is refused (a ValueError naming the argument and
  the word "other settings") before anything is solved, never replayed.

Each subject is a function of (folder, progress) so that the child can run it too. The solver is
deterministic, so any difference between a resumed and a fresh run is the store's.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import freehorizon as fh
from freehorizon.batch import first_hitting_times
from freehorizon.systems.car import car

ROOT = Path(__file__).resolve().parent.parent
CHILD_TIMEOUT_S = 240
FIELDS = ("T_star", "J_M", "phi_T_star", "status", "iterations")

# The car: T* = 39; the authors' rule (zero controls, warm chain) compiles one program.
CAR_T_MAX = 60
# The fish on a coarse grid with few iterations: every row a MuJoCo solve from its gait seed.
FISH_OPTIONS = fh.Options(max_iter=6)
# Chunks of car starts (the NaN one is INVALID) under the cheapest rule: no restarts, no reference.
STARTS = np.array([[8.0, 3.0, 0.0, 0.0], [12.0, 6.0, 0.5, 0.0], [9.0, 7.0, -0.3, 0.5], [np.nan, 0.0, 0.0, 0.0]])
BATCH_RULE = fh.Rule(starts=fh.ZERO_ONLY, system_starts=False, restart_every=0)


def _jax(folder, progress=None, *, M=0.1):
    return fh.first_hitting_time(car(2, M=M), CAR_T_MAX, rule=fh.AUTHORS_RULE, checkpoint_dir=folder,
                                 progress=progress)


def _mujoco(folder, progress=None, *, options=FISH_OPTIONS):
    from freehorizon.systems.fish import fish

    return fh.first_hitting_time(fish(1, threads=1), 30, rule=fh.Rule(grid_step=5), options=options,
                                 checkpoint_dir=folder, progress=progress)


def _batch(folder, progress=None, *, T_max=CAR_T_MAX):
    return first_hitting_times(car(x0=STARTS[0]), STARTS, T_max, rule=BATCH_RULE, chunk_size=2, out=folder,
                               progress=progress)


def _same_sweep(resumed: fh.HorizonResult, fresh: fh.HorizonResult) -> None:
    assert resumed.status is fresh.status and resumed.T_star == fresh.T_star and resumed.J_M == fresh.J_M
    assert [r.as_dict() for r in resumed.table] == [r.as_dict() for r in fresh.table]
    np.testing.assert_array_equal(resumed.solution.us, fresh.solution.us)
    np.testing.assert_array_equal(resumed.solution.xs, fresh.solution.xs)
    assert resumed.solution.total_cost == fresh.solution.total_cost


def _same_map(resumed, fresh) -> None:
    np.testing.assert_array_equal(resumed.x0s, fresh.x0s)
    for name in FIELDS:
        a, b = getattr(resumed, name), getattr(fresh, name)
        assert a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)


def _row(event) -> bool:
    return True  # a sweep reports each horizon after storing it


def _chunk(event) -> bool:
    return event.data is not None  # a batch reports a chunk (its index as data) after storing it


# name: (run, is an event one stored unit, the equality, other settings, the argument their refusal names)
SUBJECTS = {
    "jax": (_jax, _row, _same_sweep, dict(M=0.2), "checkpoint_dir"),
    "mujoco": (_mujoco, _row, _same_sweep, dict(options=fh.Options(max_iter=7)), "checkpoint_dir"),
    "batch": (_batch, _chunk, _same_map, dict(T_max=CAR_T_MAX + 1), "out"),
}
STOP_AFTER = {"jax": 7, "mujoco": 2, "batch": 1}  # units stored before the stop or the kill


def _params():
    return [pytest.param(name, id=name) for name in SUBJECTS]


_FRESH: dict = {}


def _fresh(name: str, tmp_path_factory) -> tuple[object, int]:
    """The uninterrupted run (in a folder of its own) and the units it stored."""
    if name not in _FRESH:
        if name == "mujoco":
            pytest.importorskip("mujoco")
            pytest.importorskip("dm_control")
        run, unit = SUBJECTS[name][:2]
        events = []
        result = run(tmp_path_factory.mktemp(f"fresh-{name}"), events.append)
        _FRESH[name] = (result, sum(map(unit, events)))
    return _FRESH[name]


class Stop(Exception):
    pass


@pytest.mark.parametrize("name", _params())
def test_a_stopped_run_resumed_equals_a_fresh_run_and_solves_only_the_rest(name, tmp_path, tmp_path_factory):
    run, unit, same = SUBJECTS[name][:3]
    fresh, units = _fresh(name, tmp_path_factory)
    k = STOP_AFTER[name]
    assert units > k, "the subject must store more units than the stop leaves"
    stored = []

    def stop(event):
        stored.append(unit(event))
        if sum(stored) >= k:
            raise Stop

    with pytest.raises(Stop):
        run(tmp_path, stop)
    events = []
    resumed = run(tmp_path, events.append)
    same(resumed, fresh)
    assert sum(map(unit, events)) == units - k  # the stored units are read back, not solved again
    events.clear()
    same(run(tmp_path, events.append), fresh)  # complete: every unit read back
    assert sum(map(unit, events)) == 0


# The child: argv = (subject, folder, tests folder); prints "stored" after each stored unit.
CHILD = r"""
import sys
import freehorizon as fh
fh.enable_compilation_cache()
sys.path.insert(0, sys.argv[3])
from test_resume import SUBJECTS
run, unit = SUBJECTS[sys.argv[1]][:2]
def progress(event):
    if unit(event):
        print("stored", flush=True)
run(sys.argv[2], progress)
print("finished", flush=True)
"""


def _killed_child(name: str, folder: Path, cache: Path, kill_at: int) -> None:
    """Run the subject in a child and SIGKILL it once it reports ``kill_at`` stored units (then it
    is solving or writing the next one)."""
    env = dict(os.environ, FREEHORIZON_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    err = folder.parent / f"{name}-child.err"
    with open(err, "w") as stderr:
        proc = subprocess.Popen([sys.executable, "-c", CHILD, name, str(folder), str(ROOT / "tests")],
                                stdout=subprocess.PIPE, stderr=stderr, text=True, cwd=ROOT, env=env)
        seen = 0
        try:
            for line in proc.stdout:
                seen += line.strip() == "stored"
                if seen >= kill_at:
                    os.kill(proc.pid, signal.SIGKILL)
                    break
        finally:
            if proc.poll() is None and seen < kill_at:
                proc.kill()
            rc = proc.wait(timeout=CHILD_TIMEOUT_S)
    assert seen >= kill_at and rc == -signal.SIGKILL, f"the child ended otherwise: {err.read_text()[-3000:]}"


@pytest.mark.parametrize("name", _params())
def test_a_killed_run_resumed_equals_a_fresh_run(name, tmp_path, tmp_path_factory):
    run, same = SUBJECTS[name][0], SUBJECTS[name][2]
    fresh, units = _fresh(name, tmp_path_factory)
    folder = tmp_path / "work"
    _killed_child(name, folder, tmp_path / "jax-cache", STOP_AFTER[name])
    resumed = run(folder)
    same(resumed, fresh)
    assert not list(folder.glob(".*.tmp"))  # a killed write's temporary file is removed at the resume


@pytest.mark.parametrize("name", _params())
def test_a_stored_result_of_other_settings_is_refused_before_any_solve(name, tmp_path, tmp_path_factory):
    run, unit, _, other, argument = SUBJECTS[name][:5]
    _fresh(name, tmp_path_factory)  # skips when the subject cannot run here

    def stop(event):
        if unit(event):
            raise Stop

    with pytest.raises(Stop):
        run(tmp_path, stop)  # one stored unit
    solved = []
    with pytest.raises(ValueError, match=rf"^`{argument}` .*other settings"):
        run(tmp_path, solved.append, **other)
    assert solved == []
