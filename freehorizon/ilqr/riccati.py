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

With control limits u_min <= u <= u_max (``box`` = (u_min - us, u_max - us) [Tp, m] each, the
plan's room to each bound: data, so problems that differ only in their limits share one
compilation), control-limited DDP (Tassa, Mansard and Todorov, ICRA 2014) replaces k and K:

    k = argmin 0.5 k'(Quu + mu I) k + Qu'k  s.t.  u_min - us <= k <= u_max - us     (:func:`box_qp`)
    K = -(Quu + mu I)_ff^-1 Qux_f  on the rows of the free controls, 0 on the clamped ones

(clamped: at a bound with the gradient pushing out), and V is updated by the same formulas with
these K, k. Without limits the code above runs as it is (a static choice: ``box`` None).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from freehorizon.ilqr.backend import Derivatives
from freehorizon.ilqr.boxqp import box_qp, free_solve, spd_solve
from freehorizon.ilqr.padding import scan_active


class BackwardPass(NamedTuple):
    K: Any  # [Tp, m, n]
    k: Any  # [Tp, m]
    d1: Any  # sum_{k<T} beta^k k'Qu   (<= 0 for a descent direction)
    d2: Any  # sum_{k<T} beta^k k'Quu k
    ok: Any  # every Quu + mu I (with limits: every free block of it) was positive definite
    clamped: Any = None  # [Tp, m] bool with control limits: at a bound, the gradient pushing out; else None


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
def backward_pass(D: Derivatives, mu, beta, T, second=False, *, blocked: bool = False, box=None) -> BackwardPass:
    """The Riccati-like sweep of the module docstring over stages Tp-1 .. 0; k >= T pass V through.

    With ``second`` true and second derivatives in ``D``, the DDP terms Vx . fxx etc. are added.
    With ``blocked``, blocks of stages wholly past T are skipped (:func:`scan_active`). With
    ``box`` = (lo, hi), lo = u_min - us and hi = u_max - us [Tp, m] (+-inf where open), the
    control-limited k, K of the module docstring, and ``clamped`` says which controls they clamp.
    """
    Tp, n, m = D.fu.shape
    eye = jnp.eye(m)
    F, cz, czz = _stack_z(D)
    steps = jnp.arange(Tp)
    active = steps < T
    weight = jnp.where(active, beta ** steps, 0.0)  # discount of each stage's predicted decrease
    bounded = box is not None
    xs = (weight, F, cz, czz) + (tuple(box) if bounded else ())
    width = (n + 1) * m + (m if bounded else 0) + 3  # an output row (below)

    def stage(carry, inp):
        Vx, Vxx = carry
        i, wt, F, cz, czz = inp[:5]
        act = i < T
        Qz = cz + beta * _mv(F.T, Vx)
        Qzz = czz + beta * _mm(F.T, _mm(Vxx, F))
        if len(inp) > len(xs) + 1:  # DDP: the dynamics' curvature weighted by the costate
            Qzz = Qzz + beta * jnp.sum(Vx[:, None, None] * inp[-1], axis=0)
        Qx, Qu = Qz[:n], Qz[n:]
        Qxx, Quu, Qux = Qzz[:n, :n], Qzz[n:, n:], Qzz[n:, :n]
        H = 0.5 * (Quu + Quu.T) + mu * eye
        if bounded:  # k from the box QP, K on its free subspace (zero rows where clamped)
            qp = box_qp(H, Qu, inp[5], inp[6])
            K, k, ok = -free_solve(qp, Qux), qp.d, qp.ok
            X = -jnp.concatenate([K, k[:, None]], axis=1)
            extra = [jnp.where(act, ~qp.free, False).astype(Qu.dtype)]
        else:
            X, ok = spd_solve(H, jnp.concatenate([Qux, Qu[:, None]], axis=1))
            K, k = -X[:, :-1], -X[:, -1]
            extra = []
        Quu_k = _mv(Quu, k)
        Vx_new = Qx + _mv(K.T, Quu_k + Qu) + _mv(Qux.T, k)
        Vxx_new = Qxx + _mm(K.T, _mm(Quu, K) + Qux) + _mm(Qux.T, K)
        Vxx_new = 0.5 * (Vxx_new + Vxx_new.T)
        # One output row per stage, [K (m n), k (m), (clamped (m),) k'Qu, k'Quu k, ok]: one write, not five.
        out = jnp.concatenate([
            jnp.where(act, X, 0.0).T.ravel(),
            *extra,
            # where, not wt * (...): at a padded stage with zero cost curvature Quu + mu I is
            # singular at mu = 0 and k there is not finite (0 * nan is nan)
            jnp.stack([jnp.where(act, wt * jnp.sum(k * Qu), 0.0), jnp.where(act, wt * jnp.sum(k * Quu_k), 0.0),
                       (ok | ~act).astype(Qu.dtype)]),
        ])
        return (jnp.where(act, Vx_new, Vx), jnp.where(act, Vxx_new, Vxx)), out

    def skipped(carry, inp):  # a block of stages past T: V passes through, rows of a padded stage
        rows = jnp.zeros((inp[0].shape[0], width))
        return rows.at[:, -1].set(1.0)

    def sweep(xs):
        rows = scan_active(stage, (D.px, D.pxx), (steps,) + xs, T, skipped=skipped, reverse=True, blocked=blocked)[1]
        X = -jnp.swapaxes(rows[:, : (n + 1) * m].reshape(Tp, n + 1, m), 1, 2)  # [K | k]
        clamped = rows[:, (n + 1) * m : (n + 2) * m] > 0.5 if bounded else None
        return X[:, :, :n], X[:, :, n], rows[:, -3], rows[:, -2], rows[:, -1] > 0.5, clamped

    if D.fxx is None:
        K, k, d1, d2, ok, clamped = sweep(xs)
    else:  # the DDP sweep only in the DDP phase: the Gauss-Newton one has fewer ops per stage
        K, k, d1, d2, ok, clamped = jax.lax.cond(second, lambda: sweep(xs + (_stack_fzz(D),)), lambda: sweep(xs))
    d1, d2, ok = jnp.sum(d1), jnp.sum(d2), jnp.all(ok)
    return BackwardPass(
        jnp.where(ok, K, 0.0), jnp.where(ok, k, 0.0), jnp.where(ok, d1, 0.0), jnp.where(ok, d2, 0.0), ok,
        None if clamped is None else clamped & ok,
    )
