"""The iteration of iLQR, written once for every backend (mechanical split; reworked next)."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon.ilqr.backend import Derivatives
from freehorizon.ilqr.options import Options
from freehorizon.ilqr.result import Status
from freehorizon.ilqr.riccati import BackwardPass, backward_pass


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
