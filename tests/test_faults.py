"""Faults: a sweep killed with SIGKILL at random points resumes to the uninterrupted result, bit for bit.

A child process runs ``first_hitting_time(system, T_max, checkpoint_dir=folder)`` and prints the
search's progress count after each solved horizon (the search reports a horizon after storing
it, so the count is the number of rows in the folder). The parent sends SIGKILL once the count
reaches k, after a short seeded delay so that the kill lands inside the next solve or its
write; k runs over kill points drawn by a seeded RNG from the stored-row count of the sweep.
Each kill resumes the folder of the kill before. The last resume runs here and is compared with
an uninterrupted run of the same call: T*, J^M, the status, every row and the plan's controls
and states are identical (the solver is deterministic, so any difference is the checkpoint's).

The checkpoints are read only through the public API (the HorizonResult), never their files.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import freehorizon as fh
from freehorizon._files import WriteError
from freehorizon.systems.car import car
from freehorizon.systems.fish import fish

ROOT = Path(__file__).resolve().parent.parent
CHILD_TIMEOUT_S = 240

# The child: argv = (sweep name, checkpoint folder, tests folder); prints the count after each row.
CHILD = r"""
import sys
import freehorizon as fh
fh.enable_compilation_cache()
sys.path.insert(0, sys.argv[3])
from test_faults import SWEEPS
system, T_max, kwargs = SWEEPS[sys.argv[1]]()
def progress(event):
    print(event.done, flush=True)
fh.first_hitting_time(system, T_max, checkpoint_dir=sys.argv[2], progress=progress, **kwargs)
print("finished", flush=True)
"""

FISH_OPTIONS = fh.Options(max_iter=6)


def _car_sweep():
    # T* = 39; the authors' rule (zero controls, warm chain) compiles one program
    return car(2), 60, dict(rule=fh.AUTHORS_RULE)


def _car_default_rule_sweep():
    return car(2), 60, {}  # the default rule: restarts, screened starts, the reference, the check


def _fish_sweep():
    # the fish on a coarse grid with few iterations: every row is a MuJoCo solve from its gait seed
    return fish(1, threads=1), 30, dict(rule=fh.Rule(grid_step=5), options=FISH_OPTIONS)


SWEEPS = {"car": _car_sweep, "car-default-rule": _car_default_rule_sweep, "fish": _fish_sweep}


def _run_child(name: str, folder: Path, cache: Path, kill_at: int | None, delay: float) -> str:
    """Run the sweep in a child; SIGKILL it ``delay`` s after it reports ``kill_at`` stored rows.
    Returns how it ended: "killed" or "finished"."""
    env = dict(os.environ, FREEHORIZON_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    err = folder.parent / f"{name}-child.err"
    with open(err, "w") as stderr:
        proc = subprocess.Popen([sys.executable, "-c", CHILD, name, str(folder), str(ROOT / "tests")],
                                stdout=subprocess.PIPE, stderr=stderr, text=True, cwd=ROOT, env=env)
        deadline = time.monotonic() + CHILD_TIMEOUT_S
        ended = None
        try:
            for line in proc.stdout:
                if line.strip() == "finished":
                    ended = "finished"
                    break
                if kill_at is not None and int(line) >= kill_at:
                    time.sleep(delay)
                    os.kill(proc.pid, signal.SIGKILL)
                    ended = "killed"
                    break
                if time.monotonic() > deadline:
                    break
        finally:
            if proc.poll() is None and ended != "finished":
                proc.kill()
            proc.wait(timeout=60)
    assert ended is not None, f"the child neither reached row {kill_at} nor finished: {err.read_text()[-3000:]}"
    if ended == "killed":
        assert proc.returncode == -signal.SIGKILL
    return ended


def _assert_identical(resumed: fh.HorizonResult, full: fh.HorizonResult) -> None:
    assert resumed.status is full.status
    assert resumed.T_star == full.T_star
    assert resumed.J_M == full.J_M
    assert [r.as_dict() for r in resumed.table] == [r.as_dict() for r in full.table]
    np.testing.assert_array_equal(resumed.solution.us, full.solution.us)
    np.testing.assert_array_equal(resumed.solution.xs, full.solution.xs)
    assert resumed.solution.total_cost == full.solution.total_cost


def _kill_and_resume(name: str, tmp_path: Path, seed: int, kills: int) -> None:
    system, T_max, kwargs = SWEEPS[name]()
    full = fh.first_hitting_time(system, T_max, **kwargs)
    rows = len(full.table)
    assert rows >= kills + 1
    rng = np.random.default_rng(seed)
    kill_points = np.sort(rng.choice(np.arange(1, rows), size=kills, replace=False))
    folder, cache = tmp_path / "sweep", tmp_path / "jax-cache"
    for k in kill_points:
        # a delay below one row's solve: the kill falls inside solving or writing row k + 1
        ended = _run_child(name, folder, cache, int(k), float(rng.uniform(0.0, 0.05)))
        assert ended == "killed" or k >= rows - 1, (k, ended)
    resumed = fh.first_hitting_time(system, T_max, checkpoint_dir=folder, **kwargs)
    _assert_identical(resumed, full)
    # and once complete, a rerun replays every row (no solve: the progress reports nothing)
    events = []
    again = fh.first_hitting_time(system, T_max, checkpoint_dir=folder, progress=events.append, **kwargs)
    _assert_identical(again, full)
    assert events == []


@pytest.mark.slow
def test_car_sweep_under_the_default_rule_killed_many_times_resumes_bit_identical(tmp_path):
    _kill_and_resume("car-default-rule", tmp_path, seed=1700, kills=6)


# ----------------------------------------------------------------------------- write errors and paths

@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG, errno.EACCES])
def test_a_refused_write_is_one_error_naming_the_file_and_loses_no_row(tmp_path, monkeypatch, code):
    system, T_max, kwargs = _car_sweep()
    full = fh.first_hitting_time(system, T_max, **kwargs)
    replace, renamed = os.replace, []

    def refusing(src, dst, **kw):  # the file system refuses the 4th controls file (a full disk, say)
        if str(dst).endswith(".npy"):
            renamed.append(dst)
            if len(renamed) == 4:
                raise OSError(code, os.strerror(code), str(dst))
        return replace(src, dst, **kw)

    monkeypatch.setattr(os, "replace", refusing)
    folder = tmp_path / "sweep"
    with pytest.raises(WriteError) as caught:
        fh.first_hitting_time(system, T_max, checkpoint_dir=folder, **kwargs)
    message = str(caught.value)
    assert isinstance(caught.value, OSError) and caught.value.errno == code
    assert message.startswith("`checkpoint_dir`: cannot write ") and str(renamed[-1]) in message
    assert os.strerror(code) in message and "MB free on its file system" in message and "\n" not in message
    assert not list(folder.glob(".*.tmp"))  # the temporary file is gone, the stored rows intact
    monkeypatch.setattr(os, "replace", replace)
    _assert_identical(fh.first_hitting_time(system, T_max, checkpoint_dir=folder, **kwargs), full)


def test_a_full_disk_on_a_rerun_keeps_the_old_result_and_is_one_line(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from freehorizon.cli import app

    out = tmp_path / "car"
    args = ["--no-cache", "solve", "car", "--case", "2", "--t-max", "10", "--json", "--out", str(out)]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    stored = (out / "result.json").read_bytes()
    replace = os.replace

    def full_disk(src, dst, **kw):
        if Path(dst).name == "result.json":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
        return replace(src, dst, **kw)

    monkeypatch.setattr(os, "replace", full_disk)
    rerun = CliRunner().invoke(app, args)
    assert rerun.exit_code == 2
    # the rerun's note and the erased progress bar aside, one line
    lines = [line for line in rerun.stderr.splitlines() if line.strip() and not line.startswith("note: ")]
    assert len(lines) == 1 and lines[0].startswith("error: `--out`: cannot write ") and "result.json" in lines[0]
    assert "No space left on device" in lines[0]
    assert (out / "result.json").read_bytes() == stored  # the complete result is not lost


def test_a_folder_that_cannot_be_created_names_its_argument(tmp_path):
    from freehorizon.batch.store import ChunkStore

    with pytest.raises(ValueError, match=r"^`checkpoint_dir` /proc/x cannot be created"):
        fh.first_hitting_time(car(2), 5, rule=fh.AUTHORS_RULE, checkpoint_dir="/proc/x")
    with pytest.raises(ValueError, match=r"^`out` /proc/x cannot be created"):
        ChunkStore("/proc/x", {"key": "k", "keep_plans": False}, np.zeros((1, 4)), [(0, 1)])
