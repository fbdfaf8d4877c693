"""The persistent compilation cache: opt-in for the library, on for the CLI, off when asked.

The disk tests run the solver in fresh processes (the only way to read a disk cache that the
same process did not keep in memory) and count JAX's own monitoring events: a cache hit is
``/jax/compilation_cache/cache_hits``, a new entry written is ``.../cache_misses``.
"""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import jax
import pytest

import freehorizon as fh
from freehorizon import cache, ilqr
from freehorizon.systems.car import car

REPO = Path(fh.__file__).resolve().parents[1]

# Two programs (capacities 16 and 32) of a small car solve; prints the events and the costs.
PROBE = """
import collections, json, sys
import jax.monitoring
import freehorizon as fh
from freehorizon import cache
from freehorizon.systems.car import car
events = collections.Counter()
jax.monitoring.register_event_listener(lambda event, **kw: events.update([event]))
assert fh.enable_compilation_cache(sys.argv[1]) == sys.argv[1]
costs = [fh.solve(car(1), 12, options=fh.Options(max_iter=7), capacity=c).total_cost for c in (16, 32)]
print(json.dumps({"hits": events["/jax/compilation_cache/cache_hits"],
                  "writes": events["/jax/compilation_cache/cache_misses"],
                  "dropped": len(cache.active().dropped), "costs": costs}))
"""


def _probe(folder: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu"}
    run = subprocess.run([sys.executable, "-c", PROBE, str(folder)], capture_output=True, text=True, env=env,
                         timeout=300, check=False)
    assert run.returncode == 0, run.stderr
    assert "Error reading persistent compilation cache" not in run.stderr, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


def _entries(folder: Path) -> list[Path]:
    return sorted(folder.glob(f"*{cache.SUFFIX}"))


def test_a_second_process_reads_the_disk_cache_and_bad_entries_are_recompiled(tmp_path):
    folder = tmp_path / "jax"
    first = _probe(folder)
    assert first["hits"] == 0 and first["writes"] == 2
    entries = _entries(folder)
    assert len(entries) == 2
    second = _probe(folder)  # a new process compiles nothing: both programs come from disk
    assert (second["hits"], second["writes"], second["dropped"]) == (2, 0, 0)
    assert second["costs"] == first["costs"]

    # One entry truncated, the other holding the first one's bytes (a swap): both are dropped and
    # rewritten, never run; the rewritten entries are read by the next process.
    a = entries[0].read_bytes()
    entries[0].write_bytes(a[:1000])
    entries[1].write_bytes(a)
    broken = _probe(folder)
    assert (broken["hits"], broken["writes"], broken["dropped"]) == (0, 2, 2)
    assert broken["costs"] == first["costs"]
    assert [p.read_bytes() != q for p, q in zip(entries, (a[:1000], a))] == [True, True]
    healed = _probe(folder)
    assert (healed["hits"], healed["writes"], healed["dropped"]) == (2, 0, 0)


def test_verified_cache_round_trip_and_rejects(tmp_path):
    c = cache.VerifiedCache(str(tmp_path))
    assert c.get("k1") is None
    c.put("k1", b"program one")
    c.put("k2", b"program two")
    assert c.get("k1") == b"program one" and c.get("k2") == b"program two"
    (tmp_path / f"k1{cache.SUFFIX}").rename(tmp_path / f"k3{cache.SUFFIX}")  # right bytes, wrong key
    assert c.get("k3") is None and not (tmp_path / f"k3{cache.SUFFIX}").exists()
    raw = bytearray((tmp_path / f"k2{cache.SUFFIX}").read_bytes())
    raw[-1] ^= 1  # one flipped bit
    (tmp_path / f"k2{cache.SUFFIX}").write_bytes(bytes(raw))
    assert c.get("k2") is None and c.dropped == ["k3", "k2"]
    assert not list(tmp_path.glob("*.tmp")), "temporary files are renamed or removed"
    with pytest.raises(ValueError, match="`key`"):
        c.put("../escape", b"x")


def test_cache_disabled_by_empty_env(monkeypatch):
    monkeypatch.setenv("FREEHORIZON_CACHE_DIR", "")
    assert fh.enable_compilation_cache() is None


@pytest.mark.parametrize("kind", ["under /proc", "a file", "no permission"])
def test_an_unusable_folder_turns_the_cache_off_with_one_warning(tmp_path, monkeypatch, kind):
    if kind == "under /proc":
        path = "/proc/freehorizon-cache"
    elif kind == "a file":
        path = tmp_path / "file"
        path.write_text("")
    else:
        if os.geteuid() == 0:
            pytest.skip("root writes through any permission bits")
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        path = locked / "jax"
    monkeypatch.setenv("FREEHORIZON_CACHE_DIR", str(path))
    before = jax.config.jax_compilation_cache_dir
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert fh.enable_compilation_cache() is None
    assert [w.category for w in caught] == [cache.CacheWarning]
    message = str(caught[0].message)
    assert "`FREEHORIZON_CACHE_DIR`" in message and str(path) in message and "\n" not in message
    assert jax.config.jax_compilation_cache_dir == before


@pytest.mark.parametrize("kind", ["mode 0o777", "mode 0o770", "another owner"])
def test_a_folder_others_can_write_is_not_trusted(tmp_path, monkeypatch, kind):
    """Entries are native code that is run: a folder another user owns or may write turns the
    cache off, with the folder and the fix in one line."""
    path = tmp_path / "jax"
    path.mkdir()
    if kind == "another owner":  # this process seen as another user: the folder is not its own
        euid = os.geteuid()
        monkeypatch.setattr(os, "geteuid", lambda: euid + 1)
        fix = "a folder you own"
    else:
        path.chmod(int(kind.split()[1], 8))
        fix = f"chmod go-w {path}"
    before = jax.config.jax_compilation_cache_dir
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cache.enable(path, source="--cache-dir") is None
    assert [w.category for w in caught] == [cache.CacheWarning]
    message = str(caught[0].message)
    assert str(path) in message and fix in message and "`--cache-dir`" in message and "\n" not in message
    assert jax.config.jax_compilation_cache_dir == before and cache.active() is None


def test_a_new_folder_is_private_and_an_entry_of_another_user_is_never_read(tmp_path, monkeypatch):
    path = tmp_path / "new" / "jax"
    try:
        assert cache.enable(path) == str(path)
    finally:
        cache.disable()
    assert path.stat().st_mode & 0o077 == 0  # created 0o700, whatever the umask
    c = cache.VerifiedCache(str(path))
    c.put("k", b"program")
    assert c.get("k") == b"program"
    euid = os.geteuid()
    monkeypatch.setattr(os, "geteuid", lambda: euid + 1)  # the entry now belongs to another user
    assert c.get("k") is None and c.dropped == ["k"]


def test_cache_writes_compiled_programs(tmp_path):
    try:
        path = fh.enable_compilation_cache(tmp_path / "jax")
        assert path == str(tmp_path / "jax")
        assert jax.config.jax_compilation_cache_dir == path
        options = fh.Options(max_iter=7)  # a program no other test compiles
        traced = ilqr.compile_count()
        a = fh.solve(car(1), 12, options=options, capacity=16)
        assert ilqr.compile_count() == traced + 1
        assert _entries(tmp_path / "jax"), "the compiled program was not written to the cache"
        b = fh.solve(car(1), 12, options=options, capacity=16)
        assert ilqr.compile_count() == traced + 1  # the program is reused in memory
        assert (a.us == b.us).all() and a.total_cost == b.total_cost
    finally:
        cache.disable()
    assert jax.config.jax_compilation_cache_dir is None and cache.active() is None
