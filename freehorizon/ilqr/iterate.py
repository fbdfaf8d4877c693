"""The iteration of iLQR, written once for every backend.

One step from the carry (the plan xs [Tp+1, n], us [Tp, m], its cost J, derivatives D, mu and
the phase):

    bw  = backward_pass(D, mu, beta, T, ddp_phase)     gains K, k; d1 = sum beta^k k'Qu
          (box = (u_min - us, u_max - us) with limits)  k from the box QP, K on its free controls
    stationary  = -d1 <= gtol (1 + |J|)                the plan is stationary: stop there
    ls  = _line_search(...)                            backtracking over Options.alphas
    _accept -> _anderson -> _next_phase -> _refresh_curvature -> _next_mu -> _status, and
    _record writes the step into the Trace.

Each piece is a pure function of (carry, the step's results, options). JAX systems run the
step inside one ``lax.while_loop``; a backend that is not traceable (MuJoCo) runs the same
step from Python with NumPy bookkeeping (``_array_module``).

With control limits the plan stays in the box (the backend clamps every control it applies) and
the tests are unchanged: k is the box QP's minimizer, so k'Qu <= -k'(Quu + mu I)k and -d1 is 0
only when every k is 0, i.e. only when no stage's QP can move (the projected gradient is zero:
the KKT conditions of the limited problem); the predicted decrease is that of the model along
alpha k, which stays in the box for alpha in [0, 1] (the box is convex and holds 0 and k), and
the Armijo test compares it with the true decrease of the clamped rollout, so no accepted step
raises J.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon.ilqr.backend import Backend, Derivatives
from freehorizon.ilqr.options import (
    CURVATURE_STALE_RATIO, REL_DECREASE_FLOOR, RESUME_BATCHES_ABOVE, Options,
)
from freehorizon.ilqr.result import Status
from freehorizon.ilqr.riccati import BackwardPass, backward_pass


class Trace(NamedTuple):
    """The per-iteration record: arrays over iterations i < N = Options.max_iter."""

    J: Any  # [N+1] the cost before iteration i; J[i+1] after it
    mu: Any  # [N] the regularization of iteration i's backward pass
    alpha: Any  # [N] the accepted step size (0: none accepted)
    expected: Any  # [N] the model's predicted decrease at alpha (0: none accepted)
    accepted: Any  # [N] bool
    ddp: Any  # [N] bool: the step came from the DDP sweep
    curvature: Any  # [N] bool: the dynamics' second derivatives were recomputed after the step
    trials: Any  # [N] line-search batches tried (0: stationary or no positive-definite sweep)
    extrapolated: Any  # [N] bool: the Anderson-extrapolated plan replaced the step's (Options.anderson)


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
    trace: Trace
    ddp_phase: Any  # the second-order terms are on
    start_batch: Any  # the line-search batch the next iteration starts from
    K: Any  # gains of the last backward pass
    k: Any
    clamped: Any  # [Tp, m] its clamped controls (None without limits)
    gains_at_plan: Any  # K, k are those of a backward pass at (xs, us) with mu and ddp_phase
    prev_rel_decrease: Any  # relative decrease of the last accepted step (inf before the first)
    small_steps: Any  # consecutive accepted steps (to the last) whose relative decrease is below rtol
    history: Any = None  # Options.anderson > 0: _History of the last accepted steps; else None


class _History(NamedTuple):
    """The last m + 1 accepted steps, oldest first: g = the plan a step produced [m+1, Tp, m_u],
    f = g - the plan it started from; ``count`` of them are filled (the rest zeros)."""

    g: Any
    f: Any
    count: Any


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


class _Step(NamedTuple):
    """The plan after the line search: the trial's when ``accepted``, else the carry's."""

    accepted: Any
    xs: Any
    us: Any
    J: Any
    running: Any
    phi: Any
    rel: Any  # relative decrease (J_old - J) / |J_old|; 0 when not accepted


def _array_module(traceable: bool):
    """The array module of the iteration's bookkeeping: jax.numpy inside a compiled loop, NumPy
    for a backend driven from Python (MuJoCo), where every eager jax.numpy call is a dispatch
    and a copy, which costs more than the arithmetic it does."""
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


def _line_search(backend: Backend, options: Options, x0, carry: _Carry, bw: BackwardPass, T, beta, wanted) -> _Trial:
    """Backtracking over ``options.alphas``, ``backend.batch`` step sizes per trial (tried at once).

    It starts at ``carry.start_batch`` (``RESUME_BATCHES_ABOVE`` above the last accepted one;
    after a failure: at alpha = 1), so a solver that crawls at small alphas does not pay for
    every larger alpha on every iteration.

    Accepts the largest alpha whose true decrease is positive and at least ``armijo`` times the
    model's prediction ``-(alpha d1 + alpha^2 d2 / 2)``; ``found`` is False when none is.
    """
    xp = _array_module(backend.traceable)
    B = backend.batch
    n_batches = -(-len(options.alphas) // B)
    padded = list(options.alphas) + [options.alphas[-1]] * (n_batches * B - len(options.alphas))
    alphas = xp.asarray(padded).reshape(n_batches, B)

    def trial(t: _Trial) -> _Trial:
        a = alphas[t.i]
        ls = backend.line_search(x0, carry.xs, carry.us, bw.K, bw.k, a, T, beta)
        J_a = ls.running + beta**T * ls.phi
        expected = -(a * bw.d1 + 0.5 * a**2 * bw.d2)
        decrease = carry.J - J_a
        good = xp.isfinite(J_a) & (decrease > 0) & (expected > 0) & (decrease >= options.armijo * expected)
        j = xp.argmax(good)
        return _Trial(t.i + 1, xp.any(good), ls.xs[j], ls.us[j], J_a[j], ls.running[j], ls.phi[j], a[j], expected[j])

    init = _Trial(
        carry.start_batch, xp.asarray(False), carry.xs, carry.us, carry.J, carry.running, carry.phi,
        xp.asarray(0.0), xp.asarray(0.0),
    )
    return _while(backend.traceable, lambda t: wanted & ~t.found & (t.i < n_batches) & bw.ok, trial, init)


def _relative_decrease(xp, J_old, J):
    """(J_old - J) / |J_old|, with |J_old| floored at ``REL_DECREASE_FLOOR``."""
    return (J_old - J) / xp.maximum(xp.abs(J_old), REL_DECREASE_FLOOR)


def _accept(xp, carry: _Carry, bw: BackwardPass, ls: _Trial, stationary) -> _Step:
    """The trial's plan if the line search found a step (and the plan was not stationary)."""
    accepted = ls.found & bw.ok & ~stationary
    J = xp.where(accepted, ls.J, carry.J)
    return _Step(
        accepted=accepted,
        xs=xp.where(accepted, ls.xs, carry.xs),
        us=xp.where(accepted, ls.us, carry.us),
        J=J,
        running=xp.where(accepted, ls.running, carry.running),
        phi=xp.where(accepted, ls.phi, carry.phi),
        rel=_relative_decrease(xp, carry.J, J),
    )


def _anderson(backend: Backend, xp, options: Options, x0, carry: _Carry, step: _Step, T, beta):
    """Anderson acceleration of an accepted step (type II, depth m = ``options.anderson``).

    The iteration maps the plan u to g(u) (one iLQR step); after an accepted step the history
    holds the last m + 1 pairs (g_j, f_j = g_j - u_j), and with dG, dF their consecutive
    differences [N, m] (N = Tp m_u, controls flattened)

        gamma = argmin |f - dF gamma|                 (least squares, minimum norm)
        u_aa  = clip(g - dG gamma, u_min, u_max)

    (Walker and Ni 2011: a multisecant quasi-Newton step on g(u) = u). u_aa is rolled out and
    replaces the step's plan only if its cost is finite and lower, so J still never rises; a
    step that is not accepted leaves the history as it was. Returns (step, history, taken).
    """
    h = carry.history
    push = lambda buf, row: xp.concatenate([buf[1:], row[None]])  # noqa: E731
    g = xp.where(step.accepted, push(h.g, step.us), h.g)
    f = xp.where(step.accepted, push(h.f, step.us - carry.us), h.f)
    count = xp.where(step.accepted, xp.minimum(h.count + 1, options.anderson + 1), h.count)
    history = _History(g, f, count)
    m = options.anderson
    valid = xp.arange(m) >= m + 1 - count  # difference j joins entries j and j + 1, both filled
    dF = xp.where(valid[:, None], (f[1:] - f[:-1]).reshape(m, -1), 0.0).T
    dG = xp.where(valid[:, None], (g[1:] - g[:-1]).reshape(m, -1), 0.0).T
    gamma = xp.linalg.lstsq(dF, f[-1].reshape(-1), **({} if xp is jnp else {"rcond": None}))[0]
    u_aa = step.us - (dG @ gamma).reshape(step.us.shape)
    if getattr(backend, "u_min", None) is not None:
        u_aa = xp.clip(u_aa, backend.u_min, backend.u_max)
    tried = step.accepted & (count >= 2)

    def rolled():
        r = backend.rollout(x0, u_aa, T, beta)
        return r.xs, r.us, r.running, r.phi

    xs_aa, us_aa, running_aa, phi_aa = _cond(
        backend.traceable, tried, rolled, lambda: (step.xs, step.us, step.running, step.phi))
    J_aa = running_aa + beta**T * phi_aa
    taken = tried & xp.isfinite(J_aa) & (J_aa < step.J)
    J = xp.where(taken, J_aa, step.J)
    step = step._replace(
        xs=xp.where(taken, xs_aa, step.xs), us=xp.where(taken, us_aa, step.us), J=J,
        running=xp.where(taken, running_aa, step.running), phi=xp.where(taken, phi_aa, step.phi),
        rel=_relative_decrease(xp, carry.J, J),
    )
    return step, history, taken


def _next_phase(xp, options: Options, ddp_available: bool, carry: _Carry, ls: _Trial, step: _Step, stationary):
    """Whether the next step is a DDP step.

    The phase starts after a full Gauss-Newton step with a small relative decrease (near the
    optimum) or after a step accepted only at alpha < ``ddp_alpha`` (the Gauss-Newton model is
    poor: the dynamics' curvature matters), and lasts while steps are accepted; a failed DDP
    step falls back to Gauss-Newton (without raising mu). At a stationary plan nothing
    changed: the phase, and the gains of this backward pass, are kept.
    """
    full_step = ls.alpha == 1.0
    small_gain = step.rel < options.ddp_switch
    damped = ls.alpha < options.ddp_alpha
    enter_ddp = (full_step & small_gain) | damped
    return xp.where(stationary, carry.ddp_phase, ddp_available & step.accepted & (carry.ddp_phase | enter_ddp))


def _refresh_curvature(options: Options, carry: _Carry, ls: _Trial, step: _Step, ddp_phase):
    """Whether the dynamics' second derivatives are recomputed at the new plan.

    In the DDP phase: on entering it, after a large (``curvature_refresh``) or damped step, or
    when the decrease shrank by less than 1 / ``CURVATURE_STALE_RATIO`` since the last step (a
    curvature gone stale converges only linearly); otherwise those of the previous plan are kept.
    """
    entering = ~carry.ddp_phase
    large_gain = step.rel > options.curvature_refresh
    partial_step = ls.alpha < 1.0
    stale = step.rel > CURVATURE_STALE_RATIO * carry.prev_rel_decrease
    return ddp_phase & (entering | large_gain | partial_step | stale)


def _derivatives_after(backend: Backend, xp, carry: _Carry, step: _Step, T, refresh) -> Derivatives:
    """The derivatives at the new plan (the carry's when no step was accepted); the second
    ones are the carry's unless ``refresh``."""
    D = _cond(backend.traceable, step.accepted, lambda: backend.derivatives(step.xs, step.us, T, refresh), lambda: carry.D)
    if D.fxx is None:
        return D
    keep = ~refresh
    return D._replace(**{name: xp.where(keep, getattr(carry.D, name), getattr(D, name)) for name in ("fxx", "fuu", "fux")})


def _next_mu(xp, options: Options, mu, accepted, hold):
    """The Levenberg-Marquardt schedule: down by ``mu_factor`` after a success (to 0 below
    ``mu_min``), kept when ``hold`` (a stationary plan, or a failed DDP step that falls back to
    Gauss-Newton), else up to ``max(mu_min, mu * mu_factor)``."""
    mu_up = xp.maximum(options.mu_min, mu * options.mu_factor)
    mu_down = xp.where(mu / options.mu_factor < options.mu_min, 0.0, mu / options.mu_factor)
    return xp.where(accepted, mu_down, xp.where(hold, mu, mu_up))


def _small_steps(xp, options: Options, carry: _Carry, step: _Step, ls: _Trial):
    """The run of consecutive small accepted steps, this one included: +1 after such a step, 0
    after a larger accepted one, kept when none was accepted.

    A step is small when its relative decrease is below ``rtol``; with ``rtol_window`` > 1 its
    predicted decrease (the model's, at the accepted alpha) must be below ``rtol |J|`` too, so
    a run of steps that the model expected to gain more (a poor model, not a converged plan)
    does not stop the solve.
    """
    small = step.rel < options.rtol
    if options.rtol_window > 1:
        small = small & (ls.expected < options.rtol * xp.maximum(xp.abs(carry.J), REL_DECREASE_FLOOR))
    return xp.where(step.accepted, xp.where(small, carry.small_steps + 1, 0), carry.small_steps)


def _status(xp, options: Options, carry: _Carry, step: _Step, stationary, mu, small_steps):
    """Converged (stationary; or an accepted step that ends a run of ``rtol_window`` accepted
    steps with relative decreases below ``rtol``, or whose control change is below ``utol``),
    no descent (mu past ``mu_max``), the iteration limit, or running."""
    du = xp.max(xp.abs(step.us - carry.us))
    small_step = du <= options.utol * (1.0 + xp.max(xp.abs(carry.us)))
    converged = stationary | (step.accepted & ((small_steps >= options.rtol_window) | small_step))
    failed = ~step.accepted & ~stationary & (mu > options.mu_max)
    out_of_iterations = carry.it + 1 >= options.max_iter
    return xp.where(
        converged,
        Status.CONVERGED.value,
        xp.where(failed, Status.NO_DESCENT.value, xp.where(out_of_iterations, Status.MAX_ITERATIONS.value, Status.RUNNING.value)),
    )


def _record(trace: Trace, i, *, J, mu, alpha, expected, accepted, ddp, curvature, trials, extrapolated) -> Trace:
    """Iteration ``i`` written into the trace (its resulting cost J at i + 1)."""
    values = Trace(J, mu, alpha, expected, accepted, ddp, curvature, trials, extrapolated)
    return Trace(*(_set(a, i + 1 if name == "J" else i, v) for name, a, v in zip(Trace._fields, trace, values)))


def _box(backend: Backend, us):
    """The backward pass's ``box`` at the plan us [Tp, m]: (u_min - us, u_max - us), or None
    for a backend without limits."""
    u_min = getattr(backend, "u_min", None)
    if u_min is None:
        return None
    return (u_min - us, backend.u_max - us)


def _initial(backend: Backend, options: Options, x0, us0, T, beta, D0, start) -> _Carry:
    """The carry at the initial guess: its rollout (which projects it onto the box of a backend
    with limits), derivatives (stages k < ``start`` from ``D0``: a continuation) and an empty
    trace; NON_FINITE when the rollout is not finite."""
    xp = _array_module(backend.traceable)
    bounded = getattr(backend, "u_min", None) is not None
    N = options.max_iter
    first = backend.rollout(x0, us0, T, beta)
    J0 = first.running + beta**T * first.phi
    finite0 = xp.isfinite(J0) & xp.all(xp.isfinite(first.xs))
    zeros = lambda dtype=float: xp.zeros(N, dtype=dtype)  # noqa: E731
    return _Carry(
        xs=first.xs,
        us=first.us,
        J=J0,
        running=first.running,
        phi=first.phi,
        D=backend.derivatives(first.xs, first.us, T, start=start, previous=D0),
        mu=xp.asarray(0.0, dtype=xp.float64),  # strong-typed: no recompile of backward_pass
        it=xp.asarray(0),
        status=xp.where(finite0, Status.RUNNING.value, Status.NON_FINITE.value),
        trace=Trace(
            J=_set(xp.full(N + 1, xp.nan), 0, J0), mu=zeros(), alpha=zeros(), expected=zeros(),
            accepted=zeros(bool), ddp=zeros(bool), curvature=zeros(bool), trials=zeros(int),
            extrapolated=zeros(bool),
        ),
        ddp_phase=xp.asarray(False),
        start_batch=xp.asarray(0),
        K=jnp.zeros((us0.shape[0], us0.shape[1], first.xs.shape[1])) if backend.traceable else None,
        k=jnp.zeros(us0.shape) if backend.traceable else None,
        clamped=jnp.zeros(us0.shape, bool) if backend.traceable and bounded else None,
        gains_at_plan=xp.asarray(False),
        prev_rel_decrease=xp.asarray(np.inf),
        small_steps=xp.asarray(0),
        history=None if not options.anderson else _History(
            g=xp.zeros((options.anderson + 1,) + us0.shape), f=xp.zeros((options.anderson + 1,) + us0.shape),
            count=xp.asarray(0)),
    )


def _iterate(backend: Backend, options: Options, x0, us0, T, beta, D0: Derivatives | None = None, start=0):
    """Run iLQR from ``us0``; returns the final carry, the gains K, k at its plan and their
    clamped controls (None without limits).

    A continuation passes ``D0``, the derivatives of a solve whose plan ``us0`` extends: its
    stages k < ``start`` are reused, not recomputed (the same values: the same (x, u)).
    """
    traceable = backend.traceable
    xp = _array_module(traceable)
    # The DDP phase only where the backend has second derivatives: for one without (MuJoCo) the
    # phase would change nothing but turn a failed step into an identical retry before mu grows.
    ddp_available = bool(options.second_order and backend.second_order)

    def step(carry: _Carry) -> _Carry:
        bw = backward_pass(carry.D, carry.mu, beta, T, carry.ddp_phase, blocked=backend.blocked, box=_box(backend, carry.us))
        if not traceable:
            bw = BackwardPass(*jax.device_get(tuple(bw)))  # NumPy from here on (see _array_module)
        stationary = bw.ok & (-bw.d1 <= options.gtol * (1.0 + xp.abs(carry.J)))
        ls = _line_search(backend, options, x0, carry, bw, T, beta, ~stationary)
        new = _accept(xp, carry, bw, ls, stationary)
        history, extrapolated = carry.history, xp.asarray(False)
        if options.anderson:
            new, history, extrapolated = _anderson(backend, xp, options, x0, carry, new, T, beta)
        ddp_phase = _next_phase(xp, options, ddp_available, carry, ls, new, stationary)
        refresh = _refresh_curvature(options, carry, ls, new, ddp_phase)
        ddp_failed = carry.ddp_phase & ~new.accepted & ~stationary
        mu = _next_mu(xp, options, carry.mu, new.accepted, stationary | ddp_failed)
        accepted_batch = ls.i - 1
        small_steps = _small_steps(xp, options, carry, new, ls)
        return _Carry(
            xs=new.xs,
            us=new.us,
            J=new.J,
            running=new.running,
            phi=new.phi,
            D=_derivatives_after(backend, xp, carry, new, T, refresh),
            mu=mu,
            it=carry.it + 1,
            status=_status(xp, options, carry, new, stationary, mu, small_steps),
            trace=_record(
                carry.trace, carry.it, J=new.J, mu=carry.mu,
                alpha=xp.where(new.accepted, ls.alpha, 0.0), expected=xp.where(new.accepted, ls.expected, 0.0),
                accepted=new.accepted, ddp=carry.ddp_phase & ~stationary, curvature=new.accepted & refresh,
                trials=ls.i - carry.start_batch, extrapolated=extrapolated,
            ),
            ddp_phase=ddp_phase,
            start_batch=xp.where(new.accepted, xp.maximum(accepted_batch - RESUME_BATCHES_ABOVE, 0), 0),
            K=bw.K,
            k=bw.k,
            clamped=bw.clamped,
            gains_at_plan=stationary,  # then xs, us, mu and the phase are those of bw
            prev_rel_decrease=xp.where(new.accepted, new.rel, carry.prev_rel_decrease),
            small_steps=small_steps,
            history=history,
        )

    running = lambda carry: carry.status == Status.RUNNING.value  # noqa: E731
    carry = _while(traceable, running, step, _initial(backend, options, x0, us0, T, beta, D0, start))
    # Gains about the returned plan: a backward pass there with the final regularization (0
    # after a converged run unless a failure raised it) and DDP terms if it ended in that phase.
    def final_pass():
        bw = backward_pass(carry.D, carry.mu, beta, T, carry.ddp_phase, blocked=backend.blocked, box=_box(backend, carry.us))
        return bw.K, bw.k, bw.clamped

    K, k, clamped = _cond(traceable, carry.gains_at_plan, lambda: (carry.K, carry.k, carry.clamped), final_pass)
    return carry, K, k, clamped
