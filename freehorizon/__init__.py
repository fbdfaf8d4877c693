"""freehorizon: infinite-horizon optimal control by free-final-time trajectory optimization.

Importing this package turns on 64-bit floats in JAX (``jax_enable_x64``; through
``JAX_ENABLE_X64=1`` in the environment when JAX is not imported yet). That is a process-wide
JAX setting: after ``import freehorizon`` your own ``jnp.array(1.0)`` is float64 too. Every
solver here assumes float64 (tolerances of 1e-8 and below are not reachable in float32). Set
``JAX_ENABLE_X64=1`` yourself if you import JAX code before freehorizon.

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

import importlib
import os
import sys
import types

from freehorizon import _xla

_xla.configure()  # first: XLA reads its flags once, when the first JAX computation starts


def _enable_x64() -> None:
    """float64 in JAX: the config now when JAX is imported, else its environment variable, which
    JAX reads when it is imported (the public names below import JAX on first use)."""
    if "jax" in sys.modules:
        sys.modules["jax"].config.update("jax_enable_x64", True)
    else:
        os.environ["JAX_ENABLE_X64"] = "1"


_enable_x64()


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

# The public API, each name in the module that defines it; imported on first use (PEP 562), so
# ``import freehorizon`` itself does not import JAX (the command line checks its flags first).
_PUBLIC = {
    "Problem": "freehorizon.problem",
    "quadratic_running_cost": "freehorizon.costs",
    "quadratic_terminal_cost": "freehorizon.costs",
    "Options": "freehorizon.ilqr",
    "Solution": "freehorizon.ilqr",
    "Status": "freehorizon.ilqr",
    "solve": "freehorizon.ilqr",
    "HorizonResult": "freehorizon.horizon",
    "HorizonStatus": "freehorizon.horizon",
    "Rule": "freehorizon.horizon",
    "ZERO_ONLY": "freehorizon.horizon",
    "AUTHORS_RULE": "freehorizon.horizon",
    "ZeroStart": "freehorizon.horizon",
    "ReferenceStart": "freehorizon.horizon",
    "ConstantStart": "freehorizon.horizon",
    "RandomStart": "freehorizon.horizon",
    "corner_starts": "freehorizon.horizon",
    "first_hitting_time": "freehorizon.horizon",
    "reference_solve": "freehorizon.horizon",
    "MPC": "freehorizon.mpc",
    "run_mpc": "freehorizon.mpc",
    "Policy": "freehorizon.policy",
    "simulate": "freehorizon.simulate",
}


class _Package(types.ModuleType):
    """This package's module type: a submodule named like the public function it defines
    (``freehorizon.simulate``) does not replace that function as the package's attribute."""

    def __setattr__(self, name: str, value) -> None:
        if not (isinstance(value, types.ModuleType) and _PUBLIC.get(name) == value.__name__):
            super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str):
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'freehorizon' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})


__all__ = [
    "enable_compilation_cache",
    "small_loops",
    *_PUBLIC,
]

__version__ = "0.1.0"
