"""first_hitting_times: chunks, executors, the output folder, and `freehorizon map`.

Facts checked: the map of any chunking equals the per-start loop of ``first_hitting_time``
(a chunk's numbers depend on its starts alone); a run stopped after some chunks (an exception,
a SIGKILL of the process) resumes from the stored chunks, solves only the others and gives the
identical map; a folder of other settings, a damaged chunk, a second writer are refused or
redone as documented; a Dask LocalCluster of worker processes gives the in-process map bit for
bit, also when a worker is killed mid-run; the command line refuses bad flags with one line
and exit code 2 before any work.
"""

from __future__ import annotations

import json
import os
import signal
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

from freehorizon import ilqr
from freehorizon.batch import BatchStatus, BatchStoreWarning, GridSpec, InProcess, first_hitting_times
from freehorizon.batch.executors import parse_cluster
from freehorizon.batch.store import INDEX, ChunkStore, chunk_name
from freehorizon.cli import app
from freehorizon.horizon import ZERO_ONLY, Rule, first_hitting_time
from freehorizon.systems.car import car

# The cheapest exact rule (no restarts, no reference solve): the tests compare ways of running
# the same searches, so any rule shows it; this one keeps each car search well under a second.
RULE = Rule(starts=ZERO_ONLY, system_starts=False, restart_every=0)
T_MAX = 60
STARTS = np.array([[8.0, 3.0, 0.0, 0.0], [12.0, 6.0, 0.5, 0.0], [9.0, 7.0, -0.3, 0.5], [np.nan, 0.0, 0.0, 0.0]])
FIELDS = ("T_star", "J_M", "phi_T_star", "status", "iterations")


def _system():
    return car(x0=STARTS[0])


def _same_map(a, b, *, exact: bool = True) -> None:
    """Bit for bit (the same chunks: same code, same starts), else J^M and phi to 1e-12 (other
    chunkings: a vmapped chunk may round differently) with T*, status and iterations exact."""
    np.testing.assert_array_equal(a.x0s, b.x0s)
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        if exact or x.dtype.kind == "i":
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=0, err_msg=name)


@pytest.fixture(scope="module")
def loop():
    """Per start, what first_hitting_time alone gives (T*, J^M, phi, status, iterations)."""
    rows = []
    for x0 in STARTS[:3]:
        r = first_hitting_time(car(x0=x0), T_MAX, rule=RULE)
        rows.append((r.T_star, r.J_M, r.phi_T_star, BatchStatus.of(r.status).code,
                     sum(row.iterations for row in r.table)))
    return rows


@pytest.fixture(scope="module")
def chunked():
    return first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2)


def test_chunked_equals_one_chunk_equals_the_per_start_loop(loop, chunked):
    one = first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=len(STARTS), executor=InProcess())
    _same_map(chunked, one, exact=False)
    for i, (T, J, phi, status, iterations) in enumerate(loop):
        assert T is not None, "the test's starts must reach Omega_M"
        assert (chunked.T_star[i], chunked.status[i], chunked.iterations[i]) == (T, status, iterations)
        np.testing.assert_allclose([chunked.J_M[i], chunked.phi_T_star[i]], [J, phi], rtol=1e-12, atol=0)
    # the NaN start is INVALID and leaves the others intact
    assert chunked.statuses[3] is BatchStatus.INVALID and chunked.T_star[3] == -1 and np.isnan(chunked.J_M[3])


# A run stopped or killed after a chunk, resumed: tests/test_resume.py (the contract over every store).


@pytest.mark.parametrize("change", ["T_max", "starts", "chunk_size", "rule", "system"])
def test_a_folder_of_other_settings_is_refused_before_any_solve(tmp_path, chunked, change):
    out = tmp_path / "map"
    first_hitting_times(_system(), STARTS[:2], T_MAX, rule=RULE, chunk_size=2, out=out)
    args = dict(system=_system(), x0s=STARTS[:2], T_max=T_MAX, rule=RULE, chunk_size=2)
    args.update({"T_max": dict(T_max=T_MAX + 1), "starts": dict(x0s=STARTS[1:3]), "chunk_size": dict(chunk_size=1),
                 "rule": dict(rule=Rule(starts=ZERO_ONLY, system_starts=False, restart_every=5)),
                 "system": dict(system=car(x0=STARTS[0], M=0.2))}[change])
    compiled = ilqr.compile_count()
    with pytest.raises(ValueError, match=r"`out` .* other settings"):
        first_hitting_times(args.pop("system"), args.pop("x0s"), args.pop("T_max"), out=out, **args)
    assert ilqr.compile_count() == compiled


def test_a_damaged_chunk_is_solved_again_and_a_second_writer_is_refused(tmp_path, chunked):
    out = tmp_path / "map"
    first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out)
    path = out / chunk_name(1)
    path.write_bytes(path.read_bytes()[:-7])  # truncated
    with pytest.warns(BatchStoreWarning, match="chunk_000001.npz"):
        redone = first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out)
    _same_map(redone, chunked)
    settings = json.loads((out / INDEX).read_text())["settings"]
    bounds = [(0, 2), (2, 4)]
    with ChunkStore(out, settings, redone.x0s, bounds):
        with pytest.raises(ValueError, match="in use by another batch"):
            ChunkStore(out, settings, redone.x0s, bounds)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BatchStoreWarning)  # the redone chunk verifies now
        _same_map(first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out), chunked)


def test_a_chunk_the_index_does_not_list_is_never_adopted(tmp_path, chunked):
    out = tmp_path / "map"
    first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out)
    path = out / chunk_name(1)
    with np.load(path, allow_pickle=False) as z:
        arrays = {name: z[name] for name in z.files}
    arrays["T_star"] = arrays["T_star"] + 1  # a forged chunk: right key, starts, dtypes and shapes
    arrays["J_M"] = arrays["J_M"] / 2
    np.savez(path, **arrays)
    index = json.loads((out / INDEX).read_text())
    del index["chunks"]["1"]  # ... and no index entry to check its bytes against
    (out / INDEX).write_text(json.dumps(index))
    with pytest.warns(BatchStoreWarning, match=r"chunk_000001\.npz is not listed in the index"):
        redone = first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out)
    _same_map(redone, chunked)  # solved again, not read
    assert sorted(json.loads((out / INDEX).read_text())["chunks"]) == ["0", "1"]


def test_plans_are_stored_and_read_back(tmp_path, chunked):
    out = tmp_path / "map"
    fresh = first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out, keep_plans=True)
    _same_map(fresh, chunked)
    stored = first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out, keep_plans=True)
    assert stored.plans[3] is None  # the INVALID start has no plan
    for i, (a, b) in enumerate(zip(fresh.plans[:3], stored.plans[:3])):
        assert a.shape == (fresh.T_star[i], 2)
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="keep_plans"):  # a folder without plans cannot give them
        first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out)


def test_the_starts_and_arguments_are_checked():
    with pytest.raises(ValueError, match="`x0s` must have shape"):
        first_hitting_times(_system(), np.zeros((3, 2)), T_MAX, rule=RULE)
    with pytest.raises(ValueError, match="`chunk_size`"):
        first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=0)
    with pytest.raises(TypeError, match="`executor`"):
        first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, executor="dask")
    grid = GridSpec((0, 1), (np.array([8.0, 9.0]), np.array([3.0, 4.0])), STARTS[0])
    with pytest.raises(ValueError, match="`grid` does not give these starts"):
        first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, grid=grid)
    with pytest.raises(ValueError, match="`--cluster`"):
        parse_cluster("local:0")


@pytest.mark.slow
def test_a_dask_local_cluster_gives_the_in_process_map_also_when_a_worker_is_killed(tmp_path, chunked):
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    with cluster, distributed.Client(cluster) as client:
        on_dask = first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, executor=client)
        _same_map(on_dask, chunked)
        # one start per chunk; when the first chunk is back, SIGKILL a worker that is solving one
        pids = client.run(os.getpid)
        killed = []

        def kill_a_busy_worker(event):
            if killed or event.data is None:
                return
            busy = [addr for addr, keys in client.processing().items() if keys]
            if busy:
                os.kill(pids[busy[0]], signal.SIGKILL)
                killed.append(busy[0])

        out = tmp_path / "map"
        survived = first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=1, executor=client, out=out,
                                       progress=kill_a_busy_worker)
        assert killed, "no worker was busy when the first chunk came back"
        _same_map(survived, chunked, exact=False)
        assert len(json.loads((out / INDEX).read_text())["chunks"]) == len(STARTS)


def _invoke(args):
    return CliRunner().invoke(app, ["--no-cache", *args])


BAD_FLAGS = [
    (["map", "car", "--grid", "1"], "`--grid`"),
    (["map", "car", "--x-range", "20:0"], "`--x-range`"),
    (["map", "car", "--y-range", "-10"], "`--y-range`"),
    (["map", "car", "--x-range", "a:b"], "`--x-range`"),
    (["map", "car", "--beta", "0"], "`--beta`"),
    (["map", "car", "--beta", "1.5"], "`--beta`"),
    (["map", "car", "--t-max", "0"], "`--t-max`"),
    (["map", "car", "--heading", "nan"], "`--heading`"),
    (["map", "car", "--chunk-size", "0"], "`--chunk-size`"),
    (["map", "car", "--cluster", "local"], "`--cluster`"),
    (["map", "car", "--cluster", "remote:2"], "`--cluster`"),
    (["map", "car", "--cluster", "local:2", "--scheduler", "tcp://127.0.0.1:1"], "`--scheduler`"),
    (["map", "pendulum", "--omega-range", "3:3"], "`--omega-range`"),
    (["map", "pendulum", "--grid", "0"], "`--grid`"),
]


@pytest.mark.parametrize("args, flag", BAD_FLAGS, ids=[" ".join(a[1:]) for a, _ in BAD_FLAGS])
def test_bad_map_flags_are_one_line_errors_before_any_work(tmp_path, args, flag):
    out = tmp_path / "out"
    compiled = ilqr.compile_count()
    r = _invoke([*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and flag in lines[0], r.stderr
    assert not out.exists() and ilqr.compile_count() == compiled


def test_an_out_that_is_a_file_is_refused(tmp_path):
    out = tmp_path / "file"
    out.write_text("x")
    r = _invoke(["map", "car", "--grid", "2", "--out", str(out)])
    assert r.exit_code == 2 and "`--out`" in r.stderr and out.read_text() == "x"


@pytest.mark.slow
def test_map_car_writes_its_arrays_and_figures_and_resumes(tmp_path):
    out = tmp_path / "map"
    args = ["map", "car", "--x-range", "8:12", "--y-range", "3:7", "--grid", "2", "--t-max", "60", "--beta", "0.999",
            "--chunk-size", "2", "--out", str(out), "--json"]
    r = _invoke(args)
    assert r.exit_code == 0, r.output
    payload = json.loads(r.stdout)
    assert {p.split("/")[-1] for p in payload["files"]} == {"map.npz", "T_star.png", "J_M.png", "status.png",
                                                           "region.png", "result.json"}
    with np.load(out / "map.npz") as z:
        T, x0s = z["T_star"], z["x0s"]
        assert T.shape == (2, 2) and x0s.shape == (4, 4)
        np.testing.assert_array_equal(z["axis_p_x"], [8.0, 12.0])
    assert payload["reached"] == int((T >= 0).sum()) and sum(payload["counts"].values()) == 4
    again = _invoke(args)  # the same flags: every chunk is read back, the same arrays
    assert again.exit_code == 0, again.output
    with np.load(out / "map.npz") as z:
        np.testing.assert_array_equal(z["T_star"], T)
        J = z["J_M"]
    # the cluster is not a setting of the folder; the map on a LocalCluster is the in-process one
    on_cluster = _invoke([*args, "--force", "--cluster", "local:2"])
    assert on_cluster.exit_code == 0, on_cluster.output
    with np.load(out / "map.npz") as z:
        np.testing.assert_array_equal(z["T_star"], T)
        np.testing.assert_array_equal(z["J_M"], J)


def test_a_symbolic_link_in_a_map_folder_is_refused_naming_out(tmp_path, chunked):
    out = tmp_path / "map"
    first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out)
    path = out / chunk_name(1)
    target = tmp_path / "elsewhere.npz"
    path.rename(target)
    path.symlink_to(target)
    with pytest.raises(ValueError, match=r"^`out`: .*chunk_000001\.npz is a symbolic link"):
        first_hitting_times(_system(), STARTS, T_MAX, rule=RULE, chunk_size=2, out=out)
