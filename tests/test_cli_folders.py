"""One process writes a results folder: a second is refused naming the holder's pid, `--force`
never removes what a live process holds, a killed holder's folder is taken over.

The other process is a child Python that takes the lock (or a checkpoint's lock) and waits on
its stdin; the test acts while the child holds it, then closes the child's stdin. No sleeps.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest
from typer.testing import CliRunner

from freehorizon.cli import app
from freehorizon.commands._common import RESULT, STARTED, open_results

HOLD_RESULTS = """
    import sys
    from freehorizon.commands._common import open_results
    folder = open_results(sys.argv[1], {"command": "solve car", "case": 1, "t_max": 150})
    with folder.staged() as staging:  # a run writing its figures
        (staging / "path.png").write_bytes(b"png")
        print("held", flush=True)
        sys.stdin.read()
"""

HOLD_CHECKPOINT = """
    import sys
    from pathlib import Path
    from freehorizon import _files
    folder = Path(sys.argv[1])
    folder.mkdir(parents=True)
    lock = _files.Lock(folder / "sweep.lock", "checkpoint_dir", folder, writer="sweep", kind="checkpoint", unit="rows")
    print("held", flush=True)
    sys.stdin.read()
"""


def _hold(script: str, path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    child = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script), str(path)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True, env=env)
    assert child.stdout.readline().strip() == "held"
    return child


def _release(child: subprocess.Popen) -> None:
    child.stdin.close()
    assert child.wait(timeout=120) == 0


def test_a_second_process_is_refused_naming_the_holder(tmp_path):
    out = tmp_path / "res"
    child = _hold(HOLD_RESULTS, out)
    try:
        with pytest.raises(ValueError, match=rf"`--out` {out} is in use by another command \(process {child.pid} "):
            open_results(out, {"command": "solve car", "case": 1, "t_max": 150})
        with pytest.raises(ValueError, match=rf"process {child.pid} "):  # --force does not take it either
            open_results(out, {"command": "solve car", "case": 2, "t_max": 150}, force=True)
        r = CliRunner().invoke(app, ["--no-cache", "solve", "car", "--out", str(out)])
        assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1
        assert f"process {child.pid}" in r.stderr and "`--out`" in r.stderr
        staging = [p for p in out.iterdir() if p.name.startswith(".staging-")]
        assert len(staging) == 1 and (staging[0] / "path.png").exists()  # the writer's files are untouched
        assert json.loads((out / STARTED).read_text())["settings"]["case"] == 1
    finally:
        _release(child)
    open_results(out, {"command": "solve car", "case": 1, "t_max": 150}).finish({}, [], True, "")
    assert not any(p.name.startswith(".") for p in out.iterdir())  # no lock, marker or staging left


def test_a_killed_holders_folder_is_taken_over(tmp_path):
    out = tmp_path / "res"
    child = _hold(HOLD_RESULTS, out)
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=120)
    folder = open_results(out, {"command": "solve car", "case": 1, "t_max": 150})  # the kernel freed its lock
    assert not any(p.name.startswith(".staging-") for p in out.iterdir())  # the dead writer's staging is gone
    folder.finish({}, [], True, "")


def test_force_never_removes_a_checkpoint_a_live_process_holds(tmp_path):
    out = tmp_path / "res"
    open_results(out, {"case": 1}).finish({}, [], True, "")
    child = _hold(HOLD_CHECKPOINT, out / "checkpoint" / "exact")
    try:
        with pytest.raises(ValueError, match=rf"`--force` would remove .*checkpoint, which process {child.pid}"):
            open_results(out, {"case": 2}, force=True, checkpoints=("checkpoint",))
        assert (out / "checkpoint" / "exact" / "sweep.lock").exists()
        assert json.loads((out / RESULT).read_text())["settings"] == {"case": 1}  # nothing replaced
    finally:
        _release(child)
    open_results(out, {"case": 2}, force=True, checkpoints=("checkpoint",)).finish({}, [], True, "")
    assert not (out / "checkpoint").exists()
