"""Checkpoints never replay rows of another system, never trust a stored row, and resume a killed
sweep to the result of an uninterrupted one; the fingerprint they are keyed on."""

import json
import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon.fingerprint import Unfingerprintable, fingerprint
from freehorizon.horizon.checkpoint import CheckpointWarning
from freehorizon.systems.car import CASES, car
from freehorizon.systems.linear import linear_dynamics

ROOT = Path(__file__).resolve().parents[1]
DT = 0.1
# One cold restart every 5 horizons, no reference plan: a fast rule with restart rows in the table.
RULE = fh.Rule(starts=fh.ZERO_ONLY, system_starts=False, screen=0, restart_every=5)
T_MAX = 40  # the double integrator from (1, 0) hits at T = 33 under RULE; car case 2 at 39


def integrator(x0=(1.0, 0.0), *, Q=0.1, target=(0.0, 0.0), M=0.01, beta=1.0, u_max=None, A=None):
    """x = (p, v), p' = v, v' = u by Euler steps of DT; quadratic costs about ``target``."""
    A = np.array([[1.0, DT], [0.0, 1.0]]) if A is None else A
    B = np.array([[0.0], [DT]])
    return fh.Problem(linear_dynamics(A, B), fh.quadratic_running_cost(Q * np.eye(2), 0.1 * np.eye(1), target),
                      fh.quadratic_terminal_cost(10 * np.eye(2), target), np.asarray(x0, float), control_dim=1,
                      M=M, beta=beta, name="integrator", u_max=u_max)


def _fresh(problem, T_max=T_MAX, rule=RULE):
    return fh.first_hitting_time(problem, T_max, rule=rule)


def _assert_same(a, b):
    """Two results agree bit for bit: T*, J^M, status, every row, the plan."""
    assert a.T_star == b.T_star and a.J_M == b.J_M and a.status is b.status
    assert [r.as_dict() for r in a.table] == [r.as_dict() for r in b.table]
    np.testing.assert_array_equal(np.asarray(a.solution.us), np.asarray(b.solution.us))


def _rows(folder) -> list[dict]:
    return json.loads((Path(folder) / "sweep.json").read_text())["rows"]


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]), FREEHORIZON_CACHE_DIR="")


# ----------------------------------------------------------------------------- fingerprint

def _closure_dynamics(gain: np.ndarray):
    def f(x, u):
        return x + DT * jnp.stack([x[1], gain[0] * u[0]])

    return f


def test_fingerprint_is_equal_for_identical_problems_in_any_process():
    a, b = integrator(), integrator()
    assert a is not b and fingerprint(a) == fingerprint(b)
    assert fingerprint(car(1)) == fingerprint(car(1))
    code = textwrap.dedent("""
        from freehorizon.fingerprint import fingerprint
        from freehorizon.systems.car import car
        from test_checkpoint import integrator
        print(fingerprint(integrator()), fingerprint(car(1)))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(_env(), PYTHONHASHSEED="12345"), cwd=ROOT).stdout.split()
    assert out == [fingerprint(a), fingerprint(car(1))]


def test_fingerprint_changes_with_everything_that_defines_the_problem():
    base = fingerprint(integrator())
    variants = [
        integrator(x0=(1.0, 1e-12)),  # x0
        integrator(Q=0.1 + 1e-12),  # a weight
        integrator(target=(0.0, 1e-9)),  # a target
        integrator(M=0.02),
        integrator(beta=0.99),
        integrator(u_max=[1.0]),  # a control limit
        integrator(A=np.array([[1.0, DT], [0.0, 1.0 - 1e-12]])),  # dynamics' data
        integrator().replace(u_min=np.array([-2.0])),
    ]
    keys = [fingerprint(p) for p in variants]
    assert base not in keys and len(set(keys)) == len(keys)
    # a NumPy array captured by the dynamics' closure, and the dynamics' code
    gain = np.array([1.0])
    p = integrator().replace(dynamics=_closure_dynamics(gain))
    before = fingerprint(p)
    gain[0] = 2.0
    assert fingerprint(p) != before
    other_code = integrator().replace(dynamics=lambda x, u: x + DT * jnp.stack([x[1], 2.0 * u[0]]))
    same_code = integrator().replace(dynamics=lambda x, u: x + DT * jnp.stack([x[1], 1.0 * u[0]]))
    assert fingerprint(other_code) != fingerprint(same_code)
    gain[0] = 1.0
    assert fingerprint(p) == before


def test_fingerprint_names_the_path_to_what_it_cannot_hash():
    lock = threading.Lock()

    def f(x, u):
        with lock:
            return x

    with pytest.raises(Unfingerprintable, match=r"system.dynamics -> closure 'lock' -> <lock>"):
        fingerprint(integrator().replace(dynamics=f), name="system")
    cycles = [[], []]
    for c in cycles:
        c.append(c)
    assert fingerprint(cycles[0]) == fingerprint(cycles[1])  # a cycle terminates, hashed by its shape ...
    assert fingerprint(cycles[0]) not in (fingerprint([]), fingerprint([[]]))  # ... as what it is


def test_fingerprint_of_the_fish_covers_substeps_and_seed_padding():
    pytest.importorskip("dm_control")
    from freehorizon.systems.fish import fish

    base = fingerprint(fish(1, threads=1))
    assert fingerprint(fish(1, threads=1)) == base
    others = {fingerprint(fish(1, threads=1, substeps=2)), fingerprint(fish(1, threads=1, seed_padding=True)),
              fingerprint(fish(2, threads=1))}
    assert base not in others and len(others) == 3


# ----------------------------------------------------------------------------- keyed on the system

def test_another_x0_is_never_replayed(tmp_path):
    """The same name, rule and options with another x0: refused (the fingerprint differs), and
    the other x0 in a fresh folder gives the T* of a run without a checkpoint."""
    first = fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path)
    assert first.T_star is not None
    moved = integrator().replace(x0=np.array([2.0, 0.0]))
    with pytest.raises(ValueError, match=r"`checkpoint_dir`.*system"):
        fh.first_hitting_time(moved, T_MAX, rule=RULE, checkpoint_dir=tmp_path)
    fresh = fh.first_hitting_time(moved, T_MAX, rule=RULE, checkpoint_dir=tmp_path / "other")
    _assert_same(fresh, _fresh(moved))
    assert fresh.T_star != first.T_star


@pytest.mark.slow
def test_a_car_with_another_x0_is_never_replayed(tmp_path):
    """Issue 17's S1: car(1, x0=...) and car(2).replace(x0=...) against a stored car-case2 sweep."""
    fh.first_hitting_time(car(2), T_MAX, rule=RULE, checkpoint_dir=tmp_path / "car")
    for x0 in (CASES[2] + np.array([0.0, 0.0, 0.0, 0.1]), CASES[1]):
        with pytest.raises(ValueError, match=r"`checkpoint_dir`"):
            fh.first_hitting_time(car(2).replace(x0=x0), T_MAX, rule=RULE, checkpoint_dir=tmp_path / "car")
        with pytest.raises(ValueError, match=r"`checkpoint_dir`"):
            fh.first_hitting_time(car(1, x0=x0), T_MAX, rule=RULE, checkpoint_dir=tmp_path / "car")


def test_a_system_without_a_fingerprint_is_refused_with_checkpoint_dir(tmp_path):
    lock = threading.Lock()
    A = jnp.array([[1.0, DT], [0.0, 1.0]])
    B = jnp.array([[0.0], [DT]])

    def f(x, u):
        assert lock is not None
        return A @ x + B @ u

    p = integrator().replace(dynamics=f)
    assert fh.first_hitting_time(p, 5, rule=RULE).status is fh.HorizonStatus.NOT_REACHED
    with pytest.raises(ValueError, match=r"`checkpoint_dir`.*closure 'lock'"):
        fh.first_hitting_time(p, 5, rule=RULE, checkpoint_dir=tmp_path)
    assert not (tmp_path / "sweep.json").exists()


# ----------------------------------------------------------------------------- stored rows verified

def test_an_edited_row_is_detected_and_solved_again(tmp_path):
    fresh = _fresh(integrator())
    fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path)
    saved = json.loads((tmp_path / "sweep.json").read_text())
    saved["rows"][20]["phi_T"] = 0.001  # a miss made to look like a hit at T = 21 (checksum not updated)
    (tmp_path / "sweep.json").write_text(json.dumps(saved))
    with pytest.warns(CheckpointWarning, match=r"sweep.json: row 20 \(T = 21\).*checksum"):
        resumed = fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path)
    _assert_same(resumed, fresh)


def test_a_forged_hit_with_a_valid_checksum_is_re_solved_never_reported(tmp_path):
    """Even a row whose checksum matches is not reported as a hit unless re-solving reproduces it."""
    from freehorizon.horizon.checkpoint import _row_checksum

    fresh = _fresh(integrator())
    fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path)
    saved = json.loads((tmp_path / "sweep.json").read_text())
    row = saved["rows"][20]
    row["phi_T"] = 0.001
    row["checksum"] = _row_checksum(row)
    (tmp_path / "sweep.json").write_text(json.dumps(saved))
    with pytest.warns(CheckpointWarning, match=r"T = 21.*does not reproduce"):
        resumed = fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path)
    _assert_same(resumed, fresh)
    assert resumed.solution.terminal_cost <= resumed.M


@pytest.mark.parametrize("damage", ["truncated", "float32", "short", "nan", "missing"])
def test_a_bad_controls_file_the_resume_needs_is_detected(tmp_path, damage):
    """A sweep stopped at T_max = 20 is extended to 40: it needs us_20.npy, which is damaged."""
    fresh = _fresh(integrator())
    fh.first_hitting_time(integrator(), 20, rule=RULE, checkpoint_dir=tmp_path)
    path = tmp_path / "us_20.npy"
    us = np.load(path)
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:-8])
    elif damage == "float32":
        np.save(path, us.astype(np.float32))
    elif damage == "short":
        np.save(path, us[:-1])
    elif damage == "nan":
        np.save(path, np.where(np.arange(us.size).reshape(us.shape) == 3, np.nan, us))
    else:
        path.unlink()
    with pytest.warns(CheckpointWarning, match=r"us_20\.npy"):
        resumed = fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path)
    _assert_same(resumed, fresh)
    assert len(_rows(tmp_path)) == fresh.T_star  # the dropped row was stored again, and every one after it


def test_a_missing_file_the_resume_does_not_need_is_not_read(tmp_path, recwarn):
    fresh = _fresh(integrator())
    fh.first_hitting_time(integrator(), 20, rule=RULE, checkpoint_dir=tmp_path)
    for T in (3, 10, 19):
        (tmp_path / f"us_{T}.npy").unlink()
    resumed = fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path)
    _assert_same(resumed, fresh)
    assert not [w for w in recwarn if issubclass(w.category, CheckpointWarning)]


def test_a_corrupt_sweep_json_names_checkpoint_dir_and_the_fix(tmp_path):
    fh.first_hitting_time(integrator(), 5, rule=RULE, checkpoint_dir=tmp_path)
    text = (tmp_path / "sweep.json").read_text()
    for broken in (text[: len(text) // 2], "[]", '{"format": 2, "settings": {}}'):
        (tmp_path / "sweep.json").write_text(broken)
        with pytest.raises(ValueError, match=r"`checkpoint_dir`.*corrupt.*Delete"):
            fh.first_hitting_time(integrator(), 5, rule=RULE, checkpoint_dir=tmp_path)


def test_a_symbolic_link_in_the_folder_is_refused_never_followed(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("keep")
    folder = tmp_path / "ckpt"
    folder.mkdir()
    (folder / "us_1.npy").symlink_to(outside)
    with pytest.raises(ValueError, match=r"`checkpoint_dir`.*us_1\.npy is a symbolic link"):
        fh.first_hitting_time(integrator(), 5, rule=RULE, checkpoint_dir=folder)
    (folder / "us_1.npy").unlink()
    (folder / "sweep.json").symlink_to(outside)
    with pytest.raises(ValueError, match=r"sweep\.json is a symbolic link"):
        fh.first_hitting_time(integrator(), 5, rule=RULE, checkpoint_dir=folder)
    assert outside.read_text() == "keep"


# ----------------------------------------------------------------------------- one writer
# (a killed sweep resumed: tests/test_resume.py, the contract over every store)

_CHILD = textwrap.dedent("""
    import sys, time
    import freehorizon as fh
    from freehorizon.systems.car import car
    from test_checkpoint import RULE, T_MAX, integrator

    system = {"integrator": integrator, "car": lambda: car(2)}[sys.argv[2]]()

    def progress(event):
        print("row", event.data.T, flush=True)
        time.sleep(float(sys.argv[3]))
        if sys.argv[4] == "wait" and event.data.T == 3:
            sys.stdin.readline()

    fh.first_hitting_time(system, T_MAX, rule=RULE, checkpoint_dir=sys.argv[1], progress=progress)
    print("done", flush=True)
""")


def _child(folder, system: str, sleep: float, mode: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _CHILD, str(folder), system, str(sleep), mode], cwd=ROOT,
                            env=_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def _end(child: subprocess.Popen) -> None:
    child.kill()
    child.wait()
    child.stdin.close()
    child.stdout.close()


def _wait_for_row(child: subprocess.Popen, T: int) -> None:
    for line in child.stdout:
        if line.split() == ["row", str(T)]:
            return
    raise AssertionError(f"the child exited before row {T} (rc {child.wait()})")


def test_a_second_process_on_the_folder_is_refused_at_once(tmp_path):
    child = _child(tmp_path, "integrator", 0.0, "wait")
    try:
        _wait_for_row(child, 3)  # the child holds the folder, blocked after storing row 3
        # refused at once: the child waits for this test, so a waiting lock would never return
        with pytest.raises(ValueError, match=rf"`checkpoint_dir` {tmp_path} is in use by another sweep \(process "
                                             rf"{child.pid}"):
            fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path)
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.stdout.read().split()[-1] == "done" and child.wait() == 0
    finally:
        _end(child)
    _assert_same(fh.first_hitting_time(integrator(), T_MAX, rule=RULE, checkpoint_dir=tmp_path), _fresh(integrator()))


# ----------------------------------------------------------------------------- results never lie

def test_dynamics_that_blow_up_report_solver_failed():
    """x_next = 10 x^2 + tanh(u) from x0 = 2: no control in (-1, 1) stops x from squaring itself to
    overflow within a few steps, so the longer horizons are NON_FINITE and none reaches Omega_M."""
    p = fh.Problem(lambda x, u: 10.0 * x * x + jnp.tanh(u), fh.quadratic_running_cost(np.eye(1), np.eye(1), np.zeros(1)),
                   fh.quadratic_terminal_cost(np.eye(1), np.zeros(1)), 2.0 * np.ones(1), control_dim=1, M=1e-6)
    res = fh.first_hitting_time(p, 12, rule=RULE)
    failed = sum(not r.finite for r in res.table)
    assert res.status is fh.HorizonStatus.SOLVER_FAILED and res.T_star is None and failed > 0
    finite = [r.phi_T for r in res.table if r.finite]
    assert f"{failed} of {len(res.table)} horizons" in res.message
    assert (f"{min(finite):.6g}" if finite else "every horizon failed") in res.message
    assert "T_max" in res.message


def test_a_negative_terminal_cost_is_refused():
    """phi(x) = p (the position) is >= 0 at x0 = (0.01, -1); one step at v = -1 takes it below 0."""
    p = integrator(x0=(0.01, -1.0)).replace(terminal_cost=lambda x: x[0])
    with pytest.raises(ValueError, match="`terminal_cost`.*negative"):
        fh.first_hitting_time(p, 5, rule=RULE)


def test_a_clean_sweep_that_misses_stays_not_reached():
    res = fh.first_hitting_time(integrator(), 10, rule=RULE)
    assert res.status is fh.HorizonStatus.NOT_REACHED and "Increase `T_max`" in res.message
