"""Compiled solver programs: one per structure of (f, c, phi), capacity, options, padding and
whether the controls have limits.

A program is ``jax.jit`` of the whole iteration for one :class:`JaxBackend`; the arrays inside
the problem's functions (weights, targets, matrices of pytree costs and dynamics) and the
control limits u_min, u_max are its arguments, so problems that differ only in such data
share one compilation. The cache keeps
the ``PROGRAM_CACHE_SIZE`` most recently used programs; :func:`clear_programs` empties it and
:func:`compile_count` says how many times a program was traced (compiled) in this process.

Every compiled XLA CPU program holds executable memory in its own mappings (about 550 for one
car solver program), and Linux kills a process whose mappings reach ``vm.max_map_count``
(65,530 by default) with a segmentation fault inside the next compilation. So before a new
program is built, :func:`make_room` counts the process's mappings and, at or above
``MAP_BUDGET`` of that limit, empties every program cache of freehorizon (this module's and
:mod:`freehorizon.batch`'s) and JAX's own caches: the programs are compiled again when next
needed (slower, never wrong). Where the count cannot be read (not Linux), only the size bound
applies.
"""

from __future__ import annotations

import functools
import gc
import weakref
from collections import OrderedDict
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon.fingerprint import Unfingerprintable, fingerprint
from freehorizon.ilqr.backend import Derivatives, JaxBackend, JaxProblem
from freehorizon.ilqr.iterate import Trace, _Carry, _iterate
from freehorizon.ilqr.options import Options

PROGRAM_CACHE_SIZE = 128  # compiled programs kept (least recently used dropped first)
MAP_BUDGET = 0.5  # share of vm.max_map_count at which every cached program is dropped
DEFAULT_MAX_MAP_COUNT = 65530  # Linux's default, used when /proc/sys/vm/max_map_count is unreadable

_traces = 0  # programs traced so far: compile_count()


def compile_count() -> int:
    """How many times a solver program was traced (compiled) in this process: a solve that
    reuses a cached program does not add to it."""
    return _traces


_CACHES: list[OrderedDict] = []  # every program cache made by program_cache(), for make_room()
_clears = 0  # how many times make_room() dropped the caches: room_count()


def clear_programs() -> None:
    """Forget every compiled program (and the zero linearizations passed with them)."""
    for cache in _CACHES:
        cache.clear()
    _zero_linearization.cache_clear()


def mapped_regions() -> int | None:
    """How many memory mappings this process holds (``/proc/self/maps``), or None where unknown."""
    try:
        with open("/proc/self/maps", "rb") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return None


def max_map_count() -> int:
    """The kernel's limit on mappings per process (``vm.max_map_count``)."""
    try:
        with open("/proc/sys/vm/max_map_count") as fh:
            return int(fh.read())
    except (OSError, ValueError):
        return DEFAULT_MAX_MAP_COUNT


def room_count() -> int:
    """How many times :func:`make_room` dropped the compiled programs in this process."""
    return _clears


def make_room(budget: float | None = None) -> bool:
    """Drop every cached program (ours and JAX's) when the process holds ``budget`` (default
    ``MAP_BUDGET``) of ``vm.max_map_count`` mappings or more; True if it did (module docstring)."""
    global _clears
    regions = mapped_regions()
    if regions is None or regions < (MAP_BUDGET if budget is None else budget) * max_map_count():
        return False
    clear_programs()
    jax.clear_caches()
    gc.collect()
    _clears += 1
    return True


def program_cache(build):
    """``build(*key)`` memoized over its positional arguments, the ``PROGRAM_CACHE_SIZE`` most
    recently used kept; each miss first calls :func:`make_room`. ``cache_clear()`` empties it."""
    cache: OrderedDict = OrderedDict()
    _CACHES.append(cache)

    @functools.wraps(build)
    def get(*key):
        try:
            value = cache[key]
        except KeyError:
            make_room()
            value = cache[key] = build(*key)
            if len(cache) > PROGRAM_CACHE_SIZE:
                cache.popitem(last=False)
            return value
        cache.move_to_end(key)
        return value

    get.cache_clear = cache.clear
    return get


def _split(functions):
    """Split (f, c, phi) into a hashable static structure and their array leaves.

    Functions that are JAX pytrees (the quadratic costs, :class:`LinearDynamics`) carry their
    weights, targets and matrices as array leaves; those become *arguments* of the compiled
    program, so problems that differ only in such data share one compilation. Anything else
    (a plain Python function, a float) is part of the static key, together with its
    :func:`~freehorizon.fingerprint.fingerprint`: a function traces the arrays it captures
    (closure cells, globals) into the program as constants, so the same function object over
    changed captured data is another program. A function the fingerprint cannot hash (a
    closure over an opaque object) is keyed by identity alone.
    """
    leaves, treedef = jax.tree_util.tree_flatten(functions)
    is_array = tuple(isinstance(leaf, (jax.Array, np.ndarray)) for leaf in leaves)
    static = tuple(None if a else leaf for leaf, a in zip(leaves, is_array))
    dynamic = tuple(jnp.asarray(leaf) for leaf, a in zip(leaves, is_array) if a)
    try:
        captured = fingerprint(static, name="(dynamics, running_cost, terminal_cost)")
    except Unfingerprintable:
        captured = None
    return (treedef, static, is_array, captured), dynamic


# A problem is frozen: split it (and upload its arrays) once per problem, forgotten with it.
_SPLITS: "weakref.WeakKeyDictionary[JaxProblem, tuple]" = weakref.WeakKeyDictionary()


def compiled_program(problem: JaxProblem, capacity: int, options: Options, blocked: bool = False):
    """The compiled solver for these functions' structure, capacity, options, ``blocked``
    (skip blocks of padded stages: a program for many horizons) and ``problem.bounded`` (the
    control-limited iteration, its limits passed to the program as ``box``); its data; and its
    cache key, which names the program also after :func:`make_room` dropped the compiled one.

    The split (and the fingerprint of the captured data) is taken once per problem, at its
    first solve: data captured by its functions and changed in place after that is not seen by
    this problem (it is frozen); a new problem over the same functions sees the change.
    """
    split = _SPLITS.get(problem)
    if split is None:
        split = _SPLITS[problem] = _split((problem.dynamics, problem.running_cost, problem.terminal_cost))
    structure, dynamic = split
    key = (structure, capacity, options, blocked, problem.bounded)
    return _compiled(*key), dynamic, key


@program_cache
def _compiled(structure, capacity: int, options: Options, blocked: bool, bounded: bool):
    treedef, static, is_array, _ = structure

    def run(dynamic, x0, us0, T, beta, box, D0=None, start=0):
        """``box`` = (u_min [m], u_max [m]) for a ``bounded`` program, else None."""
        global _traces
        if (box is not None) != bounded:
            raise ValueError(f"`box` must be {'(u_min, u_max)' if bounded else 'None'} for this program.")
        _traces += 1
        it = iter(dynamic)
        leaves = [next(it) if a else leaf for leaf, a in zip(static, is_array)]
        f, c, phi = jax.tree_util.tree_unflatten(treedef, leaves)
        u_min, u_max = (None, None) if box is None else box
        backend = JaxBackend(
            f, c, phi, capacity, second_order=options.second_order, blocked=blocked, u_min=u_min, u_max=u_max
        )
        carry, K, k, clamped = _iterate(backend, options, x0, us0, T, beta, D0, start)
        return _pack_meta(carry, K, k, clamped, continuation=D0 is not None)

    return jax.jit(run)


@functools.lru_cache(maxsize=PROGRAM_CACHE_SIZE)
def _zero_linearization(n: int, m: int, Tp: int) -> Derivatives:
    """Zero first derivatives of these shapes: what a padded solve that continues nothing passes."""
    z = lambda *shape: jnp.zeros(shape)  # noqa: E731
    return Derivatives(z(Tp, n, n), z(Tp, n, m), z(Tp, n), z(Tp, m), z(Tp, n, n), z(Tp, m, m), z(Tp, m, n), z(n), z(n, n))


class _Output(NamedTuple):
    """What a solve hands back to Python (not the derivatives: they stay on the device).

    meta = [running, phi, iterations, status, Trace.J [N+1], then every other Trace field
    padded to N+1], N = Options.max_iter: scalars and the trace in one buffer, so a solve
    hands back 5 arrays, not 14 (each transfer costs tens of microseconds, a noticeable share
    of a millisecond solve).
    """

    xs: Any
    us: Any
    K: Any
    k: Any
    meta: Any
    clamped: Any = None  # [Tp, m] bool: controls the gains clamp (None without limits)
    D: Any = None  # the derivatives along (xs, us): stay on the device (a continuation reuses them)


def _pack_meta(carry: _Carry, K, k, clamped=None, *, continuation: bool) -> _Output:
    """The final carry as an :class:`_Output`; with ``continuation`` its first derivatives too."""
    pad = lambda a: jnp.concatenate([jnp.asarray(a, jnp.float64), jnp.zeros(1)])  # noqa: E731
    scalars = jnp.stack([carry.running, carry.phi, carry.it, carry.status]).astype(jnp.float64)
    meta = jnp.concatenate([scalars, carry.trace.J] + [pad(a) for a in carry.trace[1:]])
    D = carry.D._replace(fxx=None, fuu=None, fux=None) if continuation else None
    return _Output(carry.xs, carry.us, K, k, meta, clamped=clamped, D=D)


def unpack_meta(meta: np.ndarray) -> tuple[float, float, int, int, Trace]:
    """The inverse of :func:`_pack_meta` on ``meta``: running, phi, iterations, status, trace."""
    running, phi, iterations, status = float(meta[0]), float(meta[1]), int(meta[2]), int(meta[3])
    return running, phi, iterations, status, Trace(*meta[4:].reshape(len(Trace._fields), -1))
