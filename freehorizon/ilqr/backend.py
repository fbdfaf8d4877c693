"""The backend protocol: what the iteration needs of a system, and the JAX implementation.

:class:`JaxProblem` is what :func:`freehorizon.ilqr.solve` needs of a JAX problem (f, c, phi,
x0, sizes, beta, limits); :class:`JaxBackend` runs the iteration on its functions.

A backend rolls out plans and linearizes along them, in the tangent space used by the gains
``K``. :class:`JaxBackend` does it by autodiff inside the compiled solver (``traceable``);
MuJoCo's backend does it in C, driven from Python. Shapes: Tp = ``capacity`` (the padded
horizon), n the tangent dimension, nx the state's (n for a JAX system), m the controls'.

A backend with control limits (``u_min``, ``u_max`` [m], +-inf where open) clamps every control
it applies, ``u = clip(..., u_min, u_max)``: the line search's closed-loop trials and the
rollout of an initial guess, which is thereby projected onto the box. ``u_min = u_max = None``
is a backend without limits (the iteration then runs the unbounded backward pass).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Protocol

import jax
import jax.numpy as jnp

from freehorizon.costs import QuadraticRunningCost, QuadraticTerminalCost
from freehorizon.ilqr.padding import active_stages, scan_active


class Derivatives(NamedTuple):
    """Linearization of dynamics and quadratic model of the costs along a plan (tangent space).

    fx [Tp, n, n], fu [Tp, n, m], cx [Tp, n], cu [Tp, m], cxx [Tp, n, n], cuu [Tp, m, m],
    cux [Tp, m, n], px [n], pxx [n, n] (phi at xs[T]); stage costs are undiscounted.
    """

    fx: Any
    fu: Any
    cx: Any
    cu: Any
    cxx: Any
    cuu: Any
    cux: Any
    px: Any
    pxx: Any
    fxx: Any = None  # [Tp, n, n, n]  second derivatives of f (DDP); None for iLQR
    fuu: Any = None  # [Tp, n, m, m]
    fux: Any = None  # [Tp, n, m, n]


class Rollout(NamedTuple):
    """A rollout: xs [Tp+1, nx], us [Tp, m] and its costs (stacked over alphas by line_search)."""

    xs: Any  # [Tp+1, nx]
    us: Any  # [Tp, m]
    running: Any  # sum_{k<T} beta^k c
    phi: Any  # phi(xs[T])


class Backend(Protocol):
    """What :func:`freehorizon.ilqr.solve_backend` and the iteration call on a system.

    Stages k >= T of the padded horizon are no-ops: x frozen, zero cost, zero derivatives.
    """

    capacity: int  # Tp: the padded horizon every array is sized for
    batch: int  # line-search step sizes tried per trial (at once)
    traceable: bool  # True: JAX-traceable (the loop runs compiled); False: driven from Python
    blocked: bool  # skip blocks of padded stages in the backward pass (padding.BLOCK)
    second_order: bool  # derivatives(..., second=True) fills fxx, fuu, fux (the DDP phase)
    # Control limits [m] each (+-inf where open), or None: no limits (a backend may omit them).
    u_min: Any
    u_max: Any

    def rollout(self, x0, us, T, beta) -> Rollout:
        """The open-loop rollout of clip(us, u_min, u_max) [Tp, m] from x0 [nx]; costs of stages k < T."""
        ...

    def line_search(self, x0, xs, us, K, k, alphas, T, beta) -> Rollout:
        """Rollouts of u = clip(us + alpha k + K (x - xs), u_min, u_max) for each of alphas [batch], stacked."""
        ...

    def derivatives(self, xs, us, T, second=False, *, start=0, previous: Derivatives | None = None) -> Derivatives:
        """Along (xs [Tp+1, nx], us [Tp, m]), stages [0, T); with ``second`` also the dynamics'
        second derivatives; with ``previous``, stages k < ``start`` may be taken from it."""
        ...


class JaxProblem(Protocol):
    """What :func:`freehorizon.ilqr.solve` reads of a problem; :class:`freehorizon.Problem` is one.

      dynamics(x [n], u [m])      f -> [n]     JAX-traceable, float64
      running_cost(x [n], u [m])  c -> scalar  JAX-traceable, twice differentiable
      terminal_cost(x [n])        phi -> scalar
      x0 [n]                      the start state, float64
      state_dim, control_dim      n, m
      beta                        the discount of the stages, in (0, 1]
      u_min, u_max [m]            control limits, float64, -inf / inf where a side is open
      bounded                     whether any limit is finite (the control-limited program runs)

    The solver takes these fields as given (``Problem``'s constructor validates them). It splits
    (f, c, phi) into a program's structure and data once per problem object and remembers the
    split weakly, so a problem must be immutable, hashable and weak-referenceable (``Problem``
    is a frozen dataclass with ``eq=False``: hashed by identity).
    """

    dynamics: Callable
    running_cost: Callable
    terminal_cost: Callable
    x0: Any
    beta: float
    u_min: Any
    u_max: Any

    @property
    def state_dim(self) -> int: ...
    @property
    def control_dim(self) -> int: ...
    @property
    def bounded(self) -> bool: ...


class JaxBackend:
    """Rollouts and exact derivatives of a :class:`JaxProblem`'s f, c, phi (autodiff); with
    ``u_min`` and ``u_max`` ([m] arrays, traced data inside a program) every applied control is
    clamped."""

    traceable = True
    batch = 1  # line-search step sizes per trial: sequential backtracking is cheapest on a CPU

    def __init__(
        self,
        dynamics: Callable,
        running_cost: Callable,
        terminal_cost: Callable,
        capacity: int,
        *,
        second_order: bool,
        blocked: bool = False,
        u_min=None,
        u_max=None,
    ):
        self.f, self.c, self.phi = dynamics, running_cost, terminal_cost
        self.capacity = capacity
        self.second_order = second_order
        self.blocked = blocked  # skip blocks of padded stages (a program for many horizons)
        if (u_min is None) != (u_max is None):
            raise ValueError("Pass both `u_min` and `u_max` (+-inf where a side is open), or neither.")
        self.u_min, self.u_max = u_min, u_max

    def rollout_policy(self, x0, xs_ref, us_ref, K, k, alpha, T, beta) -> Rollout:
        """Closed-loop rollout u = us_ref + alpha k + K (x - xs_ref), clamped to [u_min, u_max]
        with limits; stages k >= T are no-ops. The running cost is summed in stage order in the
        scan's carry, so padded stages add exact zeros and the sum is the same at any capacity
        (a sum over the padded cost vector would round differently for another length)."""
        bounded = self.u_min is not None

        def stage(carry, inp):
            x, running = carry
            i, x_ref, u_ref, K_i, k_i = inp
            active = i < T
            u = u_ref + alpha * k_i + jnp.sum(K_i * (x - x_ref), axis=1)
            if bounded:
                u = jnp.clip(u, self.u_min, self.u_max)
            u = jnp.where(active, u, u_ref)
            x_next = jnp.where(active, self.f(x, u), x)
            cost = jnp.where(active, beta**i * self.c(x, u), 0.0)
            return (x_next, running + cost), (x_next, u)

        def skipped(carry, inp):  # a block of stages past T: x stays frozen, u = u_ref, no cost
            x, u_ref = carry[0], inp[2]
            return jnp.broadcast_to(x, (u_ref.shape[0],) + x.shape), u_ref

        steps = jnp.arange(self.capacity)
        (x_T, running), (xs_tail, us) = scan_active(
            stage, (x0, jnp.zeros((), x0.dtype)), (steps, xs_ref[:-1], us_ref, K, k), T, skipped=skipped,
            blocked=self.blocked,
        )
        xs = jnp.concatenate([x0[None], xs_tail])
        return Rollout(xs, us, running, self.phi(x_T))

    def rollout(self, x0, us, T, beta) -> Rollout:
        n, m = x0.shape[0], us.shape[1]
        zeros_xs = jnp.zeros((self.capacity + 1, n))
        return self.rollout_policy(
            x0, zeros_xs, us, jnp.zeros((self.capacity, m, n)), jnp.zeros((self.capacity, m)), 0.0, T, beta
        )

    def line_search(self, x0, xs, us, K, k, alphas, T, beta) -> Rollout:
        return jax.vmap(self.rollout_policy, in_axes=(None, None, None, None, None, 0, None, None))(
            x0, xs, us, K, k, alphas, T, beta
        )

    def derivatives(self, xs, us, T, second=False, *, start=0, previous: Derivatives | None = None) -> Derivatives:
        """Along (xs, us), stages [0, T); with ``previous``, the first derivatives of stages
        k < ``start`` are taken from it (their (x, u) are those it was computed at: a
        continuation) and only the rest computed."""

        def stage(x, u):  # f', c', c'' of one stage
            fx, fu = jax.jacfwd(self.f, argnums=(0, 1))(x, u)
            return (fx, fu) + cost_derivatives(self.c, x, u)

        fx, fu, cx, cu, cxx, cuu, cux = active_stages(
            stage, xs[:-1], us, T, blocked=self.blocked, start=start,
            previous=None if previous is None else tuple(previous[:7]),  # fx .. cux: the stage fields
        )
        x_T = xs[T]
        D = Derivatives(fx, fu, cx, cu, cxx, cuu, cux, *terminal_derivatives(self.phi, x_T))
        if self.second_order:  # computed only when the solver is in its DDP phase
            n, m = xs.shape[1], us.shape[1]
            Tp = us.shape[0]

            def curvature_stage(x, u):
                (fxx, _), (fux, fuu) = jax.jacfwd(jax.jacfwd(self.f, argnums=(0, 1)), argnums=(0, 1))(x, u)
                return fxx, fuu, fux

            def none():
                return jnp.zeros((Tp, n, n, n)), jnp.zeros((Tp, n, m, m)), jnp.zeros((Tp, n, m, n))

            fxx, fuu, fux = jax.lax.cond(
                second, lambda: active_stages(curvature_stage, xs[:-1], us, T, blocked=self.blocked), none
            )
            D = D._replace(fxx=fxx, fuu=fuu, fux=fux)
        return D


def cost_derivatives(c: Callable, x, u):
    """(cx, cu, cxx, cuu, cux) of a running cost at one (x, u): in closed form for the library's
    :class:`~freehorizon.costs.QuadraticRunningCost` (its ``derivatives``, tested against
    autodiff), by autodiff for every other cost. Only the library's own classes: a user's cost
    is differentiated by JAX, so no method of it that happens to share the name is trusted."""
    if isinstance(c, QuadraticRunningCost):
        return c.derivatives(x, u)
    cx, cu = jax.grad(c, argnums=(0, 1))(x, u)
    (cxx, _), (cux, cuu) = jax.hessian(c, argnums=(0, 1))(x, u)
    return cx, cu, cxx, cuu, cux


def terminal_derivatives(phi: Callable, x):
    """(px, pxx) of a terminal cost at x: closed form for :class:`~freehorizon.costs.QuadraticTerminalCost`,
    else autodiff (see :func:`cost_derivatives`)."""
    if isinstance(phi, QuadraticTerminalCost):
        return phi.derivatives(x)
    return jax.grad(phi)(x), jax.hessian(phi)(x)
