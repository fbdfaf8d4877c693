"""FH-OCP by iLQR: the one solver of this project.

The problem, with the names of this module (paper eq. (FH-OCP); ``beta < 1`` is D-ACOCP's weighting):

    minimize over us [T, m]   J(us) = sum_{k<T} beta^k c(xs[k], us[k]) + beta^T phi(xs[T])
    subject to                xs[k+1] = f(xs[k], us[k]),  xs[0] = x0,   xs [T+1, n]

Backward pass (:func:`backward_pass`), in current-value form V_T = phi, V_k = c + beta V_{k+1}:

    Qx  = cx  + beta fx' Vx            Qu  = cu  + beta fu' Vx
    Qxx = cxx + beta fx' Vxx fx        Quu = cuu + beta fu' Vxx fu
    Qux = cux + beta fu' Vxx fx
    K = -(Quu + mu I)^-1 Qux           k = -(Quu + mu I)^-1 Qu
    Vx  = Qx  + K' Quu k + K' Qu + Qux' k
    Vxx = Qxx + K' Quu K + K' Qux + Qux' K

Forward pass / line search: ``u = us[k] + alpha k[k] + K[k] (x - xs[k])`` for the alphas of
``Options.alphas`` in backtracking order (a backend may try several at once); a step is
accepted when the true cost decreases by at least ``armijo`` times the decrease the quadratic
model predicts,
``-(alpha sum beta^k k'Qu + alpha^2/2 sum beta^k k'Quu k)``. No accepted step ever raises J.
``mu`` (Levenberg-Marquardt) starts at 0, grows on a failed backward pass or line search and
shrinks after success.

The horizon is padded: a program is compiled for a *capacity* ``Tp >= T`` and T is a traced
integer, stages ``k >= T`` being no-ops (x frozen, zero cost, zero gains). Solving many
horizons below one capacity compiles once; such a program skips blocks of ``BLOCK`` stages
wholly past T (:func:`active_stages`, :func:`scan_active`), so a short T is not charged for
the padding.

Systems plug in through a *backend* (rollouts and linearizations); the iteration below is
written once: JAX systems run it inside one compiled ``lax.while_loop``, backends that are not
JAX-traceable (MuJoCo's C library) run the same step function from Python.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import weakref
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon.problem import Problem, as_vector

# ----------------------------------------------------------------------------- results


class Status(enum.Enum):
    """Why the solver stopped; ``.message`` says what to do about it."""

    RUNNING = 0
    CONVERGED = 1
    MAX_ITERATIONS = 2
    NO_DESCENT = 3
    NON_FINITE = 4

    @property
    def message(self) -> str:
        return _STATUS_MESSAGES[self]


_STATUS_MESSAGES = {
    Status.RUNNING: "The solver has not finished.",
    Status.CONVERGED: "Converged: the predicted decrease, the relative cost change or the step is below tolerance.",
    Status.MAX_ITERATIONS: (
        "Stopped at the iteration limit before convergence: increase `Options.max_iter`, "
        "or warm-start with a better `us_init`."
    ),
    Status.NO_DESCENT: (
        "No step lowered the cost even with regularization `Options.mu_max`: the plan is a "
        "stationary point to within round-off or the model is not smooth there; check the "
        "derivatives, loosen `Options.rtol`, or start from a different `us_init`."
    ),
    Status.NON_FINITE: (
        "The rollout of the initial guess is not finite: the dynamics or costs returned NaN/inf "
        "along it. Check `dynamics` and the costs, and pass a smaller or different `us_init`."
    ),
}


@dataclasses.dataclass(frozen=True)
class IterationRecord:
    """One iteration of the trace: the cost before the step and what the step did."""

    iteration: int
    cost: float
    mu: float
    alpha: float  # accepted step size; 0 when no step was accepted
    expected_decrease: float  # predicted by the quadratic model at the accepted alpha
    accepted: bool
    second_order: bool = False  # the step came from the DDP sweep (dynamics' curvature on)
    curvature: bool = False  # the dynamics' second derivatives were (re)computed after the step


@dataclasses.dataclass(frozen=True)
class Solution:
    """The FH-OCP solution at horizon ``T``.

    xs [T+1, n], us [T, m]; K [T, m, n] and k [T, m] are the feedback and feedforward terms of
    the backward pass at the returned plan (time-varying LQR about it: u = us + K (x - xs)).
    ``running_cost`` = sum beta^k c, ``terminal_cost`` = phi(xs[T]) (not discounted),
    ``total_cost`` = running_cost + beta^T phi(xs[T]).
    """

    xs: np.ndarray
    us: np.ndarray
    K: np.ndarray
    k: np.ndarray
    running_cost: float
    terminal_cost: float
    total_cost: float
    T: int
    beta: float
    iterations: int
    status: Status
    trace: tuple[IterationRecord, ...]
    # The derivatives along the returned plan, left on the device for a continuation
    # (``solve(..., extends=this)``); not part of the result's value.
    _linearization: Any = dataclasses.field(default=None, repr=False, compare=False)

    def __getstate__(self):  # pickle / copy: the result's value, not the device-side linearization
        return dict(self.__dict__, _linearization=None)

    def __setstate__(self, state):
        self.__dict__.update(state)

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def message(self) -> str:
        return self.status.message


# ----------------------------------------------------------------------------- options


@dataclasses.dataclass(frozen=True)
class Options:
    """Solver settings; every field is keyword-only and validated.

    max_iter: iteration limit (>= 1). rtol: stop when the relative cost decrease of an accepted
    step falls below it. gtol: stop when the model's predicted first-order decrease
    ``-sum beta^k k'Qu`` falls below ``gtol * (1 + |J|)`` (the plan is stationary). utol: stop
    when the largest control change of an accepted step is below ``utol * (1 + max|u|)``.
    alphas: line-search step sizes, tried largest first; the first accepted wins. armijo: the
    sufficient-decrease fraction in (0, 1). mu_min, mu_max, mu_factor: the regularization
    schedule (mu = 0 until the first failure; a failure sets mu = max(mu_min, mu * mu_factor);
    a success divides by mu_factor and drops below mu_min to 0). second_order: once a full
    Gauss-Newton step lowers J by less than ``ddp_switch`` (relative), or once a step is accepted
    only at alpha < ``ddp_alpha``, add the dynamics' second derivatives to Qxx, Quu, Qux (DDP:
    quadratic convergence near the optimum, and far better steps where the Gauss-Newton model
    crawls, e.g. the car at horizons too short to reach the goal); a failed DDP step falls back
    to Gauss-Newton. A backend without second derivatives (MuJoCo) stays Gauss-Newton.
    curvature_refresh: in the DDP phase the second derivatives (most of an iteration's cost on
    the car: 4x the first ones) are recomputed after a step only when it lowered J by more
    than this (relative), was accepted at alpha < 1, or lowered J by more than a tenth of what
    the step before did (convergence has slowed: the kept curvature has gone stale, as on the
    cart-pole at T = 80, where a kept one crawled at a rate of 0.9 per iteration); after a
    smaller full step that keeps converging fast the previous ones are kept. 0 recomputes
    them after every step.
    """

    max_iter: int = 200
    rtol: float = 1e-12
    gtol: float = 1e-14
    utol: float = 1e-12
    alphas: tuple[float, ...] = tuple(0.5**i for i in range(12))
    armijo: float = 1e-4
    mu_min: float = 1e-8
    mu_max: float = 1e10
    mu_factor: float = 10.0
    second_order: bool = True
    ddp_switch: float = 1e-3
    ddp_alpha: float = 0.5
    curvature_refresh: float = 1e-6

    def __post_init__(self):
        if not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise ValueError(f"`max_iter` must be an integer >= 1; got {self.max_iter!r}")
        for name in ("rtol", "gtol", "utol", "mu_min", "curvature_refresh"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"`{name}` must be finite and >= 0; got {getattr(self, name)!r}")
        alphas = tuple(float(a) for a in self.alphas)
        if not alphas or any(not (0 < a <= 1) for a in alphas):
            raise ValueError(f"`alphas` must be a non-empty sequence in (0, 1]; got {self.alphas!r}")
        object.__setattr__(self, "alphas", tuple(sorted(alphas, reverse=True)))
        if not 0 < self.armijo < 1:
            raise ValueError(f"`armijo` must lie in (0, 1); got {self.armijo!r}")
        if not self.mu_factor > 1:
            raise ValueError(f"`mu_factor` must be > 1; got {self.mu_factor!r}")
        if not self.mu_max > self.mu_min:
            raise ValueError("`mu_max` must be larger than `mu_min`.")


# ----------------------------------------------------------------------------- backend protocol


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
    xs: Any  # [Tp+1, nx]
    us: Any  # [Tp, m]
    running: Any  # sum_{k<T} beta^k c
    phi: Any  # phi(xs[T])


class JaxBackend:
    """Rollouts and exact derivatives of a JAX :class:`Problem` (autodiff)."""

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
    ):
        self.f, self.c, self.phi = dynamics, running_cost, terminal_cost
        self.capacity = capacity
        self.second_order = second_order
        self.blocked = blocked  # skip blocks of padded stages (a program for many horizons)

    def rollout_policy(self, x0, xs_ref, us_ref, K, k, alpha, T, beta) -> Rollout:
        """Closed-loop rollout u = us_ref + alpha k + K (x - xs_ref); stages k >= T are no-ops."""

        def stage(x, inp):
            i, x_ref, u_ref, K_i, k_i = inp
            active = i < T
            u = jnp.where(active, u_ref + alpha * k_i + jnp.sum(K_i * (x - x_ref), axis=1), u_ref)
            x_next = jnp.where(active, self.f(x, u), x)
            cost = jnp.where(active, beta**i * self.c(x, u), 0.0)
            return x_next, (x_next, u, cost)

        def skipped(x, inp):  # a block of stages past T: x stays frozen, u = u_ref, no cost
            u_ref = inp[2]
            return jnp.broadcast_to(x, (u_ref.shape[0],) + x.shape), u_ref, jnp.zeros(u_ref.shape[0])

        steps = jnp.arange(self.capacity)
        x_T, (xs_tail, us, costs) = scan_active(
            stage, x0, (steps, xs_ref[:-1], us_ref, K, k), T, skipped=skipped, blocked=self.blocked
        )
        xs = jnp.concatenate([x0[None], xs_tail])
        return Rollout(xs, us, jnp.sum(costs), self.phi(x_T))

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
            cx, cu = jax.grad(self.c, argnums=(0, 1))(x, u)
            (cxx, _), (cux, cuu) = jax.hessian(self.c, argnums=(0, 1))(x, u)
            return fx, fu, cx, cu, cxx, cuu, cux

        fx, fu, cx, cu, cxx, cuu, cux = active_stages(
            stage, xs[:-1], us, T, blocked=self.blocked, start=start,
            previous=None if previous is None else tuple(previous[:7]),  # fx .. cux: the stage fields
        )
        x_T = xs[T]
        D = Derivatives(fx, fu, cx, cu, cxx, cuu, cux, jax.grad(self.phi)(x_T), jax.hessian(self.phi)(x_T))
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


BLOCK = 16  # a padded horizon's stages go in blocks of this many; blocks wholly past T are skipped


def active_stages(fn: Callable, xs, us, T, *, blocked: bool = True, start=0, previous=None):
    """``jax.vmap(fn)(xs, us)`` over stages [Tp]; with ``blocked``, stages in blocks wholly past T
    are left at 0 instead of computed. With ``previous`` (outputs of an earlier call, [Tp, ...]
    each), stages k < ``start`` are taken from it, and with ``blocked`` blocks wholly below
    ``start`` are not computed either (a continuation: only the new stages cost).

    The padded stages k >= T are no-ops for the solver, but a vmap over all Tp stages pays for
    them (for the car, the derivatives through 100 Euler substeps are most of an iteration). So
    a program for many horizons (``blocked``) puts the stages in blocks of ``BLOCK``, each
    vmapped, and skips a block with no stage below T: less than one block of wasted work
    instead of Tp - T stages. On a CPU the cost of these derivatives is linear in the number
    of stages from about 16 stages per block up, so the blocks lose no vectorization. A
    program for one horizon (T = Tp) does one plain vmap: it compiles faster and runs ~15%
    faster than the blocks.
    """
    Tp = us.shape[0]
    full = jax.vmap(fn)
    if not blocked or Tp <= BLOCK:
        out = full(xs, us)
    else:
        xb, ub = _to_blocks((xs, us))
        zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(full, xb[0], ub[0]))
        old = () if previous is None else _to_blocks(tuple(previous))  # per block: the kept outputs
        lo = 0 if previous is None else start

        def block(inp):
            i, x, u = inp[:3]
            kept = tuple(inp[3:]) if old else zeros
            return jax.lax.cond((i * BLOCK < T) & ((i + 1) * BLOCK > lo), lambda: full(x, u), lambda: kept)

        out = _from_blocks(jax.lax.map(block, (jnp.arange(xb.shape[0]), xb, ub) + old), Tp)
    if previous is None:
        return out
    reused = jnp.arange(Tp) < start
    return tuple(
        jnp.where(reused.reshape((Tp,) + (1,) * (a.ndim - 1)), b, a) for a, b in zip(out, previous)
    )


def _to_blocks(arrays):
    """Arrays [Tp, ...] -> [C, BLOCK, ...], zero-padded to C * BLOCK stages."""
    Tp = arrays[0].shape[0]
    C = -(-Tp // BLOCK)
    return tuple(
        jnp.pad(a, ((0, C * BLOCK - Tp),) + ((0, 0),) * (a.ndim - 1)).reshape((C, BLOCK) + a.shape[1:]) for a in arrays
    )


def _from_blocks(tree, Tp: int):
    """The inverse of :func:`_to_blocks` on every leaf of ``tree``: [C, BLOCK, ...] -> [Tp, ...]."""
    return jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:])[:Tp], tree)


def scan_active(stage: Callable, init, xs, T, *, skipped: Callable, reverse: bool = False, blocked: bool = True):
    """``jax.lax.scan(stage, init, xs, reverse=reverse)`` over Tp stages whose first input is the
    stage index and whose stages k >= T leave the carry unchanged; with ``blocked``, blocks of
    stages wholly past T are not run, their outputs are ``skipped(carry, block_inputs)``.

    As in :func:`active_stages` (for the car, a stage of a rollout is 100 Euler substeps, so a
    short horizon in a long program no longer pays for the padding).
    """
    Tp = xs[0].shape[0]
    if not blocked or Tp <= BLOCK:
        return jax.lax.scan(stage, init, xs, reverse=reverse)
    rest = _to_blocks(xs[1:])
    steps = jnp.arange(rest[0].shape[0] * BLOCK).reshape(-1, BLOCK)  # padded stages: indices >= Tp >= T, inactive

    def block(carry, inp):
        return jax.lax.cond(
            inp[0][0] < T,
            lambda: jax.lax.scan(stage, carry, inp, reverse=reverse),
            lambda: (carry, skipped(carry, inp)),
        )

    carry, out = jax.lax.scan(block, init, (steps,) + rest, reverse=reverse)
    return carry, _from_blocks(out, Tp)


# ----------------------------------------------------------------------------- backward pass


class BackwardPass(NamedTuple):
    K: Any  # [Tp, m, n]
    k: Any  # [Tp, m]
    d1: Any  # sum_{k<T} beta^k k'Qu   (<= 0 for a descent direction)
    d2: Any  # sum_{k<T} beta^k k'Quu k
    ok: Any  # every Quu + mu I was positive definite


def _spd_solve(A, B):
    """X = A^-1 B for symmetric A [m, m], and whether A is positive definite.

    For m <= 4 (every system here) an unrolled Cholesky in scalar operations: on a CPU, XLA's
    per-op cost dominates at this size, and LAPACK's cholesky + two triangular solves per stage
    were most of the backward pass. Larger m uses LAPACK.
    """
    m = A.shape[0]
    if m > 4:
        L = jnp.linalg.cholesky(A)
        return jax.scipy.linalg.cho_solve((L, True), B), jnp.all(jnp.isfinite(L))
    L = [[None] * m for _ in range(m)]
    ok = jnp.asarray(True)
    for j in range(m):
        d2 = A[j, j] - sum(L[j][q] ** 2 for q in range(j))
        ok = ok & (d2 > 0)
        d = jnp.sqrt(jnp.where(d2 > 0, d2, 1.0))
        L[j][j] = d
        for i in range(j + 1, m):
            L[i][j] = (A[i, j] - sum(L[i][q] * L[j][q] for q in range(j))) / d
    Y = []
    for i in range(m):
        Y.append((B[i] - sum(L[i][q] * Y[q] for q in range(i))) / L[i][i])
    X = [None] * m
    for i in reversed(range(m)):
        X[i] = (Y[i] - sum(L[q][i] * X[q] for q in range(i + 1, m))) / L[i][i]
    return jnp.stack(X), ok


FUSE_LIMIT = 4096  # largest broadcast temporary of a small product written for fusion (below)


def _mv(A, x):
    """A @ x; for small A as a broadcast product and a sum, which XLA's CPU backend fuses with
    its neighbours where a dot is a kernel of its own (for the fish's 26 x 31 stage matrices the
    dot is faster again: ``FUSE_LIMIT``)."""
    if A.size > FUSE_LIMIT:
        return A @ x
    return jnp.sum(A * x[None, :], axis=1)


def _mm(A, B):
    """A @ B, written for fusion when small (see :func:`_mv`)."""
    if A.shape[0] * A.shape[1] * B.shape[1] > FUSE_LIMIT:
        return A @ B
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


@functools.partial(jax.jit, static_argnames=("blocked",))
def backward_pass(D: Derivatives, mu, beta, T, second=False, *, blocked: bool = False) -> BackwardPass:
    """The Riccati-like sweep of the module docstring over stages Tp-1 .. 0; k >= T pass V through.

    With ``second`` true and second derivatives in ``D``, the DDP terms Vx . fxx etc. are added.
    With ``blocked``, blocks of stages wholly past T are skipped (:func:`scan_active`).
    """
    Tp, n, m = D.fu.shape
    eye = jnp.eye(m)
    # Stack z = (x, u) outside the sweep (vectorized over stages) so that each stage does one
    # product for Qz and two for Qzz instead of two and six: on a CPU the sweep's cost is its
    # number of operations per stage, not their size.
    F = jnp.concatenate([D.fx, D.fu], axis=2)  # [Tp, n, n+m]
    cz = jnp.concatenate([D.cx, D.cu], axis=1)  # [Tp, n+m]
    cux_T = jnp.swapaxes(D.cux, 1, 2)
    czz = jnp.concatenate(
        [jnp.concatenate([D.cxx, cux_T], axis=2), jnp.concatenate([D.cux, D.cuu], axis=2)], axis=1
    )  # [Tp, n+m, n+m]
    steps = jnp.arange(Tp)
    active = steps < T
    weight = jnp.where(active, beta ** steps, 0.0)  # discount of each stage's predicted decrease
    xs = (weight, F, cz, czz)

    def stage(carry, inp):
        Vx, Vxx = carry
        i, wt, F, cz, czz = inp[:5]
        act = i < T
        Qz = cz + beta * _mv(F.T, Vx)
        Qzz = czz + beta * _mm(F.T, _mm(Vxx, F))
        if len(inp) > 5:  # DDP: the dynamics' curvature weighted by the costate
            Qzz = Qzz + beta * jnp.sum(Vx[:, None, None] * inp[5], axis=0)
        Qx, Qu = Qz[:n], Qz[n:]
        Qxx, Quu, Qux = Qzz[:n, :n], Qzz[n:, n:], Qzz[n:, :n]
        X, ok = _spd_solve(0.5 * (Quu + Quu.T) + mu * eye, jnp.concatenate([Qux, Qu[:, None]], axis=1))
        K, k = -X[:, :-1], -X[:, -1]
        Quu_k = _mv(Quu, k)
        Vx_new = Qx + _mv(K.T, Quu_k + Qu) + _mv(Qux.T, k)
        Vxx_new = Qxx + _mm(K.T, _mm(Quu, K) + Qux) + _mm(Qux.T, K)
        Vxx_new = 0.5 * (Vxx_new + Vxx_new.T)
        # One output row per stage, [K (m n), k (m), k'Qu, k'Quu k, ok]: one write, not five.
        out = jnp.concatenate([
            jnp.where(act, X, 0.0).T.ravel(),
            jnp.stack([wt * jnp.sum(k * Qu), wt * jnp.sum(k * Quu_k), (ok | ~act).astype(Qu.dtype)]),
        ])
        return (jnp.where(act, Vx_new, Vx), jnp.where(act, Vxx_new, Vxx)), out

    def skipped(carry, inp):  # a block of stages past T: V passes through, rows of a padded stage
        rows = jnp.zeros((inp[0].shape[0], (n + 1) * m + 3))
        return rows.at[:, -1].set(1.0)

    def sweep(xs):
        rows = scan_active(stage, (D.px, D.pxx), (steps,) + xs, T, skipped=skipped, reverse=True, blocked=blocked)[1]
        X = -jnp.swapaxes(rows[:, : (n + 1) * m].reshape(Tp, n + 1, m), 1, 2)  # [K | k]
        return X[:, :, :n], X[:, :, n], rows[:, -3], rows[:, -2], rows[:, -1] > 0.5

    if D.fxx is None:
        K, k, d1, d2, ok = sweep(xs)
    else:  # the DDP sweep only in the DDP phase: the Gauss-Newton one has fewer ops per stage

        def ddp():
            fux_T = jnp.swapaxes(D.fux, 2, 3)
            fzz = jnp.concatenate(
                [jnp.concatenate([D.fxx, fux_T], axis=3), jnp.concatenate([D.fux, D.fuu], axis=3)], axis=2
            )  # [Tp, n, n+m, n+m], stacked like czz
            return sweep(xs + (fzz,))

        K, k, d1, d2, ok = jax.lax.cond(second, ddp, lambda: sweep(xs))
    d1, d2, ok = jnp.sum(d1), jnp.sum(d2), jnp.all(ok)
    return BackwardPass(jnp.where(ok, K, 0.0), jnp.where(ok, k, 0.0), jnp.where(ok, d1, 0.0), jnp.where(ok, d2, 0.0), ok)


# ----------------------------------------------------------------------------- the iteration


class _Carry(NamedTuple):
    xs: Any
    us: Any
    J: Any
    running: Any
    phi: Any
    D: Derivatives
    mu: Any
    it: Any
    status: Any
    trace_J: Any
    trace_mu: Any
    trace_alpha: Any
    trace_expected: Any
    trace_accepted: Any
    trace_ddp: Any
    trace_curvature: Any
    near: Any  # in the DDP phase (second-order terms on)
    first_trial: Any  # line-search batch to start from: one above the last accepted one
    K: Any  # gains of the last backward pass
    k: Any
    gains_current: Any  # K, k are those of the backward pass at (xs, us) with mu, near
    rel_prev: Any  # relative decrease of the last accepted step (inf before the first)


def _numpy(traceable: bool):
    """The array module of the iteration's bookkeeping: jax.numpy inside a compiled loop, NumPy
    for a backend driven from Python (MuJoCo), where every eager jax.numpy call is a dispatch
    and a copy (about 1 ms each on the fish's arrays)."""
    return jnp if traceable else np


def _set(a, i, v):
    """``a.at[i].set(v)`` for a JAX array; a changed copy for a NumPy one."""
    if isinstance(a, np.ndarray):
        a = a.copy()
        a[int(i)] = v
        return a
    return a.at[i].set(v)


def _cond(traceable: bool, pred, true_fn, false_fn):
    if traceable:
        return jax.lax.cond(pred, true_fn, false_fn)
    return true_fn() if bool(pred) else false_fn()


def _while(traceable: bool, cond_fn, body_fn, init):
    if traceable:
        return jax.lax.while_loop(cond_fn, body_fn, init)
    val = init
    while bool(cond_fn(val)):
        val = body_fn(val)
    return val


class _Trial(NamedTuple):
    i: Any  # index of the next batch of step sizes
    found: Any
    xs: Any
    us: Any
    J: Any
    running: Any
    phi: Any
    alpha: Any
    expected: Any


def _line_search(backend, options: Options, x0, c: "_Carry", bw: BackwardPass, T, beta, wanted) -> _Trial:
    """Backtracking over ``options.alphas``, ``backend.batch`` step sizes per trial (tried at once).

    It starts one trial above the last accepted one (after a failure: at alpha = 1), so a
    solver that crawls at small alphas does not pay for every larger alpha on every iteration.

    Accepts the largest alpha whose true decrease is positive and at least ``armijo`` times the
    model's prediction ``-(alpha d1 + alpha^2 d2 / 2)``; ``found`` is False when none is.
    """
    xp = _numpy(backend.traceable)
    B = backend.batch
    n_batches = -(-len(options.alphas) // B)
    padded = list(options.alphas) + [options.alphas[-1]] * (n_batches * B - len(options.alphas))
    alphas = xp.asarray(padded).reshape(n_batches, B)

    def trial(t: _Trial) -> _Trial:
        a = alphas[t.i]
        ls = backend.line_search(x0, c.xs, c.us, bw.K, bw.k, a, T, beta)
        J_a = ls.running + beta**T * ls.phi
        expected = -(a * bw.d1 + 0.5 * a**2 * bw.d2)
        decrease = c.J - J_a
        good = xp.isfinite(J_a) & (decrease > 0) & (expected > 0) & (decrease >= options.armijo * expected)
        j = xp.argmax(good)
        return _Trial(t.i + 1, xp.any(good), ls.xs[j], ls.us[j], J_a[j], ls.running[j], ls.phi[j], a[j], expected[j])

    init = _Trial(c.first_trial, xp.asarray(False), c.xs, c.us, c.J, c.running, c.phi, xp.asarray(0.0), xp.asarray(0.0))
    return _while(backend.traceable, lambda t: wanted & ~t.found & (t.i < n_batches) & bw.ok, trial, init)


def _iterate(backend, options: Options, x0, us0, T, beta, D0: Derivatives | None = None, start=0):
    """Run iLQR from ``us0``; returns the final carry. Written once for every backend.

    A continuation passes ``D0``, the derivatives of a solve whose plan ``us0`` extends: its
    stages k < ``start`` are reused, not recomputed (the same values: the same (x, u)).
    """
    traceable = backend.traceable
    xp = _numpy(traceable)
    blocked = getattr(backend, "blocked", False)
    # The DDP phase only where the backend has second derivatives: for one without (MuJoCo) the
    # phase would change nothing but turn a failed step into an identical retry before mu grows.
    ddp = bool(options.second_order and getattr(backend, "second_order", False))
    n_iter = options.max_iter
    first = backend.rollout(x0, us0, T, beta)
    D_first = (
        backend.derivatives(first.xs, first.us, T)
        if D0 is None
        else backend.derivatives(first.xs, first.us, T, start=start, previous=D0)
    )
    J0 = first.running + beta**T * first.phi
    finite0 = xp.isfinite(J0) & xp.all(xp.isfinite(first.xs))
    carry = _Carry(
        xs=first.xs,
        us=first.us,
        J=J0,
        running=first.running,
        phi=first.phi,
        D=D_first,
        mu=xp.asarray(0.0, dtype=xp.float64),  # strong-typed: no recompile of backward_pass
        it=xp.asarray(0),
        status=xp.where(finite0, Status.RUNNING.value, Status.NON_FINITE.value),
        trace_J=_set(xp.full(n_iter + 1, xp.nan), 0, J0),
        trace_mu=xp.zeros(n_iter),
        trace_alpha=xp.zeros(n_iter),
        trace_expected=xp.zeros(n_iter),
        trace_accepted=xp.zeros(n_iter, dtype=bool),
        trace_ddp=xp.zeros(n_iter, dtype=bool),
        trace_curvature=xp.zeros(n_iter, dtype=bool),
        near=xp.asarray(False),
        first_trial=xp.asarray(0),
        K=jnp.zeros((us0.shape[0], us0.shape[1], first.xs.shape[1])) if traceable else None,
        k=jnp.zeros(us0.shape) if traceable else None,
        gains_current=xp.asarray(False),
        rel_prev=xp.asarray(np.inf),
    )

    def step(c: _Carry) -> _Carry:
        bw = backward_pass(c.D, c.mu, beta, T, c.near, blocked=blocked)
        if not traceable:
            bw = BackwardPass(*jax.device_get(tuple(bw)))  # NumPy from here on (see _numpy)
        stationary = bw.ok & (-bw.d1 <= options.gtol * (1.0 + xp.abs(c.J)))
        ls = _line_search(backend, options, x0, c, bw, T, beta, ~stationary)
        accepted = ls.found & bw.ok & ~stationary
        xs_new = xp.where(accepted, ls.xs, c.xs)
        us_new = xp.where(accepted, ls.us, c.us)
        J_new = xp.where(accepted, ls.J, c.J)
        rel = (c.J - J_new) / xp.maximum(xp.abs(c.J), 1e-300)
        # DDP phase: switch on after a full Gauss-Newton step with a small relative decrease (near
        # the optimum), or after a step accepted only at alpha < ddp_alpha (the Gauss-Newton
        # model is poor: the dynamics' curvature matters); a failed DDP step falls back to
        # Gauss-Newton without raising mu.
        near_new = xp.where(
            stationary,
            c.near,  # nothing changed: keep the phase (and the gains of this backward pass)
            ddp
            & accepted
            & (c.near | ((ls.alpha == 1.0) & (rel < options.ddp_switch)) | (ls.alpha < options.ddp_alpha)),
        )
        ddp_failed = c.near & ~accepted & ~stationary
        # The dynamics' second derivatives: on entering the DDP phase and after large or damped
        # steps, or when the decrease shrank by less than 10x since the last step (a curvature
        # gone stale converges only linearly); otherwise those of the previous plan are kept
        # (Options.curvature_refresh).
        refresh = near_new & (
            ~c.near | (rel > options.curvature_refresh) | (ls.alpha < 1.0) | (rel > 0.1 * c.rel_prev)
        )
        D_new = _cond(traceable, accepted, lambda: backend.derivatives(xs_new, us_new, T, refresh), lambda: c.D)
        if D_new.fxx is not None:
            keep = ~refresh
            D_new = D_new._replace(**{
                name: xp.where(keep, getattr(c.D, name), getattr(D_new, name)) for name in ("fxx", "fuu", "fux")
            })
        du = xp.max(xp.abs(us_new - c.us))
        small_step = du <= options.utol * (1.0 + xp.max(xp.abs(c.us)))
        converged = stationary | (accepted & ((rel < options.rtol) | small_step))
        mu_up = xp.maximum(options.mu_min, c.mu * options.mu_factor)
        mu_down = xp.where(c.mu / options.mu_factor < options.mu_min, 0.0, c.mu / options.mu_factor)
        mu_new = xp.where(accepted, mu_down, xp.where(stationary | ddp_failed, c.mu, mu_up))
        failed = ~accepted & ~stationary & (mu_new > options.mu_max)
        it_new = c.it + 1
        status = xp.where(
            converged,
            Status.CONVERGED.value,
            xp.where(
                failed,
                Status.NO_DESCENT.value,
                xp.where(it_new >= n_iter, Status.MAX_ITERATIONS.value, Status.RUNNING.value),
            ),
        )
        return _Carry(
            xs=xs_new,
            us=us_new,
            J=J_new,
            running=xp.where(accepted, ls.running, c.running),
            phi=xp.where(accepted, ls.phi, c.phi),
            D=D_new,
            mu=mu_new,
            it=it_new,
            status=status,
            trace_J=_set(c.trace_J, it_new, J_new),
            trace_mu=_set(c.trace_mu, c.it, c.mu),
            trace_alpha=_set(c.trace_alpha, c.it, xp.where(accepted, ls.alpha, 0.0)),
            trace_expected=_set(c.trace_expected, c.it, xp.where(accepted, ls.expected, 0.0)),
            trace_accepted=_set(c.trace_accepted, c.it, accepted),
            trace_ddp=_set(c.trace_ddp, c.it, c.near & ~stationary),
            trace_curvature=_set(c.trace_curvature, c.it, accepted & refresh),
            near=near_new,
            first_trial=xp.where(accepted, xp.maximum(ls.i - 2, 0), 0),
            K=bw.K,
            k=bw.k,
            gains_current=stationary,  # then xs, us, mu and the phase are those of bw
            rel_prev=xp.where(accepted, rel, c.rel_prev),
        )

    running = lambda c: c.status == Status.RUNNING.value  # noqa: E731
    carry = _while(traceable, running, step, carry)
    # Gains about the returned plan: a backward pass there with the final regularization (0
    # after a converged run unless a failure raised it) and DDP terms if it ended in that phase.
    K, k = _cond(
        traceable,
        carry.gains_current,
        lambda: (carry.K, carry.k),
        lambda: tuple(backward_pass(carry.D, carry.mu, beta, T, carry.near, blocked=blocked)[:2]),
    )
    # Scalars and the trace in one buffer: a solve hands back 5 arrays, not 13 (each transfer
    # costs tens of microseconds, a noticeable share of a millisecond solve).
    pad = lambda a: jnp.concatenate([jnp.asarray(a, jnp.float64), jnp.zeros(1)])  # noqa: E731
    meta = jnp.concatenate([
        jnp.stack([carry.running, carry.phi, carry.it, carry.status]).astype(jnp.float64),
        carry.trace_J, pad(carry.trace_mu), pad(carry.trace_alpha), pad(carry.trace_expected),
        pad(carry.trace_accepted), pad(carry.trace_ddp), pad(carry.trace_curvature),
    ])
    D_out = None if D0 is None else carry.D._replace(fxx=None, fuu=None, fux=None)  # for a continuation
    return _Output(carry.xs, carry.us, K, k, meta, D_out)


class _Output(NamedTuple):
    """What a solve hands back to Python (not the derivatives: they stay on the device).

    meta = [running, phi, iterations, status, trace_J [N+1], trace_mu, trace_alpha,
    trace_expected, trace_accepted, trace_ddp, trace_curvature (each padded to N+1)],
    N = Options.max_iter.
    """

    xs: Any
    us: Any
    K: Any
    k: Any
    meta: Any
    D: Any = None  # the derivatives along (xs, us): stay on the device (a continuation reuses them)


# ----------------------------------------------------------------------------- programs and solve

TRACE_COUNT = 0  # how many times a solver program was traced (compiled); read by tests


_PROGRAMS: dict = {}


def _split(functions):
    """Split (f, c, phi) into a hashable static structure and their array leaves.

    Functions that are JAX pytrees (the quadratic costs, :class:`LinearDynamics`) carry their
    weights, targets and matrices as array leaves; those become *arguments* of the compiled
    program, so problems that differ only in such data share one compilation. Anything else
    (a plain Python function, a float) is part of the static key.
    """
    leaves, treedef = jax.tree_util.tree_flatten(functions)
    is_array = tuple(isinstance(leaf, (jax.Array, np.ndarray)) for leaf in leaves)
    static = tuple(None if a else leaf for leaf, a in zip(leaves, is_array))
    dynamic = tuple(jnp.asarray(leaf) for leaf, a in zip(leaves, is_array) if a)
    return (treedef, static, is_array), dynamic


_SPLITS: "weakref.WeakKeyDictionary[Problem, tuple]" = weakref.WeakKeyDictionary()


def _program(problem: Problem, capacity: int, options: Options, blocked: bool = False):
    """The compiled solver for these functions' structure, capacity, options and ``blocked``
    (skip blocks of padded stages: a program for many horizons); and its data."""
    # A Problem is frozen: split it (and upload its arrays) once. A NumPy array inside a user's
    # pytree changed in place afterwards is not seen: build a new Problem (or use jnp arrays).
    split = _SPLITS.get(problem)
    if split is None:
        split = _SPLITS[problem] = _split((problem.dynamics, problem.running_cost, problem.terminal_cost))
    structure, dynamic = split
    key = (structure, capacity, options, blocked)
    prog = _PROGRAMS.get(key)
    if prog is None:
        treedef, static, is_array = structure

        def run(dynamic, x0, us0, T, beta, D0=None, start=0):
            global TRACE_COUNT
            TRACE_COUNT += 1
            it = iter(dynamic)
            leaves = [next(it) if a else leaf for leaf, a in zip(static, is_array)]
            f, c, phi = jax.tree_util.tree_unflatten(treedef, leaves)
            backend = JaxBackend(f, c, phi, capacity, second_order=options.second_order, blocked=blocked)
            return _iterate(backend, options, x0, us0, T, beta, D0, start)

        prog = _PROGRAMS[key] = jax.jit(run)
    return prog, dynamic


def check_horizon(T, capacity=None) -> tuple[int, int]:
    """(T, capacity) as ints, validated: T >= 1, capacity >= T (default T)."""
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 1:
        raise ValueError(f"`T` must be an integer >= 1; got {T!r}")
    T = int(T)
    capacity = T if capacity is None else capacity
    if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < T:
        raise ValueError(f"`capacity` must be an integer >= T = {T}; got {capacity!r}")
    return T, int(capacity)


def solve(
    problem: Problem,
    T: int,
    us_init=None,
    *,
    options: Options | None = None,
    capacity: int | None = None,
    x0=None,
    extends: Solution | None = None,
) -> Solution:
    """Solve FH-OCP at horizon ``T`` from ``problem.x0`` (or ``x0``) by iLQR.

    Args:
      problem: the :class:`Problem` (its ``beta`` weights the stages).
      T: the horizon, an integer >= 1.
      us_init: initial controls [T, m]; zeros when omitted.
      options: :class:`Options`.
      capacity: the padded horizon the program is compiled for (>= T). Solving many horizons
        with one capacity compiles once, and such a program skips the padded stages in blocks
        of ``BLOCK`` (a short T in a long program costs about what T costs). Without it the
        program is for T alone (compiles faster, ~15% faster at T).
      x0: start state overriding ``problem.x0`` (checked for shape and finiteness only).
      extends: a Solution of this problem, with the same options, capacity and x0, at a
        horizon <= T (a continuation in T): the solve starts from its controls padded with
        zeros (instead of ``us_init``) and reuses its derivatives on the stages they share, so
        only the new stages are linearized. The result is that of ``us_init = [extends.us, 0]``
        (the same arithmetic), one linearization cheaper.
    """
    options = Options() if options is None else options
    if not isinstance(options, Options):
        raise TypeError(f"`options` must be a freehorizon.Options; got {type(options).__name__}")
    blocked = capacity is not None
    T, capacity = check_horizon(T, capacity)
    n, m = problem.state_dim, problem.control_dim
    x0 = problem.x0 if x0 is None else as_vector(x0, "x0", size=n)
    x0 = np.asarray(x0, np.float64)
    if extends is not None:
        if us_init is not None:
            raise ValueError("Pass `us_init` or `extends`, not both: `extends` starts from its own controls.")
        us_init = np.zeros((T, m))
        us_init[: min(T, extends.us.shape[0])] = extends.us[:T]
    if us_init is None:
        us_init = np.zeros((T, m))
    us_init = np.asarray(us_init, dtype=np.float64)
    if us_init.shape != (T, m):
        raise ValueError(f"`us_init` must have shape (T, m) = ({T}, {m}); got {us_init.shape}.")
    if not np.all(np.isfinite(us_init)):
        raise ValueError("`us_init` contains NaN or inf; pass finite controls.")
    us_pad = np.zeros((capacity, m))
    us_pad[:T] = us_init
    prog, data = _program(problem, capacity, options, blocked)
    if not blocked:  # a program for one horizon: no continuation (it would cost every solve two buffers)
        if extends is not None:
            raise ValueError("`extends` needs `capacity`: a continuation runs in a program padded for many horizons.")
        out = prog(data, x0, us_pad, np.int64(T), np.float64(problem.beta))
        return _to_solution(out, T, problem.beta)
    D0, start = _no_linearization(prog, problem, capacity), 0
    if extends is not None:
        lin = extends._linearization
        if (
            lin is None or lin.program is not prog or lin.data is not data or extends.T > T
            or extends.beta != problem.beta or not np.array_equal(lin.x0, x0)
        ):
            raise ValueError(
                "`extends` must be a Solution of this problem solved with the same options, capacity "
                f"and x0, at a horizon <= T = {T}; pass its controls as `us_init` instead."
            )
        D0, start = lin.D, extends.T
    # NumPy arguments go to the compiled program directly (jnp.asarray on each costs more than the call).
    out = prog(data, x0, us_pad, np.int64(T), np.float64(problem.beta), D0, np.int64(start))
    return _to_solution(out, T, problem.beta, _Linearization(out.D, prog, data, x0))


class _Linearization(NamedTuple):
    """What a continuation needs of a solve: its first derivatives, and what they belong to."""

    D: Derivatives  # first derivatives only: the curvature is recomputed when a DDP phase starts
    program: Any
    data: Any
    x0: np.ndarray


_ZEROS: dict = {}


def _no_linearization(prog, problem: Problem, capacity: int) -> Derivatives:
    """Zero first derivatives of the program's shapes: what a solve that continues nothing passes."""
    D = _ZEROS.get(prog)
    if D is None:
        n, m, Tp = problem.state_dim, problem.control_dim, capacity
        z = lambda *shape: jnp.zeros(shape)  # noqa: E731
        D = _ZEROS[prog] = Derivatives(z(Tp, n, n), z(Tp, n, m), z(Tp, n), z(Tp, m), z(Tp, n, n), z(Tp, m, m), z(Tp, m, n), z(n), z(n, n))
    return D


def solve_backend(backend, x0, T: int, us_init, *, beta: float = 1.0, options: Options | None = None) -> Solution:
    """The same iLQR over any backend (e.g. MuJoCo's C library), driven from Python.

    ``backend`` provides ``capacity``, ``batch`` (step sizes per line-search trial),
    ``traceable`` (False here), ``rollout(x0, us, T, beta) -> Rollout``,
    ``line_search(x0, xs, us, K, k, alphas [batch], T, beta) -> Rollout`` (stacked over alphas)
    and ``derivatives(xs, us, T) -> Derivatives`` in the tangent space used by ``K``.
    ``us_init`` is [T, m]; it is padded to ``backend.capacity``.
    """
    options = Options() if options is None else options
    us_init = np.asarray(us_init, dtype=np.float64)
    if us_init.ndim != 2 or us_init.shape[0] != T:
        raise ValueError(f"`us_init` must have shape (T, m) with T = {T}; got {us_init.shape}.")
    if not 1 <= T <= backend.capacity:
        raise ValueError(f"`T` must lie in [1, backend.capacity = {backend.capacity}]; got {T}")
    us_pad = np.zeros((backend.capacity, us_init.shape[1]))
    us_pad[:T] = us_init
    out = _iterate(backend, options, np.asarray(x0, dtype=np.float64), us_pad, T, beta)
    return _to_solution(out, T, beta)


def _to_solution(out: "_Output", T: int, beta: float, linearization: "_Linearization | None" = None) -> Solution:
    c = _Output(*jax.device_get(tuple(out[:5])))  # not D: it stays on the device
    meta = np.asarray(c.meta)
    running, phi, iterations, status = float(meta[0]), float(meta[1]), int(meta[2]), int(meta[3])
    trace_J, trace_mu, trace_alpha, trace_expected, trace_accepted, trace_ddp, trace_curvature = meta[4:].reshape(7, -1)
    trace = tuple(
        IterationRecord(
            iteration=i,
            cost=float(trace_J[i]),
            mu=float(trace_mu[i]),
            alpha=float(trace_alpha[i]),
            expected_decrease=float(trace_expected[i]),
            accepted=bool(trace_accepted[i]),
            second_order=bool(trace_ddp[i]),
            curvature=bool(trace_curvature[i]),
        )
        for i in range(iterations)
    )
    return Solution(
        xs=np.asarray(c.xs)[: T + 1],
        us=np.asarray(c.us)[:T],
        K=np.asarray(c.K)[:T],
        k=np.asarray(c.k)[:T],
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
