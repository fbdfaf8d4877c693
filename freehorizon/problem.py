"""The optimal control problem, stated once.

A :class:`Problem` holds everything the paper's problems need (paper Section II-IV):

    IH-OCP    J*(x0)   = min_{u_0, u_1, ...}  sum_{k>=0} beta^k c(x_k, u_k)
    FH-OCP    J^T(x0)  = min_{u_0..u_{T-1}}   sum_{k<T} beta^k c(x_k, u_k) + beta^T phi(x_T)
    AC-OCP    J^M(x0)  = min_{T, u}           sum_{k<T} beta^k c(x_k, u_k) + beta^T max(phi(x_T), M)
                                              subject to x_T in Omega_M = {x : phi(x) <= M}
    all with  x_{k+1} = f(x_k, u_k),  x_0 = x0.

``dynamics`` is f, ``running_cost`` is c, ``terminal_cost`` is phi (its own slot: the horizon
never hides inside the running cost), ``M`` sizes the terminal set and ``beta`` is the
discount of D-ACOCP (1 means undiscounted). The horizon T is *not* part of the problem: it is
what the solvers vary.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array


def as_vector(value, name: str, *, size: int | None = None) -> np.ndarray:
    """A finite float64 vector, or a ValueError that names ``name``."""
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
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"`{name}` must be a real number; got {value!r}") from exc
    if not np.isfinite(out):
        raise ValueError(f"`{name}` must be finite; got {out}.")
    if positive and out <= 0:
        raise ValueError(f"`{name}` must be > 0; got {out}. Choose a positive value.")
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """f, c, phi, x0 and the sizes of the problem; see the module docstring for the math.

    Args:
      dynamics: ``f(x [n], u [m]) -> x_next [n]``, JAX-traceable.
      running_cost: ``c(x [n], u [m]) -> scalar``, JAX-traceable, twice differentiable.
      terminal_cost: ``phi(x [n]) -> scalar``, JAX-traceable, twice differentiable.
      x0: initial state ``[n]``.
      control_dim: m, the number of inputs.
      M: the terminal-set level, Omega_M = {phi <= M}; must be > 0.
      beta: discount in (0, 1]; 1 is the undiscounted AC-OCP.
      name: a label used in reports.

    Construction evaluates f, c and phi once at ``(x0, 0)`` and raises a ``ValueError`` that
    names the argument when a shape is wrong or a value is not finite.
    """

    dynamics: Callable[[Array, Array], Array]
    running_cost: Callable[[Array, Array], Array]
    terminal_cost: Callable[[Array], Array]
    x0: np.ndarray
    _: dataclasses.KW_ONLY
    control_dim: int
    M: float
    beta: float = 1.0
    name: str = "problem"

    def __post_init__(self):
        for fname in ("dynamics", "running_cost", "terminal_cost"):
            if not callable(getattr(self, fname)):
                raise TypeError(f"`{fname}` must be callable; got {getattr(self, fname)!r}")
        x0 = as_vector(self.x0, "x0")
        object.__setattr__(self, "x0", x0)
        if not isinstance(self.control_dim, (int, np.integer)) or self.control_dim < 1:
            raise ValueError(f"`control_dim` must be a positive integer; got {self.control_dim!r}")
        object.__setattr__(self, "control_dim", int(self.control_dim))
        object.__setattr__(self, "M", check_scalar(self.M, "M", positive=True))
        beta = check_scalar(self.beta, "beta")
        if not 0.0 < beta <= 1.0:
            raise ValueError(f"`beta` must lie in (0, 1]; got {beta}. Use 1 for no discount.")
        object.__setattr__(self, "beta", beta)
        n, m = x0.shape[0], self.control_dim
        x = jnp.asarray(x0)
        u = jnp.zeros(m)
        try:
            shape_f = jax.eval_shape(self.dynamics, x, u).shape
        except Exception as exc:  # noqa: BLE001 - re-raised with the argument's name
            raise ValueError(
                f"`dynamics` could not be evaluated as f(x [{n}], u [{m}]) by JAX: {exc}. "
                "It must be JAX-traceable and accept a state of length len(x0) and a control of "
                "length control_dim."
            ) from exc
        if tuple(shape_f) != (n,):
            raise ValueError(
                f"`dynamics` must return a state of shape ({n},) (the shape of x0); got {tuple(shape_f)}."
            )
        for fname, args in (("running_cost", (x, u)), ("terminal_cost", (x,))):
            try:
                shape = jax.eval_shape(getattr(self, fname), *args).shape
            except Exception as exc:  # noqa: BLE001
                raise ValueError(f"`{fname}` could not be evaluated by JAX: {exc}") from exc
            if tuple(shape) != ():
                raise ValueError(f"`{fname}` must return a scalar; got shape {tuple(shape)}.")
        if not np.all(np.isfinite(np.asarray(self.dynamics(x, u)))):
            raise ValueError(
                "`dynamics` returned NaN or inf at (x0, u = 0); check the model and x0."
            )
        for fname, args in (("running_cost", (x, u)), ("terminal_cost", (x,))):
            if not np.isfinite(float(getattr(self, fname)(*args))):
                raise ValueError(f"`{fname}` returned NaN or inf at x0; check the cost and x0.")

    @property
    def state_dim(self) -> int:
        return int(self.x0.shape[0])

    def replace(self, **changes) -> "Problem":
        """A validated copy with some fields changed, e.g. ``problem.replace(x0=x, M=0.01)``."""
        return dataclasses.replace(self, **changes)

    def phi(self, x) -> float:
        """phi(x) as a Python float."""
        return float(self.terminal_cost(jnp.asarray(x)))

    def in_terminal_set(self, x) -> bool:
        """x in Omega_M = {phi(x) <= M}."""
        return self.phi(x) <= self.M
