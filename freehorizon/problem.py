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
from typing import Callable, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify

from freehorizon._checks import (
    as_vector, check_beta, check_bounds, check_fits, check_horizon, check_int, check_scalar,
)
from freehorizon.ilqr import Options, Solution, solve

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
    def solve(self, T: int, us_init=None, *, options: Options | None = None, capacity: int | None = None,
              x0=None, extends: Solution | None = None) -> Solution: ...


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """f, c, phi, x0 and the sizes of the problem; see the module docstring for the math.

    A Problem is a :class:`System` and the solver's :class:`freehorizon.ilqr.JaxProblem`.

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
        (:func:`freehorizon.policy.lqr_terminal_policy`), else, where no LQR policy exists,
        ``freehorizon.policy.BrakeToRest`` with a one-time warning naming ``terminal=``.
      starts: the system's own initial guesses for the restart horizons of a search
        (:mod:`freehorizon.horizon.starts` values, e.g. the car's hard steers); a Rule tries
        them after its own starts (``Rule(system_starts=False)`` leaves them out).
      u_min: lower box limits on the controls, u_min <= u_k for every k ([m] or a scalar;
        -inf leaves a side open; None: unbounded). Stored as a float64 [m] array.
      u_max: upper box limits, u_k <= u_max (inf open; None: unbounded). :attr:`bounded` says
        whether any limit is finite; the solver is then control-limited DDP (docs/solver.md).

    Construction evaluates f, c and phi once at ``(x0, 0)`` and raises a ``ValueError`` that
    names the argument when a shape, a declared size (a quadratic cost's Q, R, S) or a dtype
    (float64 required) is wrong, an index of x or u is out of bounds, a value is not finite, or
    a cost is negative (phi(x0) < 0, c(x0, 0) < 0); see :func:`_check_functions`. Numbers are
    refused where a bool is passed (``M=True``), and ``name`` must be a string.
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
        for i, start in enumerate(self.starts):
            if not callable(getattr(start, "controls", None)):
                raise TypeError(
                    f"`starts[{i}]` must be a start with a controls(system, T, context) method "
                    f"(freehorizon.horizon.starts, e.g. ConstantStart); got {start!r}"
                )
        object.__setattr__(self, "starts", tuple(self.starts))
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"`name` must be a non-empty string (a label for reports); got {self.name!r}")
        if not jax.config.read("jax_enable_x64"):
            raise ValueError(
                "JAX's `jax_enable_x64` is off: the solver needs float64. Import freehorizon before "
                "turning it off, or set JAX_ENABLE_X64=1."
            )
        x0 = as_vector(self.x0, "x0")
        if x0.shape[0] < 1:
            raise ValueError("`x0` must have at least one entry (n >= 1); got an empty vector.")
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "control_dim", check_int(self.control_dim, "control_dim"))
        object.__setattr__(self, "M", check_scalar(self.M, "M", positive=True))
        object.__setattr__(self, "beta", check_beta(self.beta))
        m = self.control_dim
        u_min, u_max = check_bounds(self.u_min, self.u_max, m)
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)
        _check_functions(self.dynamics, self.running_cost, self.terminal_cost, x0, m, self.M)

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
    # x [n] and u [m] are shape-checked: a u [1] for m = 2 would broadcast inside a cost.
    def _x(self, x, name: str = "x"):
        x = jnp.asarray(x, jnp.float64)
        if x.shape != (self.state_dim,):
            raise ValueError(f"`{name}` must have shape ({self.state_dim},) (a state); got {x.shape}.")
        return x

    def _u(self, u, name: str = "u"):
        u = jnp.asarray(u, jnp.float64)
        if u.shape != (self.control_dim,):
            raise ValueError(f"`{name}` must have shape ({self.control_dim},) (a control); got {u.shape}.")
        return u

    def step(self, x, u) -> np.ndarray:
        """f(x, u) [n] as a NumPy array."""
        return np.asarray(self.dynamics(self._x(x), self._u(u)))

    def running(self, x, u) -> float:
        """c(x, u) as a Python float."""
        return float(self.running_cost(self._x(x), self._u(u)))

    def phi(self, x) -> float:
        """phi(x) as a Python float."""
        return float(self.terminal_cost(self._x(x)))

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
        A, B = jax.jacfwd(self.dynamics, argnums=(0, 1))(self._x(x), self._u(u))
        return np.asarray(A), np.asarray(B)

    def stage_costs(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        """(c(xs[k], us[k]) for k < T [T], phi(xs[k]) for k <= T [T+1]) along xs [T+1, n], us [T, m]."""
        xs, us = jnp.asarray(xs, jnp.float64), jnp.asarray(us, jnp.float64)
        n, m = self.state_dim, self.control_dim
        if xs.ndim != 2 or xs.shape[1] != n or xs.shape[0] < 1:
            raise ValueError(f"`xs` must have shape (T + 1, n) with n = {n}; got {xs.shape}.")
        if us.shape != (xs.shape[0] - 1, m):
            raise ValueError(f"`us` must have shape (T, m) = ({xs.shape[0] - 1}, {m}) to match `xs`; got {us.shape}.")
        c = jax.vmap(self.running_cost)(xs[:-1], us)
        phi = jax.vmap(self.terminal_cost)(xs)
        return np.asarray(c), np.asarray(phi)

    def capacities(self, T_max: int) -> list[int]:
        """One padded program serves every horizon up to T_max (it skips padded stages itself).

        A T_max whose solver arrays cannot fit in memory even without the DDP second
        derivatives is refused here (:func:`freehorizon._checks.check_fits`), before a search
        does any work; :meth:`solve` checks again with its options' ``second_order``.
        """
        T_max = check_int(T_max, "T_max")
        check_fits(T_max, self.state_dim, self.control_dim, second_order=False, name="T_max")
        return [T_max]

    def solve(self, T: int, us_init=None, *, options: Options | None = None, capacity: int | None = None,
              x0=None, extends: Solution | None = None) -> Solution:
        """FH-OCP at horizon T: :func:`freehorizon.ilqr.solve` on this problem (same arguments).

        A padded horizon whose arrays cannot fit in memory is refused before anything is
        compiled (:func:`freehorizon._checks.check_fits`, with ``options.second_order``).
        """
        _, padded = check_horizon(T, capacity)
        second_order = (options if isinstance(options, Options) else Options()).second_order
        check_fits(padded, self.state_dim, self.control_dim, second_order=second_order,
                   name="T" if capacity is None else "capacity")
        return solve(self, T, us_init, options=options, capacity=capacity, x0=x0, extends=extends)


# -- construction checks of f, c, phi (run once per Problem)
def _check_functions(f, c, phi, x0: np.ndarray, m: int, M: float) -> None:
    """Refuse f, c, phi that do not fit x0 [n] and u [m]; each error names the argument.

    In order: f is traceable at (x [n], u [m]) and returns [n]; a function that declares its
    sizes (``state_dim``, ``control_dim``: the quadratic costs) declares n and m; c and phi are
    traceable and return scalars; all three return float64 (an integer or float32 result is
    refused, not cast: the float32 arithmetic inside would stay and cap the derivatives'
    accuracy); no index of x, u or any other array inside them is out of bounds at
    (x0, u = 0) (JAX clamps such an index: u[1] with m = 1 would silently read u[0]; checked by
    ``jax.experimental.checkify``; an index computed from the state is checked at x0 only);
    their values at (x0, 0) are finite; phi(x0) >= 0 and c(x0, 0) >= 0 (costs are
    nonnegative: the terminal set Omega_M = {phi <= M} with M > 0 and the sums of IH-OCP
    assume it; a negative phi reaches Omega_M trivially, at T = 1).
    """
    n = x0.shape[0]
    x, u = jnp.asarray(x0), jnp.zeros(m)
    try:
        out_f = jax.eval_shape(f, x, u)
    except Exception as exc:  # noqa: BLE001 - re-raised with the argument's name
        raise ValueError(
            f"`dynamics` could not be evaluated as f(x [{n}], u [{m}]) by JAX: {exc}. "
            "It must be JAX-traceable and accept a state of length len(x0) and a control of "
            "length control_dim."
        ) from exc
    if tuple(out_f.shape) != (n,):
        raise ValueError(
            f"`dynamics` must return a state of shape ({n},) (the shape of x0); got {tuple(out_f.shape)}."
        )
    for fname, fn in (("dynamics", f), ("running_cost", c), ("terminal_cost", phi)):
        _check_declared_sizes(fn, fname, n, m, controls=fname != "terminal_cost")
    outs = {"dynamics": out_f}
    for fname, fn, args in (("running_cost", c, (x, u)), ("terminal_cost", phi, (x,))):
        try:
            outs[fname] = jax.eval_shape(fn, *args)
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"`{fname}` could not be evaluated by JAX: {exc}") from exc
        if tuple(outs[fname].shape) != ():
            raise ValueError(f"`{fname}` must return a scalar; got shape {tuple(outs[fname].shape)}.")
    for fname, out in outs.items():
        if out.dtype != jnp.float64:
            raise ValueError(
                f"`{fname}` returns {out.dtype} at float64 inputs; it must return float64. "
                "freehorizon turns on jax_enable_x64: drop dtype=jnp.float32 / .astype(...) casts "
                "and integer arithmetic from the function (costs and states are real numbers)."
            )
    value_f = _probe("dynamics", f, (x, u), n, m)
    value_c = _probe("running_cost", c, (x, u), n, m)
    value_phi = _probe("terminal_cost", phi, (x,), n, m)
    if not np.all(np.isfinite(value_f)):
        raise ValueError("`dynamics` returned NaN or inf at (x0, u = 0); check the model and x0.")
    for fname, value in (("running_cost", value_c), ("terminal_cost", value_phi)):
        if not np.isfinite(value):
            raise ValueError(f"`{fname}` returned NaN or inf at x0; check the cost and x0.")
    if value_phi < 0:
        raise ValueError(
            f"`terminal_cost`: phi must be >= 0, Omega_M = {{phi <= M}} (M = {M}) is the terminal set and "
            f"a negative phi would reach it trivially; phi(x0) = {float(value_phi):.6g}. "
            "Shift or square the cost."
        )
    if value_c < 0:
        raise ValueError(
            f"`running_cost` must be >= 0 (the infinite-horizon sum of beta^k c must be bounded below); "
            f"c(x0, 0) = {float(value_c):.6g}. Shift or square the cost."
        )


def _check_declared_sizes(fn, fname: str, n: int, m: int, *, controls: bool) -> None:
    """A function that declares ``state_dim`` / ``control_dim`` (the quadratic costs) must
    declare n = len(x0) and m = control_dim: a size-1 mismatch would broadcast silently."""
    def declared_size(attr: str) -> int | None:
        value = getattr(fn, attr, None)
        return int(value) if isinstance(value, (int, np.integer)) and not isinstance(value, bool) else None

    declared = declared_size("state_dim")
    if declared is not None and declared != n:
        raise ValueError(
            f"`{fname}` is sized for n = {declared} states ({type(fn).__name__}.state_dim), but `x0` has "
            f"n = {n}: build the {fname.replace('_', ' ')} for {n} states or pass an x0 of length {declared}."
        )
    declared = declared_size("control_dim") if controls else None
    if declared is not None and declared != m:
        raise ValueError(
            f"`{fname}` is sized for m = {declared} controls ({type(fn).__name__}.control_dim, e.g. R "
            f"{declared}x{declared}), but `control_dim` = {m}: build the {fname.replace('_', ' ')} for {m} "
            f"controls or pass control_dim={declared} (a u [{m}] would broadcast against it)."
        )


def _probe(fname: str, fn, args, n: int, m: int) -> np.ndarray:
    """fn(*args) as NumPy, evaluated under ``checkify``'s index checks (out-of-bounds refused)."""
    try:
        err, out = checkify.checkify(fn, errors=checkify.index_checks)(*args)
    except Exception:  # noqa: BLE001 - checkify cannot transform fn: evaluate it without the index checks
        try:
            err, out = None, fn(*args)
        except Exception as exc:  # noqa: BLE001 - re-raised with the argument's name
            raise ValueError(f"`{fname}` raised at (x0, u = 0): {exc}") from exc
    message = None if err is None else err.get()
    if message:
        raise ValueError(
            f"`{fname}` indexes out of bounds at (x0, u = 0): {message.strip()} A state has n = {n} "
            f"entries (x[0] .. x[{n - 1}]) and a control m = {m} (u[0] .. u[{m - 1}], `control_dim`); "
            "JAX would clamp the index and read another entry. Fix the index or the sizes (for an "
            "intended clamp, clip the index first: x[jnp.clip(i, 0, n - 1)])."
        )
    return np.asarray(out)
