"""Padded horizons: a program compiled for capacity Tp >= T, stages k >= T no-ops.

Stages go in blocks of ``BLOCK``; a block wholly past T is skipped (:func:`active_stages` for
the per-stage derivatives, :func:`scan_active` for the sequential sweeps), so a short T in a
long program is not charged for the padding.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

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
    program for one horizon (T = Tp) does one plain vmap: it compiles and runs faster than
    the blocks.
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
    short horizon in a long program does not pay for the padding).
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
