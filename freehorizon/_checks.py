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
    """A finite float64 vector [n] (of length ``size`` when given)."""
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


def check_scalar(value, name: str, *, positive: bool = False) -> float:
    """A finite float (> 0 when ``positive``)."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"`{name}` must be a real number; got {value!r}") from exc
    if not np.isfinite(out):
        raise ValueError(f"`{name}` must be finite; got {out}.")
    if positive and out <= 0:
        raise ValueError(f"`{name}` must be > 0; got {out}. Choose a positive value.")
    return out


def check_int(value, name: str, *, min: int = 1) -> int:  # noqa: A002 - reads as the bound it is
    """An integer >= ``min`` (bools are refused: ``True`` is not a horizon)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"`{name}` must be an integer >= {min}; got {value!r}")
    if value < min:
        raise ValueError(f"`{name}` must be an integer >= {min}; got {value!r}")
    return int(value)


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
    W = np.asarray(W, dtype=np.float64)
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
