"""XLA's CPU option for small loops, set when freehorizon is imported (before JAX starts).

XLA's CPU runtime runs each operation of a loop body as a kernel of its own, at a dispatch cost
of about 0.05-0.1 us each; a backward-pass stage of a small system is a dozen such kernels, so
the sweep costs its kernel count, not its arithmetic. XLA compiles a ``while`` loop into one
kernel instead (its ``SmallWhileLoopHoistingPass``) when one iteration accesses fewer than
``xla_cpu_small_while_loop_byte_threshold`` bytes and calls no custom call (LAPACK: the m > 4
factorizations); its default, 1 KiB, admits almost none of freehorizon's sweeps. At
``SMALL_LOOP_BYTES`` the backward pass, the rollouts and the iteration loop of a small system
each become one kernel, so small solves run in a fraction of the time (the measured ratios are
in benchmarks/RESULTS.md). A loop whose iteration accesses more
(large matrices) keeps XLA's per-operation kernels, which run on several threads.

XLA reads ``XLA_FLAGS`` once per process, when the first JAX computation starts. So
``import freehorizon`` adds the option there (``--xla_backend_extra_options``), like it turns on
float64, unless

- ``XLA_FLAGS`` already sets ``xla_cpu_small_while_loop_byte_threshold`` (that value is kept),
- ``FREEHORIZON_XLA_SMALL_LOOPS=0`` is set (XLA's default stays), or
- JAX has already started: then it cannot take effect; one :class:`SmallLoopsWarning` says so
  and how to fix it, :func:`small_loops` returns False, and the solver is slower but its results
  are the same (to round-off: the one-kernel loop rounds like the per-operation one up to the
  order of operations).

The option is process-wide: it applies to the user's own JAX programs in the same process too
(their small loops become single kernels, which is what XLA does below 1 KiB already).
Subprocesses started afterwards (MuJoCo and Dask workers) inherit it through the environment.
"""

from __future__ import annotations

import os
import re
import sys
import warnings

OPTION = "xla_cpu_small_while_loop_byte_threshold"
SMALL_LOOP_BYTES = 8 * 2**20  # bytes one loop iteration may access and still be compiled as one kernel
OPT_OUT = "FREEHORIZON_XLA_SMALL_LOOPS"  # "0": leave XLA's default
_EXTRA = re.compile(r"--xla_backend_extra_options=(\S*)")


def with_small_loops(flags: str, nbytes: int = SMALL_LOOP_BYTES) -> str:
    """``flags`` (an ``XLA_FLAGS`` value) with the small-loop option at ``nbytes``, merged into an
    existing ``--xla_backend_extra_options`` list; unchanged when it already sets the option."""
    if OPTION in flags:
        return flags
    entry = f"{OPTION}={int(nbytes)}"
    found = _EXTRA.search(flags)
    if found is None:
        return " ".join(f for f in (flags.strip(), f"--xla_backend_extra_options={entry}") if f)
    merged = ",".join(v for v in (found.group(1), entry) if v)
    return flags[: found.start()] + f"--xla_backend_extra_options={merged}" + flags[found.end():]


def _jax_started() -> bool | None:
    """Whether JAX has created its backends (then XLA_FLAGS is read already); None if unknown."""
    if "jax" not in sys.modules:  # not imported: not started (and not imported here)
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge._backends)
    except (ImportError, AttributeError):
        return None


class SmallLoopsWarning(UserWarning):
    """JAX started before ``import freehorizon``: XLA runs small loops op by op (slower solves)."""


_state = {"set": False}  # whether the XLA_FLAGS that XLA reads set the option (recorded by configure)


def configure() -> None:
    """Add the small-loop option to ``XLA_FLAGS`` (module docstring); called by ``import freehorizon``."""
    flags = os.environ.get("XLA_FLAGS", "")
    if OPTION not in flags and os.environ.get(OPT_OUT, "").strip() != "0":
        started = _jax_started()
        if started:  # too late: XLA keeps the flags it read
            warnings.warn(
                "JAX ran a computation before `import freehorizon`, so XLA compiles small loops op by op "
                "and small solves run slower (results are the same). Import freehorizon before "
                f"using JAX, or start Python with XLA_FLAGS=--xla_backend_extra_options={OPTION}="
                f"{SMALL_LOOP_BYTES} (or {OPT_OUT}=0 to silence this).",
                SmallLoopsWarning,
                stacklevel=3,
            )
        elif started is False:  # None: unknown JAX internals, XLA_FLAGS left alone
            flags = with_small_loops(flags)
            os.environ["XLA_FLAGS"] = flags
    _state["set"] = OPTION in flags


def small_loops() -> bool:
    """Whether this process's XLA compiles freehorizon's small loops as single kernels: False when
    JAX had started before ``import freehorizon`` (import freehorizon first, or put
    ``--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=8388608`` in
    ``XLA_FLAGS``) or ``FREEHORIZON_XLA_SMALL_LOOPS=0`` is set and ``XLA_FLAGS`` does not set
    the option itself."""
    return _state["set"]
