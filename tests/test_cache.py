"""The persistent compilation cache: opt-in for the library, on for the CLI, off when asked."""

import jax

import freehorizon as fh
from freehorizon import ilqr
from freehorizon.systems.car import car


def test_cache_disabled_by_empty_env(monkeypatch):
    monkeypatch.setenv("FREEHORIZON_CACHE_DIR", "")
    assert fh.enable_compilation_cache() is None


def test_cache_writes_compiled_programs(tmp_path, monkeypatch):
    before = jax.config.jax_compilation_cache_dir
    try:
        path = fh.enable_compilation_cache(tmp_path / "jax")
        assert path == str(tmp_path / "jax")
        assert jax.config.jax_compilation_cache_dir == path
        options = fh.Options(max_iter=7)  # a program no other test compiles
        traced = ilqr.compile_count()
        a = fh.solve(car(1), 12, options=options, capacity=16)
        assert ilqr.compile_count() == traced + 1
        entries = list((tmp_path / "jax").iterdir())
        assert entries, "the compiled program was not written to the cache"
        b = fh.solve(car(1), 12, options=options, capacity=16)
        assert ilqr.compile_count() == traced + 1  # the program is reused in memory
        assert (a.us == b.us).all() and a.total_cost == b.total_cost
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
