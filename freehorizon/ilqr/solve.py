"""The entry points: :func:`solve` for a :class:`JaxProblem`, :func:`solve_backend` for any Backend."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from freehorizon._checks import as_vector, check_controls, check_fits, check_horizon, check_int
from freehorizon.ilqr.backend import Backend, Derivatives, JaxProblem
from freehorizon.ilqr.iterate import _iterate
from freehorizon.ilqr.options import Options
from freehorizon.ilqr.program import _Output, _pack_meta, compiled_program, unpack_meta, _zero_linearization
from freehorizon.ilqr.result import IterationRecord, Solution, Status


def solve(
    problem: JaxProblem,
    T: int,
    us_init=None,
    *,
    options: Options | None = None,
    capacity: int | None = None,
    x0=None,
    extends: Solution | None = None,
) -> Solution:
    """Solve FH-OCP at horizon ``T`` from ``problem.x0`` (or ``x0``) by iLQR.

    With control limits (``problem.u_min``, ``problem.u_max``, any finite) it is control-limited
    DDP: every control the solver applies is clamped to the box, so an initial guess outside
    it is projected onto it (``clip(us_init, u_min, u_max)``) before the first rollout, and
    the Solution's ``clamped`` [T, m] says which controls sit at a bound with the gradient
    pushing out (their rows of K are zero). Problems that differ only in their limits share
    one compiled program; without limits the unbounded program runs, unchanged.

    Args:
      problem: a :class:`JaxProblem`, e.g. a :class:`freehorizon.Problem` (its ``beta`` weights
        the stages).
      T: the horizon, an integer >= 1.
      us_init: initial controls [T, m]; zeros when omitted (both projected onto the box).
      options: :class:`Options`.
      capacity: the padded horizon the program is compiled for (>= T). Solving many horizons
        with one capacity compiles once, and such a program skips the padded stages in blocks
        of ``BLOCK`` (a short T in a long program costs about what T costs). Without it the
        program is for T alone (it compiles and runs faster at T).
      x0: start state overriding ``problem.x0`` (checked for shape and finiteness only).
      extends: a Solution of this problem, with the same options, capacity and x0, at a
        horizon <= T (a continuation in T): the solve starts from its controls padded with
        zeros (instead of ``us_init``) and reuses its derivatives on the stages they share, so
        only the new stages are linearized. The result is that of ``us_init = [extends.us, 0]``
        (the same arithmetic), one linearization cheaper.
    """
    options = _check_options(options)
    blocked = capacity is not None
    T, capacity = check_horizon(T, capacity)
    check_fits(capacity, problem.state_dim, problem.control_dim, second_order=options.second_order,
               name="capacity" if blocked else "T")
    x0 = problem.x0 if x0 is None else as_vector(x0, "x0", size=problem.state_dim)
    x0 = np.asarray(x0, np.float64)
    us_pad = _padded_controls(us_init, extends, T, problem.control_dim, capacity)
    prog, data, key = compiled_program(problem, capacity, options, blocked)
    box = (problem.u_min, problem.u_max) if problem.bounded else None
    limits = (problem.u_min, problem.u_max)
    if not blocked:  # a program for one horizon: no continuation (it would cost every solve two buffers)
        if extends is not None:
            raise ValueError("`extends` needs `capacity`: a continuation runs in a program padded for many horizons.")
        out = prog(data, x0, us_pad, np.int64(T), np.float64(problem.beta), box)
        return _to_solution(out, T, problem.beta, limits)
    D0, start = _zero_linearization(problem.state_dim, problem.control_dim, capacity), 0
    if extends is not None:
        lin = extends._linearization
        if (
            lin is None or lin.program != key or lin.data is not data or extends.T > T
            or extends.beta != problem.beta or not np.array_equal(lin.x0, x0)
            or not (np.array_equal(extends.u_min, problem.u_min) and np.array_equal(extends.u_max, problem.u_max))
        ):
            raise ValueError(
                "`extends` must be a Solution of this problem solved with the same options, capacity, "
                f"x0 and control limits, at a horizon <= T = {T}; pass its controls as `us_init` instead."
            )
        D0, start = lin.D, extends.T
    # NumPy arguments go to the compiled program directly (jnp.asarray on each costs more than the call).
    out = prog(data, x0, us_pad, np.int64(T), np.float64(problem.beta), box, D0, np.int64(start))
    return _to_solution(out, T, problem.beta, limits, _Linearization(out.D, key, data, x0))


def _check_options(options) -> Options:
    if options is None:
        return Options()
    if not isinstance(options, Options):
        raise TypeError(f"`options` must be a freehorizon.Options; got {type(options).__name__}")
    return options


def _padded_controls(us_init, extends: Solution | None, T: int, m: int, capacity: int) -> np.ndarray:
    """The initial controls [capacity, m]: ``us_init`` (or ``extends.us``, or zeros) then zeros."""
    if extends is not None:
        if us_init is not None:
            raise ValueError("Pass `us_init` or `extends`, not both: `extends` starts from its own controls.")
        us_init = np.zeros((T, m))
        us_init[: min(T, extends.us.shape[0])] = extends.us[:T]
    us_init = np.zeros((T, m)) if us_init is None else check_controls(us_init, "us_init", T=T, m=m)
    us_pad = np.zeros((capacity, m))
    us_pad[:T] = us_init
    return us_pad


class _Linearization(NamedTuple):
    """What a continuation needs of a solve: its first derivatives, and what they belong to."""

    D: Derivatives  # first derivatives only: the curvature is recomputed when a DDP phase starts
    program: Any  # the compiled program's cache key (solve), or the backend (solve_backend)
    data: Any  # the program's captured data (None for a backend)
    x0: np.ndarray


def solve_backend(
    backend: Backend, x0, T: int, us_init, *, beta: float = 1.0, options: Options | None = None,
    previous: Derivatives | None = None, start: int = 0,
) -> Solution:
    """The same iLQR over any :class:`Backend` (e.g. MuJoCo's C library), driven from Python.

    x0 [nx] is the backend's start state; ``us_init`` [T, m] is padded to ``backend.capacity``
    (and projected onto the box of a backend with limits, ``backend.u_min``, ``backend.u_max``);
    ``K`` of the result acts on the backend's tangent space. ``previous``, ``start``: a
    continuation, as for :func:`solve`'s ``extends``: ``previous`` holds the derivatives
    (``Solution._linearization.D`` of a solve by this function) along a plan whose stages
    k < ``start`` are those of the rollout of ``us_init``, which the caller guarantees; the
    backend may take those stages from it. The result's ``_linearization`` holds its own.
    """
    options = _check_options(options)
    T = check_int(T, "T")
    if T > backend.capacity:
        raise ValueError(f"`T` must lie in [1, backend.capacity = {backend.capacity}]; got {T}")
    us_init = np.asarray(us_init, dtype=np.float64)
    if us_init.ndim != 2:
        raise ValueError(f"`us_init` must have shape (T, m) with T = {T}; got {us_init.shape}.")
    us_pad = np.zeros((backend.capacity, us_init.shape[1]))
    us_pad[:T] = check_controls(us_init, "us_init", T=T, m=us_init.shape[1])
    start = check_int(start, "start", min=0)
    x0 = as_vector(x0, "x0")
    out = _pack_meta(*_iterate(backend, options, x0, us_pad, T, beta, previous, start), continuation=True)
    u_min = getattr(backend, "u_min", None)
    limits = (None, None) if u_min is None else (np.asarray(u_min, np.float64), np.asarray(backend.u_max, np.float64))
    return _to_solution(out, T, beta, limits, _Linearization(out.D, backend, None, np.asarray(x0, np.float64)))


def _to_solution(out: _Output, T: int, beta: float, limits, linearization: _Linearization | None = None) -> Solution:
    """The Solution of a program's (or a backend's) output; ``limits`` = (u_min, u_max), None: open."""
    # not D: it stays on the device. np.asarray per array, not jax.device_get: on a CPU that
    # copies each buffer at once, where device_get's asynchronous copies cost more per array.
    c = _Output(*(None if a is None else np.asarray(a) for a in out[:6]))
    running, phi, iterations, status, rows = unpack_meta(c.meta)
    trace = tuple(
        IterationRecord(
            iteration=i,
            cost=float(rows.J[i]),
            mu=float(rows.mu[i]),
            alpha=float(rows.alpha[i]),
            expected_decrease=float(rows.expected[i]),
            accepted=bool(rows.accepted[i]),
            second_order=bool(rows.ddp[i]),
            curvature=bool(rows.curvature[i]),
            trials=int(rows.trials[i]),
            extrapolated=bool(rows.extrapolated[i]),
        )
        for i in range(iterations)
    )
    return Solution(
        xs=np.asarray(c.xs)[: T + 1],
        us=np.asarray(c.us)[:T],
        K=np.asarray(c.K)[:T],
        k=np.asarray(c.k)[:T],
        clamped=None if c.clamped is None else np.asarray(c.clamped)[:T],
        u_min=limits[0],
        u_max=limits[1],
        running_cost=running,
        terminal_cost=phi,
        total_cost=running + beta**T * phi,
        T=T,
        beta=float(beta),
        iterations=iterations,
        status=Status(status),
        trace=trace,
        _linearization=linearization,
    )
