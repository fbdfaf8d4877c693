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
from typing import TYPE_CHECKING, Callable, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon._checks import as_vector, check_beta, check_bounds, check_int, check_scalar

if TYPE_CHECKING:  # the solver is built on Problem; only its types are needed here
    from freehorizon.ilqr import Options, Solution

Array = jax.Array


@runtime_checkable
class System(Protocol):
    """What the horizon search, the registry and the contract test need of a system.

    :class:`Problem` (a JAX model: derivatives by autodiff) and
    :class:`freehorizon.systems.mujoco.MujocoSystem` (a MuJoCo model: derivatives by
    ``mjd_transitionFD`` in tangent space) both implement it. States live in ``[state_dim]``;
    differences between states, the gains ``K`` and the linearization live in the tangent
    space ``[tangent_dim]`` (equal to ``state_dim`` for a JAX Problem).

      step(x, u)              f(x, u) [state_dim]
      running(x, u)           c(x, u)
      phi(x)                  phi(x), the terminal cost
      difference(x_ref, x)    x (-) x_ref [tangent_dim]   (a Problem: x - x_ref)
      integrate(x, dx)        x (+) dx [state_dim]        (a Problem: x + dx)
      linearize(x, u)         (A [tangent_dim, tangent_dim], B [tangent_dim, control_dim])
      stage_costs(xs, us)     (c(xs[k], us[k]) [T], phi(xs[k]) [T+1]) along a plan
      capacities(T_max)       the padded horizons a sweep up to T_max compiles or allocates
      solve(T, us_init, ...)  FH-OCP at horizon T by the one iLQR -> ilqr.Solution
    """

    x0: np.ndarray
    M: float
    beta: float
    name: str
    starts: tuple  # the system's own initial guesses for restart horizons (may be empty)

    @property
    def state_dim(self) -> int: ...
    @property
    def control_dim(self) -> int: ...
    @property
    def tangent_dim(self) -> int: ...
    def step(self, x, u) -> np.ndarray: ...
    def running(self, x, u) -> float: ...
    def phi(self, x) -> float: ...
    def in_terminal_set(self, x) -> bool: ...
    def difference(self, x_ref, x) -> np.ndarray: ...
    def integrate(self, x, dx) -> np.ndarray: ...
    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray]: ...
    def stage_costs(self, xs, us) -> tuple[np.ndarray, np.ndarray]: ...
    def capacities(self, T_max: int) -> list[int]: ...
    def replace(self, **changes) -> "System": ...
    def solve(self, T: int, us_init=None, *, options: "Options | None" = None, capacity: int | None = None,
              x0=None, extends: "Solution | None" = None) -> "Solution": ...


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
      terminal_policy: ``u = terminal_policy(x, k)``, a policy that keeps x in Omega_M after the
        plan ends (the system's own, e.g. the car's brake); None: the LQR policy at the goal
        (:func:`freehorizon.policy.lqr_terminal_policy`).
      starts: the system's own initial guesses for the restart horizons of a search
        (:mod:`freehorizon.horizon.starts` values, e.g. the car's hard steers); a Rule tries
        them after its own starts (``Rule(system_starts=False)`` leaves them out).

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
    terminal_policy: Callable | None = None
    starts: tuple = ()
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None

    def __post_init__(self):
        for fname in ("dynamics", "running_cost", "terminal_cost"):
            if not callable(getattr(self, fname)):
                raise TypeError(f"`{fname}` must be callable; got {getattr(self, fname)!r}")
        if self.terminal_policy is not None and not callable(self.terminal_policy):
            raise TypeError(f"`terminal_policy` must be callable u = pi(x, k) or None; got {self.terminal_policy!r}")
        if not isinstance(self.starts, (tuple, list)):
            raise TypeError(f"`starts` must be a tuple of starts (freehorizon.horizon.starts); got {self.starts!r}")
        object.__setattr__(self, "starts", tuple(self.starts))
        x0 = as_vector(self.x0, "x0")
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "control_dim", check_int(self.control_dim, "control_dim"))
        object.__setattr__(self, "M", check_scalar(self.M, "M", positive=True))
        object.__setattr__(self, "beta", check_beta(self.beta))
        n, m = x0.shape[0], self.control_dim
        u_min, u_max = check_bounds(self.u_min, self.u_max, m)
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)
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

    @property
    def bounded(self) -> bool:
        """Whether any control limit is finite (the solver then runs the box-constrained sweep)."""
        return bool(np.any(np.isfinite(self.u_min)) or np.any(np.isfinite(self.u_max)))

    def replace(self, **changes) -> "Problem":
        """A validated copy with some fields changed, e.g. ``problem.replace(x0=x, M=0.01)``."""
        return dataclasses.replace(self, **changes)

    @property
    def tangent_dim(self) -> int:
        """A JAX Problem's states are vectors: the tangent space is the state space."""
        return self.state_dim

    # -- the System protocol (slow, single-state paths; the solver compiles its own)
    def step(self, x, u) -> np.ndarray:
        """f(x, u) [n] as a NumPy array."""
        return np.asarray(self.dynamics(jnp.asarray(x, jnp.float64), jnp.asarray(u, jnp.float64)))

    def running(self, x, u) -> float:
        """c(x, u) as a Python float."""
        return float(self.running_cost(jnp.asarray(x, jnp.float64), jnp.asarray(u, jnp.float64)))

    def phi(self, x) -> float:
        """phi(x) as a Python float."""
        return float(self.terminal_cost(jnp.asarray(x)))

    def in_terminal_set(self, x) -> bool:
        """x in Omega_M = {phi(x) <= M}."""
        return self.phi(x) <= self.M

    def difference(self, x_ref, x) -> np.ndarray:
        """x - x_ref [n]."""
        return np.asarray(x, np.float64) - np.asarray(x_ref, np.float64)

    def integrate(self, x, dx) -> np.ndarray:
        """x + dx [n]."""
        return np.asarray(x, np.float64) + np.asarray(dx, np.float64)

    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(A [n, n], B [n, m]) = (df/dx, df/du) at (x, u), by JAX autodiff."""
        A, B = jax.jacfwd(self.dynamics, argnums=(0, 1))(jnp.asarray(x, jnp.float64), jnp.asarray(u, jnp.float64))
        return np.asarray(A), np.asarray(B)

    def stage_costs(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        """(c(xs[k], us[k]) for k < T [T], phi(xs[k]) for k <= T [T+1]) along xs [T+1, n], us [T, m]."""
        xs, us = jnp.asarray(xs, jnp.float64), jnp.asarray(us, jnp.float64)
        c = jax.vmap(self.running_cost)(xs[:-1], us)
        phi = jax.vmap(self.terminal_cost)(xs)
        return np.asarray(c), np.asarray(phi)

    def capacities(self, T_max: int) -> list[int]:
        """One padded program serves every horizon up to T_max (it skips padded stages itself)."""
        return [check_int(T_max, "T_max")]

    def solve(self, T: int, us_init=None, *, options: "Options | None" = None, capacity: int | None = None,
              x0=None, extends: "Solution | None" = None) -> "Solution":
        """FH-OCP at horizon T: :func:`freehorizon.ilqr.solve` on this problem (same arguments)."""
        from freehorizon.ilqr import solve  # deferred: the solver is a layer above Problem

        return solve(self, T, us_init, options=options, capacity=capacity, x0=x0, extends=extends)
