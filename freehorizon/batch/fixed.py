"""FH-OCP at one horizon T from many starts at once: one compiled iLQR program vmapped over x0.

For starts x0s [N, n] and a JAX Problem, :func:`solve_fixed` returns, per start i, what

    freehorizon.solve(problem, T, us_init[i], x0=x0s[i], options=options)

returns (min over us [T, m] of sum_{k<T} beta^k c(xs[k], us[k]) + beta^T phi(xs[T]),
xs[0] = x0s[i]), computed for ``lanes`` starts at a time in one program: the program of one
horizon (capacity T) that :func:`freehorizon.ilqr.solve` runs, under ``jax.vmap``. Its
iteration is a ``while_loop`` per lane; vmapped, the loop runs until the lane that needs the
most iterations stops, and the other lanes keep their plans from the iteration they stopped at
(their carry no longer changes), so every lane's result is that lane's own solve. The numbers
agree with one solve per start to round-off, not bit for bit: XLA compiles the batched
arithmetic (broadcast products, reductions) into other kernels.

The batch pays, per lane, the iterations of its slowest lane and, inside each iteration, the
branches a single solve skips (``lax.cond`` becomes a select under vmap: the DDP curvature and
both backward sweeps are computed at every iteration). On a CPU that costs more than it saves:
one solve's loops are single kernels there (freehorizon._xla), and the batched steps are no
cheaper per lane, while the slowest lane sets the iterations (benchmarks/batch_unicycle.py:
1,000 unicycle starts at T = 200, 16 lanes 6.9 s against 1.2 s for one solve per start). It is
the layout for an accelerator, where one lane is bound by kernel launches.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from freehorizon._checks import check_controls, check_fits, check_int
from freehorizon.ilqr import Options, Status
from freehorizon.ilqr.program import compiled_program, unpack_meta, program_cache
from freehorizon.problem import Problem

LANES = 16  # starts per compiled call: a call runs at its slowest lane's iteration count (benchmarks/batch_unicycle.py)


@dataclasses.dataclass(frozen=True)
class FixedBatch:
    """Per start i: the plan xs [N, T+1, n], us [N, T, m], its costs and the solver's status.

    ``running`` = sum_{k<T} beta^k c, ``phi`` = phi(xs[T]), ``total`` = running + beta^T phi;
    ``status`` holds :class:`freehorizon.ilqr.Status` values (``converged`` says which are CONVERGED).
    """

    T: int
    xs: np.ndarray
    us: np.ndarray
    running: np.ndarray
    phi: np.ndarray
    total: np.ndarray
    iterations: np.ndarray
    status: np.ndarray

    @property
    def converged(self) -> np.ndarray:
        return self.status == Status.CONVERGED.value


@program_cache
def _vmapped(program):
    """``program`` (a compiled solver of one horizon) vmapped over (x0, us0), jitted."""
    return jax.jit(jax.vmap(program, in_axes=(None, 0, 0, None, None, None)))


def solve_fixed(problem: Problem, T: int, x0s, us_init=None, *, options: Options | None = None,
                lanes: int = LANES) -> FixedBatch:
    """FH-OCP at horizon T from each start of x0s [N, n] (module docstring).

    Args:
      problem: a JAX :class:`~freehorizon.problem.Problem` (its x0 is replaced by each start).
      T: the horizon (>= 1).
      x0s: finite starts [N, n].
      us_init: initial controls [T, m] for every start, or [N, T, m] per start; zeros by default.
      options: iLQR Options.
      lanes: starts per compiled call (the last call is padded with copies of its last start).
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"`problem` must be a freehorizon.Problem (a JAX system); got {type(problem).__name__}. "
                        "Other systems solve one start at a time (system.solve).")
    options = Options() if options is None else options
    if not isinstance(options, Options):
        raise TypeError(f"`options` must be a freehorizon.Options; got {type(options).__name__}")
    T = check_int(T, "T")
    lanes = check_int(lanes, "lanes")
    n, m = problem.state_dim, problem.control_dim
    x0s = np.asarray(x0s, dtype=np.float64)
    if x0s.ndim != 2 or x0s.shape[1] != n or x0s.shape[0] < 1:
        raise ValueError(f"`x0s` must have shape (N, {n}) with N >= 1; got {x0s.shape}.")
    if not np.all(np.isfinite(x0s)):
        raise ValueError("`x0s` contains NaN or inf; pass finite starts (freehorizon.batch.solve_chunk marks "
                         "such starts INVALID instead).")
    N = x0s.shape[0]
    if us_init is None:
        us0 = np.zeros((N, T, m))
    else:
        us = np.asarray(us_init, dtype=np.float64)
        us0 = np.stack([check_controls(u, "us_init", T=T, m=m) for u in (us if us.ndim == 3 else [us] * N)])
        if us0.shape[0] != N:
            raise ValueError(f"`us_init` must have shape (T, m) or (N, T, m) = ({N}, {T}, {m}); got {us.shape}.")
    check_fits(T * min(lanes, N), n, m, second_order=options.second_order, name="T * lanes")
    program, data, _ = compiled_program(problem, T, options)  # the program freehorizon.solve runs at horizon T
    run = _vmapped(program)
    box = (problem.u_min, problem.u_max) if problem.bounded else None
    parts = []
    for lo in range(0, N, lanes):
        x, u = x0s[lo: lo + lanes], us0[lo: lo + lanes]
        k = x.shape[0]
        if k < lanes and N > lanes:  # a full-width last call: the compiled shape stays one
            x = np.concatenate([x, np.repeat(x[-1:], lanes - k, axis=0)])
            u = np.concatenate([u, np.repeat(u[-1:], lanes - k, axis=0)])
        out = run(data, x, u, np.int64(T), np.float64(problem.beta), box)
        xs, us, meta = jax.device_get((out.xs, out.us, out.meta))
        parts.append((xs[:k], us[:k], meta[:k]))
    xs = np.concatenate([p[0] for p in parts])[:, : T + 1]
    us = np.concatenate([p[1] for p in parts])[:, :T]
    meta = np.concatenate([p[2] for p in parts])
    unpacked = [unpack_meta(row) for row in meta]
    running = np.array([u[0] for u in unpacked])
    phi = np.array([u[1] for u in unpacked])
    return FixedBatch(
        T=T, xs=xs, us=us, running=running, phi=phi, total=running + problem.beta**T * phi,
        iterations=np.array([u[2] for u in unpacked], dtype=np.int64),
        status=np.array([u[3] for u in unpacked], dtype=np.int64),
    )

