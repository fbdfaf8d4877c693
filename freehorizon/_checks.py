"""Argument validation, in one place: every public entry point checks its inputs here.

Each check returns the value in its canonical type (float64 arrays, Python ints and floats) or
raises a ``ValueError`` (``TypeError`` for a wrong kind of object) whose message names the
argument in backquotes and says what to pass instead. Hot loops call the solvers' private
paths, which skip these checks.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np


def as_vector(value, name: str, *, size: int | None = None) -> np.ndarray:
    """A finite float64 vector [n] (of length ``size`` when given); complex values are refused."""
    if np.iscomplexobj(value):
        raise ValueError(f"`{name}` must be real; got a complex vector {value!r}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"`{name}` must be a vector of numbers; got {value!r}") from exc
    if arr.ndim != 1:
        raise ValueError(f"`{name}` must be 1-D (shape [n]); got shape {arr.shape}. Pass a flat vector.")
    if size is not None and arr.shape[0] != size:
        raise ValueError(f"`{name}` must have length {size}; got length {arr.shape[0]}.")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"`{name}` contains NaN or inf: {arr}. Pass finite values.")
    return arr


def check_scalar(value, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """A finite float (> 0 when ``positive``, >= 0 when ``nonnegative``).

    Bools and strings are refused (``M=True`` is not a level, ``"0.1"`` is not a number), as are
    arrays with more than one element.
    """
    if isinstance(value, (bool, np.bool_, str, bytes)) or np.ndim(value) != 0:
        raise ValueError(f"`{name}` must be a real number; got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"`{name}` must be a real number; got {value!r}") from exc
    if not np.isfinite(out):
        raise ValueError(f"`{name}` must be finite; got {out}.")
    if positive and out <= 0:
        raise ValueError(f"`{name}` must be > 0; got {out}. Choose a positive value.")
    if nonnegative and out < 0:
        raise ValueError(f"`{name}` must be >= 0; got {out}.")
    return out


def check_int(value, name: str, *, min: int = 1, max: int | None = None) -> int:  # noqa: A002 - the bounds
    """An integer in [``min``, ``max``] (bools are refused: ``True`` is not a horizon)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"`{name}` must be an integer >= {min}; got {value!r}")
    if value < min:
        raise ValueError(f"`{name}` must be an integer >= {min}; got {value!r}")
    if max is not None and value > max:
        raise ValueError(f"`{name}` must be an integer <= {max}; got {value!r}")
    return int(value)


def check_bool(value, name: str) -> bool:
    """A bool (``True``/``False`` or a NumPy bool): a string such as ``"no"`` is truthy, so refused."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"`{name}` must be True or False; got {value!r}")
    return bool(value)


def check_beta(value, name: str = "beta") -> float:
    """A discount factor in (0, 1]; 1 means undiscounted."""
    beta = check_scalar(value, name)
    if not 0.0 < beta <= 1.0:
        raise ValueError(f"`{name}` must lie in (0, 1]; got {beta}. Use 1 for no discount.")
    return beta


def check_choice(value, name: str, choices: Iterable[str]) -> str:
    """One of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"`{name}` must be one of {', '.join(repr(c) for c in choices)}; got {value!r}")
    return value


def check_horizon(T, capacity=None) -> tuple[int, int]:
    """(T, capacity) as ints: T >= 1 and capacity >= T (default T)."""
    T = check_int(T, "T")
    if capacity is None:
        return T, T
    return T, check_int(capacity, "capacity", min=T)


def check_controls(us, name: str, *, T: int, m: int) -> np.ndarray:
    """Finite float64 controls of shape [T, m]."""
    us = np.asarray(us, dtype=np.float64)
    if us.shape != (T, m):
        raise ValueError(f"`{name}` must have shape (T, m) = ({T}, {m}); got {us.shape}.")
    if not np.all(np.isfinite(us)):
        raise ValueError(f"`{name}` contains NaN or inf; pass finite controls.")
    return us


def check_bounds(u_min, u_max, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Control box limits (u_min [m], u_max [m]) as float64 arrays; None is unbounded (-inf / +inf).

    A scalar applies to every control; +-inf leaves a side open; NaN, a wrong shape or
    u_min > u_max is refused (u_min == u_max fixes that control).
    """
    out = []
    for value, name, default in ((u_min, "u_min", -np.inf), (u_max, "u_max", np.inf)):
        if value is None:
            out.append(np.full(m, default))
            continue
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"`{name}` must be a number or a vector of {m} numbers; got {value!r}") from exc
        if arr.ndim == 0:
            arr = np.full(m, float(arr))
        if arr.shape != (m,):
            raise ValueError(f"`{name}` must have shape ({m},) (one limit per control); got shape {arr.shape}.")
        if np.any(np.isnan(arr)):
            raise ValueError(f"`{name}` contains NaN: {arr}. Use -inf / inf for an open side.")
        out.append(arr)
    lo, hi = out
    if np.any(lo > hi):
        bad = np.flatnonzero(lo > hi)
        raise ValueError(
            f"`u_min` must be <= `u_max` for every control; controls {bad.tolist()} have "
            f"u_min {lo[bad].tolist()} > u_max {hi[bad].tolist()}."
        )
    if np.any(lo == np.inf) or np.any(hi == -np.inf):
        raise ValueError("`u_min` may not be +inf nor `u_max` -inf: no control would be admissible.")
    return lo, hi


def weight_matrix(W, name: str, size: int | None = None, *, definite: bool = False) -> np.ndarray:
    """A symmetric PSD (PD when ``definite``) float64 matrix; a 1-D input is the diagonal."""
    if np.iscomplexobj(W):
        raise ValueError(f"`{name}` must be real; got a complex array.")
    try:
        W = np.asarray(W, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"`{name}` must be a matrix of numbers; got {W!r}") from exc
    if W.ndim == 1:
        W = np.diag(W)
    if W.ndim != 2 or W.shape[0] != W.shape[1]:
        raise ValueError(f"`{name}` must be a square matrix or a diagonal vector; got shape {W.shape}.")
    if size is not None and W.shape[0] != size:
        raise ValueError(f"`{name}` must be {size}x{size} to match the target; got {W.shape}.")
    if not np.all(np.isfinite(W)):
        raise ValueError(f"`{name}` contains NaN or inf.")
    if not np.allclose(W, W.T, rtol=1e-12, atol=1e-12):
        raise ValueError(f"`{name}` must be symmetric; use 0.5 * (W + W.T).")
    eig = np.linalg.eigvalsh(W)
    tol = 1e-12 * max(1.0, float(np.max(np.abs(eig))))
    if definite and eig.min() <= tol:
        raise ValueError(
            f"`{name}` must be positive definite (smallest eigenvalue {eig.min():.3g}); "
            "add a small multiple of the identity."
        )
    if eig.min() < -tol:
        raise ValueError(
            f"`{name}` must be positive semidefinite; its smallest eigenvalue is {eig.min():.3g}."
        )
    return W


# -- sizes: what the solver allocates for a padded horizon, against what the machine has
FIT_COPIES = 3  # copies of the per-stage arrays a solve holds: its arguments, its outputs, the loop's working set
FIT_UNCHECKED_BYTES = 256 * 2**20  # estimates below this are not checked against the machine (no file read)


def solver_bytes(capacity: int, n: int, m: int, *, second_order: bool, batch: int = 1) -> int:
    """An upper estimate of the bytes one solve at padded horizon ``capacity`` allocates.

    Per stage (float64): the derivatives fx [n, n], fu [n, m], cx [n], cu [m], cxx [n, n],
    cuu [m, m], cux [m, n]; with ``second_order`` also fxx [n, n, n], fuu [n, m, m],
    fux [n, m, n]; the plan xs [n], us [m], the gains K [m, n], k [m]; the line search's
    ``batch`` trial plans [batch, n + m]. A solve holds about ``FIT_COPIES`` of these (its
    arguments, its outputs and the loop's working set); XLA's own memory analysis of the
    compiled car program (n = 4, m = 2) gives 0.9x (Gauss-Newton) and 0.8x (DDP) of this
    estimate per stage.
    """
    first = n * n + n * m + n + m + n * n + m * m + m * n
    second = n * n * n + n * m * m + n * m * n if second_order else 0
    plan = n + m + m * n + m + batch * (n + m)
    return FIT_COPIES * 8 * (capacity + 1) * (first + second + plan)


def available_memory() -> int | None:
    """Bytes the solver's arrays can use: the accelerator's free memory when JAX reports it
    (a GPU), else the host's ``MemAvailable`` (/proc/meminfo, or ``os.sysconf``); None when
    neither is known."""
    try:
        import jax

        stats = jax.local_devices()[0].memory_stats()
    except Exception:  # noqa: BLE001 - no device statistics: fall back to the host's memory
        stats = None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import os

        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_fits(capacity: int, n: int, m: int, *, second_order: bool, batch: int = 1, name: str = "capacity",
               available: int | None = None) -> int:
    """Refuse a padded horizon whose solver arrays (:func:`solver_bytes`) exceed the memory
    available (``available`` bytes, default :func:`available_memory`); return the estimate.

    Estimates under ``FIT_UNCHECKED_BYTES`` pass without reading the machine's memory (a solve
    in a search's hot loop costs no file read). The error names ``name`` (the argument that set
    the capacity: ``T_max`` for a search) and the largest capacity that would fit.
    """
    need = solver_bytes(capacity, n, m, second_order=second_order, batch=batch)
    if need < FIT_UNCHECKED_BYTES and available is None:
        return need
    free = available_memory() if available is None else int(available)
    if free is None or need <= free:
        return need
    def largest(second: bool) -> int:
        per_stage = solver_bytes(1, n, m, second_order=second, batch=batch) / 2
        return max(int(free // per_stage) - 1, 0)

    gib = 2.0**30
    if second_order:
        fix = f"at most about {largest(True)} here, or {largest(False)} with Options(second_order=False)"
    else:
        fix = f"at most about {largest(False)} here"
    raise ValueError(
        f"`{name}` = {capacity} needs about {need / gib:.3g} GiB for the solver's arrays "
        f"({capacity} stages of n = {n} states, m = {m} controls"
        f"{', DDP second derivatives [n, n, n] included' if second_order else ''}), more than the "
        f"{free / gib:.3g} GiB available: choose a smaller `{name}` ({fix})."
    )
