"""The box QP of one backward-pass stage by projected Newton, and the small SPD solves it shares.

With the names of :func:`box_qp` (control-limited DDP: Tassa, Mansard and Todorov, ICRA 2014):

    minimize over d [m]   f(d) = 0.5 d'H d + g'd      subject to   lo <= d <= hi

H [m, m] symmetric positive definite (Quu + mu I), g [m] (Qu), lo = u_min - u and hi = u_max - u
[m] (+-inf where a side is open; lo <= 0 <= hi for a plan inside the box). One iteration at d:

    grad      = g + H d
    clamped_i = (d_i <= lo_i and grad_i > 0) or (d_i >= hi_i and grad_i < 0)
                (at a bound with the gradient pushing out of the box)
    H_free    = where(free_i & free_j, H, I)          the free block, the identity on clamped ones
    step      = -H_free^-1 where(free, grad, 0)       Newton on the free subspace, 0 when clamped
    d        <- clip(d + alpha step, lo, hi)          projected, alpha the largest of
                                                      BOXQP_ALPHAS with f(new) - f(d) <= BOXQP_ARMIJO grad'(new - d)

from d = clip(0, lo, hi). It has converged when a full step that no bound cut leaves the clamped
set as it was: d then minimizes f over the face of the free controls (the Newton step is exact
on a quadratic) and every clamped control's gradient pushes out of the box, which are the KKT
conditions. The loop runs a fixed ``BOXQP_ITERATIONS`` iterations, those after convergence (or
after a line search that found no decrease) masked, so inside JAX one program serves every
stage and every horizon and :func:`box_qp` stays ``vmap``-able.

Without any active bound the first iteration is the unconstrained Newton step d = -H^-1 g (the
arithmetic of the unbounded sweep) and is found converged. Outside ``vmap`` the iterations after
convergence are skipped (``lax.cond``), so a stage costs its few Newton steps, not
``BOXQP_ITERATIONS``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from freehorizon.ilqr.options import UNROLLED_CHOLESKY_MAX_M

# Iterations of projected Newton. Each one that does not end the loop changes the clamped set
# or is cut by a bound; from d = 0 on random box QPs with about half the bounds active the most
# any needed was 3 steps for m = 2, 8 for m <= 8 and 13 for m = 14 and 20 (tests/test_box.py
# runs m <= 4), so 20 leaves room for degenerate sets (a round-off gradient at a bound that
# flips sign). Iterations after convergence are skipped outside vmap, so the cap costs nothing
# in the solver's sweep; under vmap every one runs, masked.
BOXQP_ITERATIONS = 20
# Step sizes of the projected line search, largest first: 1, 1/2, ..., 1/2^15 tried at once (m
# is small: 16 trial points of m numbers each). The full step is the exact minimizer of the
# face; only a step bent by the projection can need a shorter one.
BOXQP_ALPHAS = tuple(0.5**i for i in range(16))
# Sufficient decrease as a fraction of the linear decrease grad'(new - d) (Tassa et al. use
# 0.1): a Newton step no bound cuts lowers f by 0.5 of it, so it always passes.
BOXQP_ARMIJO = 0.1


class BoxQP(NamedTuple):
    """The solution of :func:`box_qp` and what the gains need of it."""

    d: Any  # [m] the minimizer, lo <= d <= hi
    free: Any  # [m] bool: not clamped at d (clamped: at a bound, gradient pushing out)
    L: Any  # [m, m] lower Cholesky factor of H_free = where(free_i & free_j, H, I) at d
    ok: Any  # every H_free factored was positive definite
    converged: Any  # the KKT test of the module docstring held (else BOXQP_ITERATIONS ran out)
    iterations: Any  # projected-Newton steps taken


def cholesky(A):
    """The lower Cholesky factor L of a symmetric [m, m] A (as a nested list of scalars for m <=
    ``UNROLLED_CHOLESKY_MAX_M``, else an array) and whether A is positive definite.

    For small m the factorization is unrolled into scalar operations: on a CPU, XLA's per-op
    cost dominates at this size, and LAPACK's cholesky + two triangular solves per stage would
    be most of the backward pass. A non-positive pivot is replaced by 1 (``ok`` is then False).
    """
    m = A.shape[0]
    if m > UNROLLED_CHOLESKY_MAX_M:
        L = jnp.linalg.cholesky(A)
        return L, jnp.all(jnp.isfinite(L))
    L = [[None] * m for _ in range(m)]
    ok = jnp.asarray(True)
    for j in range(m):
        d2 = A[j, j] - sum(L[j][q] ** 2 for q in range(j))
        ok = ok & (d2 > 0)
        d = jnp.sqrt(jnp.where(d2 > 0, d2, 1.0))
        L[j][j] = d
        for i in range(j + 1, m):
            L[i][j] = (A[i, j] - sum(L[i][q] * L[j][q] for q in range(j))) / d
    return L, ok


def cho_solve(L, B):
    """X = (L L')^-1 B for a factor of :func:`cholesky` (or its :func:`factor_array`) and B [m] or [m, c]."""
    m = len(L)
    if m > UNROLLED_CHOLESKY_MAX_M:
        return jax.scipy.linalg.cho_solve((jnp.asarray(L), True), B)
    Y = []
    for i in range(m):
        Y.append((B[i] - sum(L[i][q] * Y[q] for q in range(i))) / L[i][i])
    X = [None] * m
    for i in reversed(range(m)):
        X[i] = (Y[i] - sum(L[q][i] * X[q] for q in range(i + 1, m))) / L[i][i]
    return jnp.stack(X)


def spd_solve(A, B):
    """X = A^-1 B for symmetric A [m, m] and B [m] or [m, c], and whether A is positive definite."""
    if A.shape[0] > UNROLLED_CHOLESKY_MAX_M:
        L = jnp.linalg.cholesky(A)
        return jax.scipy.linalg.cho_solve((L, True), B), jnp.all(jnp.isfinite(L))
    L, ok = cholesky(A)
    return cho_solve(L, B), ok


def factor_array(L):
    """A factor of :func:`cholesky` as an [m, m] array (zeros above the diagonal)."""
    if not isinstance(L, list):
        return L
    m = len(L)
    zero = jnp.zeros_like(L[0][0])
    return jnp.stack([jnp.stack([L[i][j] if j <= i else zero for j in range(m)]) for i in range(m)])


def _clamped(d, grad, lo, hi):
    """Controls at a bound whose gradient pushes out of the box."""
    return ((d <= lo) & (grad > 0)) | ((d >= hi) & (grad < 0))


def _free_block(H, free):
    """H_free = where(free_i & free_j, H, I): the free block, decoupled identity on the clamped."""
    both = free[:, None] & free[None, :]
    return jnp.where(both, H, jnp.eye(H.shape[0], dtype=H.dtype))


class _State(NamedTuple):
    """The loop state of :func:`box_qp`."""

    d: Any  # [m] the iterate, in the box
    grad: Any  # [m] g + H d
    clamped: Any  # [m] bool at d
    done: Any  # converged, or the line search found no decrease
    converged: Any
    ok: Any
    steps: Any


@jax.jit
def box_qp(H, g, lo, hi) -> BoxQP:
    """min 0.5 d'H d + g'd subject to lo <= d <= hi by projected Newton (module docstring).

    H [m, m] symmetric positive definite, g [m], lo [m] <= hi [m] (+-inf allowed). NumPy or JAX
    arrays; ``vmap``-able. ``ok`` is False when a free block of H was not positive definite
    (the backward pass then raises its regularization).
    """
    H, g, lo, hi = (jnp.asarray(a, jnp.float64) for a in (H, g, lo, hi))
    alphas = jnp.asarray(BOXQP_ALPHAS)
    gradient = lambda d: g + jnp.sum(H * d[None, :], axis=1)  # noqa: E731

    def iteration(state: _State) -> _State:
        free = ~state.clamped
        L, ok = cholesky(_free_block(H, free))
        step = -cho_solve(L, jnp.where(free, state.grad, 0.0))
        trial = state.d[None, :] + alphas[:, None] * step[None, :]  # [A, m]
        new = jnp.clip(trial, lo, hi)
        s = new - state.d[None, :]
        linear = jnp.sum(s * state.grad[None, :], axis=1)
        change = linear + 0.5 * jnp.sum(s[:, :, None] * H[None] * s[:, None, :], axis=(1, 2))  # f(new) - f(d)
        good = change <= BOXQP_ARMIJO * linear
        j = jnp.argmax(good)
        found = jnp.any(good)
        d = jnp.where(found, new[j], state.d)
        grad = gradient(d)
        clamped = _clamped(d, grad, lo, hi)
        exact = found & (j == 0) & jnp.all(new[0] == trial[0])  # a full step no bound cut
        converged = exact & jnp.all(clamped == state.clamped)
        return _State(d, grad, clamped, converged | ~found, converged, state.ok & ok, state.steps + found)

    def masked(_, state: _State) -> _State:  # under vmap the cond is a select: masked, not skipped
        return jax.lax.cond(state.done, lambda: state, lambda: iteration(state))

    m = g.shape[0]
    d0 = jnp.clip(jnp.zeros(m), lo, hi)
    grad0 = gradient(d0)
    init = _State(d0, grad0, _clamped(d0, grad0, lo, hi), jnp.asarray(False), jnp.asarray(False), jnp.asarray(True),
                  jnp.asarray(0))
    out = jax.lax.fori_loop(0, BOXQP_ITERATIONS, masked, init)
    L, ok = cholesky(_free_block(H, ~out.clamped))
    return BoxQP(out.d, ~out.clamped, factor_array(L), out.ok & ok, out.converged, out.steps)


def free_solve(qp: BoxQP, B):
    """X = H_free^-1 where(free, B, 0) for B [m, c]: rows of clamped controls are zero.

    The feedback gains of control-limited DDP are K = -free_solve(qp, Qux): on the free
    subspace the unconstrained gains of the free block, zero for clamped controls.
    """
    return cho_solve(qp.L, jnp.where(qp.free[:, None], B, 0.0))
