"""freehorizon: infinite-horizon optimal control by free-final-time trajectory optimization.

Importing this package turns on 64-bit floats in JAX (``jax_enable_x64``). That is a
process-wide JAX setting: after ``import freehorizon`` your own ``jnp.array(1.0)`` is float64
too. Every solver here assumes float64 (tolerances of 1e-8 and below are not reachable in
float32). Set ``JAX_ENABLE_X64=1`` yourself if you import JAX code before freehorizon.

Compilation: each solver program (one per system structure, padded horizon and Options) is
compiled by XLA on first use, a few seconds each. :func:`enable_compilation_cache` keeps the
compiled programs on disk so that the next process skips that; the command line turns it on
(``~/.cache/freehorizon/jax``; ``FREEHORIZON_CACHE_DIR`` moves it, an empty value turns it off).
The library itself never writes to disk unless asked.

Small loops: importing this package also sets XLA's CPU option that compiles a loop with a
small iteration into one kernel (``XLA_FLAGS``; :mod:`freehorizon._xla`), which halves the time
of small solves. It too is process-wide and only takes effect when freehorizon is imported
before JAX runs its first computation; ``freehorizon.small_loops()`` says whether it did, and
``FREEHORIZON_XLA_SMALL_LOOPS=0`` keeps XLA's default.
"""

from freehorizon import _xla

_xla.configure()  # first: XLA reads its flags once, when the first JAX computation starts

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


def enable_compilation_cache(path=None) -> str | None:
    """Keep XLA's compiled solver programs in ``path`` across processes (JAX's persistent cache).

    ``path`` defaults to ``$FREEHORIZON_CACHE_DIR``, else ``$XDG_CACHE_HOME/freehorizon/jax``
    (``~/.cache/freehorizon/jax``). An empty ``FREEHORIZON_CACHE_DIR`` disables it. Returns the
    folder used, or None when disabled. JAX keys entries on the program, its version and flags,
    so a stale entry is never used; every entry carries a SHA-256 checked on each read, so a
    truncated, corrupt or swapped entry is deleted and recompiled (:mod:`freehorizon.cache`).
    A folder that cannot be created or written turns the cache off with one
    :class:`freehorizon.cache.CacheWarning`. Deleting the folder is always safe.
    """
    from freehorizon import cache

    return cache.enable(path)


from freehorizon._xla import small_loops  # noqa: E402
from freehorizon.problem import Problem  # noqa: E402
from freehorizon.costs import quadratic_running_cost, quadratic_terminal_cost  # noqa: E402
from freehorizon.ilqr import Options, Solution, Status, solve  # noqa: E402
from freehorizon.horizon import (  # noqa: E402
    HorizonResult,
    HorizonStatus,
    Rule,
    ZERO_ONLY,
    AUTHORS_RULE,
    ZeroStart,
    ReferenceStart,
    ConstantStart,
    RandomStart,
    corner_starts,
    first_hitting_time,
    reference_solve,
)
from freehorizon.mpc import MPC, run_mpc  # noqa: E402
from freehorizon.policy import Policy  # noqa: E402
from freehorizon.simulate import simulate  # noqa: E402

__all__ = [
    "enable_compilation_cache",
    "small_loops",
    "Problem",
    "quadratic_running_cost",
    "quadratic_terminal_cost",
    "Options",
    "Solution",
    "Status",
    "solve",
    "HorizonResult",
    "HorizonStatus",
    "Rule",
    "ZERO_ONLY",
    "AUTHORS_RULE",
    "ZeroStart",
    "ReferenceStart",
    "ConstantStart",
    "RandomStart",
    "corner_starts",
    "first_hitting_time",
    "reference_solve",
    "MPC",
    "run_mpc",
    "Policy",
    "simulate",
]

__version__ = "0.1.0"
