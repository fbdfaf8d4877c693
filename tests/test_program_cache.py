"""The compiled-program cache never serves a program traced over other captured data (issue 17, S5).

A plain function traces the arrays it captures into the program as constants; the cache key
holds the fingerprint of the functions, so a new Problem over the same function object, whose
captured array changed in place, compiles anew and solves the changed problem.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import freehorizon as fh
from freehorizon.ilqr import program


def _running(x, u):
    return x @ x + u @ u


def _terminal(x):
    return 10.0 * x @ x


def _problem(dynamics, x0):
    return fh.Problem(dynamics, _running, _terminal, x0, control_dim=1, M=1e-3)


def test_changed_captured_array_is_a_new_program():
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([0.0, 0.1])
    dynamics = lambda x, u: jnp.asarray(A) @ x + jnp.asarray(B) * u[0]  # noqa: E731 - captures A, B
    x0 = np.array([1.0, 0.0])
    first = fh.solve(_problem(dynamics, x0), 12)
    A[0, 1] = 0.3  # in place, after the first solve
    changed = fh.solve(_problem(dynamics, x0), 12)
    # The independent twin: a fresh function object over a copy of the changed data.
    A2, B2 = A.copy(), B.copy()
    twin = fh.solve(_problem(lambda x, u: jnp.asarray(A2) @ x + jnp.asarray(B2) * u[0], x0), 12)
    np.testing.assert_array_equal(changed.us, twin.us)
    assert changed.total_cost == twin.total_cost
    # (the change moves J by O(1), far above any round-off)
    assert abs(changed.total_cost - first.total_cost) > 1e-6  # the data did change the problem


def test_same_data_shares_one_program():
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    dynamics = lambda x, u: jnp.asarray(A) @ x + jnp.array([0.0, 0.1]) * u[0]  # noqa: E731
    fh.solve(_problem(dynamics, np.array([1.0, 0.0])), 7)
    before = program.compile_count()
    fh.solve(_problem(dynamics, np.array([0.5, 0.0])), 7)  # another x0: data, not structure
    assert program.compile_count() == before


def _linear(x, u):
    return jnp.array([[1.0, 0.1], [0.0, 1.0]]) @ x + jnp.array([0.0, 0.1]) * u[0]


def test_programs_are_dropped_before_the_mappings_reach_the_kernel_limit(monkeypatch):
    """Each compiled program holds its own memory mappings; at MAP_BUDGET of vm.max_map_count
    the next new program first drops every cached one (they are compiled again, same answers)."""
    if program.mapped_regions() is None:
        import pytest

        pytest.skip("no /proc/self/maps on this platform: only the size bound applies")
    problem = _problem(_linear, np.array([1.0, 0.0]))
    before = [fh.solve(problem, T) for T in (13, 14)]  # two programs: ~1,000 mappings
    held = program.mapped_regions()
    assert not program.make_room()  # far below the default budget: nothing dropped
    traced = program.compile_count()
    fh.solve(problem, 13)
    assert program.compile_count() == traced  # still cached

    monkeypatch.setattr(program, "MAP_BUDGET", (held - 1) / program.max_map_count())
    cleared = program.room_count()
    after = [fh.solve(problem, T) for T in (15, 13, 14)]  # T = 15 is a miss: room is made first
    assert program.room_count() > cleared
    assert program.compile_count() > traced + 1  # 13 and 14 were compiled again
    for a, b in zip(before, after[1:]):
        np.testing.assert_array_equal(a.us, b.us)
        assert a.total_cost == b.total_cost

    monkeypatch.setattr(program, "MAP_BUDGET", 0.0)
    mapped = program.mapped_regions()
    assert program.make_room()
    assert program.mapped_regions() < mapped  # the executables' mappings were released


def test_a_continuation_survives_dropped_programs(monkeypatch):
    """A search's warm chain continues a Solution across make_room(): the continuation names its
    program by the cache key, so the recompiled program takes it, with the same arithmetic."""
    problem = _problem(_linear, np.array([1.0, 0.0]))
    first = fh.solve(problem, 13, capacity=20)
    kept = fh.solve(problem, 14, capacity=20, extends=first)
    monkeypatch.setattr(program, "MAP_BUDGET", 0.0)
    assert program.make_room()
    again = fh.solve(problem, 14, capacity=20, extends=first)
    np.testing.assert_array_equal(again.us, kept.us)
    assert again.total_cost == kept.total_cost
