"""What a batch of AC-OCP searches returns: arrays over N initial states.

For starts x0s [N, n], :class:`BatchResult` holds, per start i, what
``first_hitting_time(problem.replace(x0=x0s[i]), T_max, rule=rule, options=options)`` returns:

    T_star [N]      the first hitting time (-1 where Omega_M was not reached)
    J_M [N]         the AC-OCP cost at T* (NaN where not reached)
    phi_T_star [N]  phi(x_T*) (NaN where not reached)
    status [N]      BatchStatus codes (``statuses`` gives the enum members)
    iterations [N]  iLQR iterations over every horizon the search solved for that start
    plans           optionally the controls us [T*_i, m] per start (None where not reached)

A start that is not a finite vector of the right size is ``BatchStatus.INVALID`` and leaves the
others intact. When the starts are a regular grid (:class:`GridSpec`),
:meth:`BatchResult.value_function` interpolates J^M over it.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import os
from typing import Callable

import numpy as np

from freehorizon.horizon.result import HorizonStatus


class BatchStatus(enum.Enum):
    """A start's outcome: the search's :class:`HorizonStatus`, or INVALID (the start itself is bad)."""

    REACHED = "reached"
    NOT_REACHED = "not_reached"
    UNCONVERGED = "unconverged"
    CHEAPER_FOUND = "cheaper_found"
    SOLVER_FAILED = "solver_failed"
    INVALID = "invalid"

    @classmethod
    def of(cls, status: HorizonStatus) -> "BatchStatus":
        return cls[status.name]

    @property
    def code(self) -> int:
        """The int stored in ``BatchResult.status`` (the member's position)."""
        return list(BatchStatus).index(self)

    @property
    def message(self) -> str:
        if self is BatchStatus.INVALID:
            return ("The start is not a finite vector of the problem's state size (NaN, inf or a wrong "
                    "length): it was not solved. Fix that row of `x0s`.")
        return HorizonStatus[self.name].message


RESULT_ARRAYS = 5  # T_star, J_M, phi_T_star, status, iterations: one 8-byte number each per start


def memory_bytes() -> int:
    """This machine's physical memory in bytes."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def check_grid_size(shape: tuple[int, ...], state_dim: int, name: str = "values") -> None:
    """Refuse (a ValueError naming ``name``) a grid whose starts [prod(shape), n] and result
    arrays alone, 8 bytes a number, would exceed this machine's memory: checked before anything
    of that size is allocated, so a mistyped size is one error, not a MemoryError."""
    starts = math.prod(int(k) for k in shape)
    need = starts * (state_dim + RESULT_ARRAYS) * 8
    have = memory_bytes()
    if need > have:
        raise ValueError(f"`{name}`: a grid of {' x '.join(str(int(k)) for k in shape)} = {starts:.3g} starts needs "
                         f"{need / 1e9:.3g} GB for its arrays alone, more than this machine's {have / 1e9:.3g} GB of "
                         "memory; use fewer points per axis.")


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """A regular grid of starts: ``axes[j]`` (its state index ``dims[j]``) varies over ``values[j]``;
    the other state coordinates are those of ``base`` [n]. Starts are ordered as
    ``itertools.product(*values)`` (the last axis fastest), so arrays reshape to ``shape``."""

    dims: tuple[int, ...]
    values: tuple[np.ndarray, ...]
    base: np.ndarray
    names: tuple[str, ...] = ()

    def __post_init__(self):
        if len(self.dims) != len(self.values) or not self.dims:
            raise ValueError("`dims` and `values` must have the same, nonzero length.")
        object.__setattr__(self, "values", tuple(np.asarray(v, dtype=np.float64) for v in self.values))
        for j, v in enumerate(self.values):
            if v.ndim != 1 or v.size < 2 or not np.all(np.diff(v) > 0):
                raise ValueError(f"`values[{j}]` must be a strictly increasing vector of >= 2 points.")
        object.__setattr__(self, "base", np.asarray(self.base, dtype=np.float64))
        check_grid_size(self.shape, self.base.size)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(v.size for v in self.values)

    def starts(self) -> np.ndarray:
        """The starts [prod(shape), n] in product order."""
        mesh = np.meshgrid(*self.values, indexing="ij")
        x0s = np.tile(self.base, (mesh[0].size, 1))
        for d, axis in zip(self.dims, mesh):
            x0s[:, d] = axis.ravel()
        return x0s


@dataclasses.dataclass(frozen=True)
class ValueFunction:
    """J^M(x) interpolated (linearly) on a grid of starts: an approximation.

    ``loo_error`` is the leave-one-out estimate of the interpolation error: for each interior grid
    point whose neighbours along every axis were reached, |J^M - the value interpolated from its
    two neighbours| (per axis, the largest), summarized as ``loo_error["median"]`` and ``["max"]``.
    Points outside the grid, or in cells with an unreached corner, give NaN.
    """

    grid: GridSpec
    J: np.ndarray = dataclasses.field(repr=False)  # [*grid.shape]
    loo_error: dict
    _interp: Callable = dataclasses.field(repr=False, compare=False)

    def __call__(self, x) -> np.ndarray | float:
        """J^M at states x [n] or [k, n] (only the grid's coordinates are read)."""
        x = np.asarray(x, dtype=np.float64)
        pts = x[..., list(self.grid.dims)]
        out = self._interp(pts)
        return float(np.asarray(out).reshape(-1)[0]) if x.ndim == 1 else out


@dataclasses.dataclass(frozen=True)
class BatchResult:
    """The searches of N starts (module docstring); arrays are read-only views."""

    x0s: np.ndarray  # [N, n]
    T_star: np.ndarray  # [N] int, -1 where not reached
    J_M: np.ndarray  # [N] float, NaN where not reached
    phi_T_star: np.ndarray  # [N]
    status: np.ndarray  # [N] int BatchStatus codes
    iterations: np.ndarray  # [N] int
    T_max: int
    M: float
    beta: float
    grid: GridSpec | None = None
    plans: tuple | None = dataclasses.field(default=None, repr=False, compare=False)

    def __post_init__(self):
        N = self.x0s.shape[0]
        for name in ("T_star", "J_M", "phi_T_star", "status", "iterations"):
            a = np.asarray(getattr(self, name))
            if a.shape != (N,):
                raise ValueError(f"`{name}` must have shape ({N},); got {a.shape}")
            a = a.copy()
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.grid is not None and int(np.prod(self.grid.shape)) != N:
            raise ValueError(f"`grid` has {int(np.prod(self.grid.shape))} points but there are {N} starts.")

    def __len__(self) -> int:
        return int(self.x0s.shape[0])

    @property
    def statuses(self) -> tuple[BatchStatus, ...]:
        members = list(BatchStatus)
        return tuple(members[int(c)] for c in self.status)

    @property
    def reached(self) -> np.ndarray:
        """[N] bool: the start's search reached Omega_M (T* found)."""
        return self.T_star >= 0

    def counts(self) -> dict[str, int]:
        """How many starts ended in each status (names as keys)."""
        members = list(BatchStatus)
        return {s.name: int(np.sum(self.status == members.index(s))) for s in BatchStatus}

    def on_grid(self, name: str) -> np.ndarray:
        """The array ``name`` ("T_star", "J_M", ...) reshaped to ``grid.shape``."""
        if self.grid is None:
            raise ValueError("This batch was not run on a grid (`grid` is None): there is no shape to give.")
        return np.asarray(getattr(self, name)).reshape(self.grid.shape)

    def value_function(self) -> ValueFunction:
        """J^M(x) on the grid by scipy's RegularGridInterpolator (linear), with its leave-one-out error."""
        from scipy.interpolate import RegularGridInterpolator

        J = self.on_grid("J_M").astype(np.float64)
        interp = RegularGridInterpolator(self.grid.values, J, method="linear", bounds_error=False, fill_value=np.nan)
        return ValueFunction(self.grid, J, _leave_one_out(self.grid, J), interp)


def _leave_one_out(grid: GridSpec, J: np.ndarray) -> dict:
    """Per interior point, the largest over axes of |J - linear interpolation from its two neighbours|."""
    errors = np.full(J.shape, np.nan)
    for axis, v in enumerate(grid.values):
        lo = [slice(None)] * J.ndim
        mid = [slice(None)] * J.ndim
        hi = [slice(None)] * J.ndim
        lo[axis], mid[axis], hi[axis] = slice(0, -2), slice(1, -1), slice(2, None)
        w = (v[1:-1] - v[:-2]) / (v[2:] - v[:-2])
        shape = [1] * J.ndim
        shape[axis] = -1
        w = w.reshape(shape)
        est = (1 - w) * J[tuple(lo)] + w * J[tuple(hi)]
        err = np.abs(J[tuple(mid)] - est)
        region = errors[tuple(mid)]
        errors[tuple(mid)] = np.fmax(region, err)
    finite = errors[np.isfinite(errors)]
    if finite.size == 0:
        return {"points": 0, "median": float("nan"), "max": float("nan")}
    return {"points": int(finite.size), "median": float(np.median(finite)), "max": float(np.max(finite))}
