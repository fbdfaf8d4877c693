"""Forked worker processes of a MujocoBackend and the shared buffer they read and write.

Worker 0 is the calling process; workers 1..W-1 are processes forked from it, each holding its
own MjData (the backend's ``_datas[j]``). They are processes, not threads, because calls into
mujoco's Python bindings from two threads do not overlap: threads share one core, processes
use one each.

    inputs   xs [Tp+1, nx], us [Tp, m], K [Tp, m, n], k [Tp, m]         written by the caller
    outputs  the derivative blocks fx, fu, cx, cu, cxx, cuu (_BLOCK_OUTPUTS) [Tp, ...]
             the line-search trials ls_xs [B, Tp+1, nx], ls_us [B, Tp, m]   written by the workers

all live in one anonymous shared mapping made before the fork (:func:`buffer_spec`); commands
and the trials' costs go through pipes. A child computes exactly what the caller would (same
code, same MjModel, f pure), so results are bit-identical to the sequential path.
"""

from __future__ import annotations

import mmap
import multiprocessing
import os
import warnings
import weakref

import numpy as np

from freehorizon import ilqr

_BLOCK_OUTPUTS = ("fx", "fu", "cx", "cu", "cxx", "cuu")  # what a derivative block writes, in order


def buffer_spec(Tp: int, n: int, m: int, nx: int, B: int) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every array in the shared mapping (module docstring), in layout order."""
    return dict(xs=(Tp + 1, nx), us=(Tp, m), K=(Tp, m, n), k=(Tp, m), fx=(Tp, n, n), fu=(Tp, n, m),
                cx=(Tp, n), cu=(Tp, m), cxx=(Tp, n, n), cuu=(Tp, m, m), ls_xs=(B, Tp + 1, nx), ls_us=(B, Tp, m))


def _views(buffer, spec) -> dict[str, np.ndarray]:
    """Float64 views [name -> array] laid out one after another in ``buffer``."""
    out, offset = {}, 0
    for name, shape in spec.items():
        a = np.ndarray(shape, dtype=np.float64, buffer=buffer, offset=offset)
        out[name] = a
        offset += a.nbytes
    return out


def _spec_bytes(spec) -> int:
    return sum(8 * int(np.prod(shape)) for shape in spec.values())


def _worker_main(backend, j, conn, parent_end, parent_pid, buf):  # pragma: no cover - the forked child
    """Serve derivative blocks and line-search trials of worker j until told to stop, or until the
    parent process is gone (checked every second: a killed parent sends nothing)."""
    parent_end.close()  # the fork copied the caller's end of the pipe; keep only ours
    out = tuple(buf[name] for name in _BLOCK_OUTPUTS)
    while True:
        try:
            while not conn.poll(1.0):
                if os.getppid() != parent_pid:
                    return
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        try:
            if msg[0] == "D":
                _, lo, hi = msg
                backend._derivative_block(j, lo, hi, buf["xs"], buf["us"], out)
                conn.send(("ok",))
            else:
                _, x0, T, beta, jobs = msg
                costs = []
                for slot, alpha in jobs:
                    r = backend._rollout(backend._datas[j], x0, buf["us"], T, beta, buf["xs"], buf["K"], buf["k"], alpha)
                    buf["ls_xs"][slot] = r.xs
                    buf["ls_us"][slot] = r.us
                    costs.append((r.running, r.phi))
                conn.send(("ok", costs))
        except BaseException as exc:  # report, keep serving
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


class ForkedWorkers:
    """Workers 1..count-1 of a MujocoBackend as forked processes; worker 0 is the calling process."""

    def __init__(self, backend, count: int):
        spec = buffer_spec(backend.capacity, backend.n, backend.m, backend.system.state_dim, max(backend.batch, 1))
        self._map = mmap.mmap(-1, max(_spec_bytes(spec), 8))
        self.buf = _views(self._map, spec)
        self.count = count
        ctx = multiprocessing.get_context("fork")
        self.conns, self.procs = [], []
        with warnings.catch_warnings():  # JAX warns on any fork; the children never call JAX
            warnings.simplefilter("ignore", RuntimeWarning)
            for j in range(1, count):
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker_main, args=(backend, j, child, parent, os.getpid(), self.buf), daemon=True)
                p.start()
                child.close()
                self.conns.append(parent)
                self.procs.append(p)
        self._finalizer = weakref.finalize(self, ForkedWorkers._stop, self.conns, self.procs)

    @staticmethod
    def _stop(conns, procs):
        for c in conns:
            try:
                c.send(None)
                c.close()
            except (OSError, ValueError):
                pass
        for p in procs:
            p.join(timeout=1.0)
            if p.is_alive():
                p.terminate()

    def close(self):
        self._finalizer()

    def _reply(self, conn):
        try:
            msg = conn.recv()
        except EOFError as exc:
            raise RuntimeError("a MuJoCo worker process died; rerun with parallel='thread' to see why") from exc
        if msg[0] != "ok":
            raise RuntimeError(f"MuJoCo worker process failed: {msg[1]}")
        return msg

    def _inputs(self, xs, us, K=None, k=None):
        b = self.buf
        b["xs"][: xs.shape[0]] = xs
        b["us"][: us.shape[0]] = us
        if K is not None:
            b["K"][: K.shape[0]] = K
            b["k"][: k.shape[0]] = k

    def derivatives(self, xs, us, blocks, out, own):
        """Blocks 1.. in the children, block 0 by ``own(lo, hi)`` here meanwhile; results into ``out``."""
        self._inputs(xs, us)
        for j, conn in enumerate(self.conns, start=1):
            conn.send(("D", int(blocks[j]), int(blocks[j + 1])))
        own(int(blocks[0]), int(blocks[1]))
        for j, conn in enumerate(self.conns, start=1):
            self._reply(conn)
            lo, hi = int(blocks[j]), int(blocks[j + 1])
            for a, name in zip(out, _BLOCK_OUTPUTS):
                a[lo:hi] = self.buf[name][lo:hi]

    def line_search(self, x0, xs, us, K, k, alphas, T, beta, own):
        """Trial s on worker s mod W; the caller's trials by ``own(alpha)``; a list of Rollouts."""
        self._inputs(xs, us, K, k)
        W = self.count
        jobs = [[(s, a) for s, a in enumerate(alphas) if s % W == j] for j in range(W)]
        for j, conn in enumerate(self.conns, start=1):
            conn.send(("L", x0, T, beta, jobs[j]))
        outs = [None] * len(alphas)
        for s, a in jobs[0]:
            outs[s] = own(a)
        for j, conn in enumerate(self.conns, start=1):
            costs = self._reply(conn)[1]
            for (s, _), (running, phi) in zip(jobs[j], costs):
                outs[s] = ilqr.Rollout(self.buf["ls_xs"][s].copy(), self.buf["ls_us"][s].copy(), running, phi)
        return outs
