"""The backward pass: the Riccati-like sweep of iLQR / DDP over a padded horizon.

With the names of :func:`backward_pass` (current-value form V_T = phi, V_k = c + beta V_{k+1}):

    Qx  = cx  + beta fx' Vx            Qu  = cu  + beta fu' Vx
    Qxx = cxx + beta fx' Vxx fx        Quu = cuu + beta fu' Vxx fu
    Qux = cux + beta fu' Vxx fx        (+ beta Vx . fxx, fuu, fux in the DDP phase)
    K = -(Quu + mu I)^-1 Qux           k = -(Quu + mu I)^-1 Qu
    Vx  = Qx  + K' Quu k + K' Qu + Qux' k
    Vxx = Qxx + K' Quu K + K' Qux + Qux' K

and the model's predicted decrease of a step alpha: -(alpha d1 + alpha^2 d2 / 2), with
d1 = sum_{k<T} beta^k k'Qu, d2 = sum_{k<T} beta^k k'Quu k.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from freehorizon.ilqr.backend import Derivatives
from freehorizon.ilqr.options import UNROLLED_CHOLESKY_MAX_M
from freehorizon.ilqr.padding import scan_active


class BackwardPass(NamedTuple):
    K: Any  # [Tp, m, n]
    k: Any  # [Tp, m]
    d1: Any  # sum_{k<T} beta^k k'Qu   (<= 0 for a descent direction)
    d2: Any  # sum_{k<T} beta^k k'Quu k
    ok: Any  # every Quu + mu I was positive definite


def _spd_solve(A, B):
    """X = A^-1 B for symmetric A [m, m], and whether A is positive definite.

    For m <= ``UNROLLED_CHOLESKY_MAX_M`` (every system here) an unrolled Cholesky in scalar
    operations: on a CPU, XLA's per-op cost dominates at this size, and LAPACK's cholesky + two
    triangular solves per stage would be most of the backward pass. Larger m uses LAPACK.
    """
    m = A.shape[0]
    if m > UNROLLED_CHOLESKY_MAX_M:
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


def _stack_z(D: Derivatives):
    """F = [fx fu] [Tp, n, n+m], cz = [cx; cu] [Tp, n+m], czz = [[cxx cux'] [cux cuu]] [Tp, n+m, n+m].

    Stacking z = (x, u) outside the sweep (vectorized over stages) lets each stage do one
    product for Qz and two for Qzz instead of two and six: on a CPU the sweep's cost is its
    number of operations per stage, not their size.
    """
    F = jnp.concatenate([D.fx, D.fu], axis=2)
    cz = jnp.concatenate([D.cx, D.cu], axis=1)
    cux_T = jnp.swapaxes(D.cux, 1, 2)
    czz = jnp.concatenate(
        [jnp.concatenate([D.cxx, cux_T], axis=2), jnp.concatenate([D.cux, D.cuu], axis=2)], axis=1
    )
    return F, cz, czz


def _stack_fzz(D: Derivatives):
    """The dynamics' second derivatives in z = (x, u), [Tp, n, n+m, n+m], stacked like czz."""
    fux_T = jnp.swapaxes(D.fux, 2, 3)
    return jnp.concatenate(
        [jnp.concatenate([D.fxx, fux_T], axis=3), jnp.concatenate([D.fux, D.fuu], axis=3)], axis=2
    )


@functools.partial(jax.jit, static_argnames=("blocked",))
def backward_pass(D: Derivatives, mu, beta, T, second=False, *, blocked: bool = False) -> BackwardPass:
    """The Riccati-like sweep of the module docstring over stages Tp-1 .. 0; k >= T pass V through.

    With ``second`` true and second derivatives in ``D``, the DDP terms Vx . fxx etc. are added.
    With ``blocked``, blocks of stages wholly past T are skipped (:func:`scan_active`).
    """
    Tp, n, m = D.fu.shape
    eye = jnp.eye(m)
    F, cz, czz = _stack_z(D)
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
        K, k, d1, d2, ok = jax.lax.cond(second, lambda: sweep(xs + (_stack_fzz(D),)), lambda: sweep(xs))
    d1, d2, ok = jnp.sum(d1), jnp.sum(d2), jnp.all(ok)
    return BackwardPass(jnp.where(ok, K, 0.0), jnp.where(ok, k, 0.0), jnp.where(ok, d1, 0.0), jnp.where(ok, d2, 0.0), ok)
