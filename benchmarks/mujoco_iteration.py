"""One iLQR iteration on the fish at T = 600 against its floor.

    floor = the time of the iteration's derivative evaluations (mjd_transitionFD on every stage,
            threads) + its rollouts (the line-search trials), measured inside the same run
    ratio = (wall time of the iterations) / floor           goal: <= 1.3 using both cores

The iteration is freehorizon.ilqr.solve_backend over a MujocoBackend; the overhead above the floor
is the jitted backward pass, the Python-driven step logic and array conversions. Timings are
wall-clock (time.perf_counter) over ``--iters`` iterations after a warm-up solve that compiles the
backward pass for this capacity (the same solve, run twice: the second is timed).

Also printed, as the evidence of core use: CPU seconds per wall second of the whole run, summed
over the calling process (all its threads) and the backend's forked worker processes (read from
/proc/<pid>/stat; 2.0 = both cores busy all the time), the CPU seconds of the workers alone, and
the time of one backward pass alone (the largest part of what lies above the floor). With
``--parallel thread`` the workers are threads; calls into mujoco's Python bindings from two
threads do not overlap, so that mode keeps one core busy.

    python benchmarks/mujoco_iteration.py [--T 600] [--iters 5] [--threads 2] [--parallel process|thread] [--json] [--no-append]
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks._common import markdown_table, parser, report  # noqa: E402

from freehorizon import Options, ilqr  # noqa: E402
from freehorizon.systems.fish import fish  # noqa: E402


class Timed:
    """A Backend wrapping another; accumulates wall time spent in rollout, line_search and derivatives."""

    def __init__(self, backend):
        self.b = backend
        self.capacity, self.batch, self.traceable = backend.capacity, backend.batch, backend.traceable
        self.blocked, self.second_order = backend.blocked, backend.second_order
        self.t = {"rollout": 0.0, "line_search": 0.0, "derivatives": 0.0}
        self.cpu = dict(self.t)
        self.calls = {k: 0 for k in self.t}

    def _timed(self, name, *args, **kwargs):
        t0, c0 = time.perf_counter(), time.process_time() + worker_cpu_seconds(self.b)
        out = getattr(self.b, name)(*args, **kwargs)
        self.t[name] += time.perf_counter() - t0
        self.cpu[name] += time.process_time() + worker_cpu_seconds(self.b) - c0
        self.calls[name] += 1
        return out

    def rollout(self, *a):
        return self._timed("rollout", *a)

    def line_search(self, *a):
        return self._timed("line_search", *a)

    def derivatives(self, *a, **kw):
        return self._timed("derivatives", *a, **kw)


def worker_cpu_seconds(backend) -> float:
    """CPU seconds (user + system) used so far by the backend's forked workers (0 without)."""
    workers = getattr(backend, "_workers", None)
    if workers is None:
        return 0.0
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for p in workers.procs:
        with open(f"/proc/{p.pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime (fields 14, 15)
    return total


def main():
    ap = parser(__doc__)
    ap.add_argument("--T", type=int, default=600)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--parallel", choices=("process", "thread"), default=None)
    args = ap.parse_args()
    s = fish(1, threads=args.threads)
    if args.parallel is not None:
        s = s.replace(parallel=args.parallel)
    T = args.T
    backend = s.backend(T)
    us0 = s.guess(T)
    opts = Options(max_iter=args.iters, rtol=0.0, gtol=0.0, utol=0.0)
    # Warm-up with the same options: compiles the backward pass for every argument signature
    # the run meets (mu changes from a weak to a strong float after the first iteration).
    ilqr.solve_backend(backend, s.x0, T, us0, options=opts)
    timed = Timed(backend)
    c0, k0, w0 = time.process_time(), worker_cpu_seconds(backend), time.perf_counter()
    sol = ilqr.solve_backend(timed, s.x0, T, us0, options=opts)
    wall = time.perf_counter() - w0
    cpu_main = time.process_time() - c0
    cpu_workers = worker_cpu_seconds(backend) - k0
    cpu = cpu_main + cpu_workers
    floor = sum(timed.t.values())
    k = sol.iterations
    # the same floor measured on its own: one derivative evaluation and the trial rollouts
    xs, us = np.zeros((T + 1, s.state_dim)), np.zeros((T, s.control_dim))
    xs[:] = sol.xs[-1]
    xs[: T + 1] = sol.xs
    us[:T] = sol.us
    t0 = time.perf_counter()
    backend.derivatives(xs, us, T)
    t_deriv = time.perf_counter() - t0
    K, kk = np.zeros((T, s.control_dim, s.tangent_dim)), np.zeros((T, s.control_dim))
    t0 = time.perf_counter()
    backend.line_search(s.x0, xs, us, K, kk, np.ones(backend.batch), T, 1.0)
    t_trial = time.perf_counter() - t0
    trials = timed.calls["line_search"] / max(k, 1)
    D = backend.derivatives(xs, us, T)
    mu = jax.numpy.asarray(0.0, dtype=jax.numpy.float64)
    jax.block_until_ready(ilqr.backward_pass(D, mu, 1.0, T, False))
    t0 = time.perf_counter()
    for _ in range(3):
        jax.block_until_ready(ilqr.backward_pass(D, mu, 1.0, T, False))
    t_backward = (time.perf_counter() - t0) / 3
    out = dict(
        T=T, iterations=k, threads=args.threads, parallel=s.parallel, batch=backend.batch,
        iteration_s=wall / k, floor_s=floor / k, ratio=wall / floor,
        per_iteration_s={name: v / k for name, v in timed.t.items()},
        line_search_trials_per_iteration=trials,
        standalone_floor_s=t_deriv + trials * t_trial, standalone_derivatives_s=t_deriv, standalone_trial_s=t_trial,
        cpu_per_wall=cpu / wall, cpu_main_s=cpu_main, cpu_workers_s=cpu_workers, backward_pass_s=t_backward,
        cpu_iteration_s=cpu / k, cpu_floor_s=sum(timed.cpu.values()) / k, cpu_ratio=cpu / sum(timed.cpu.values()),
    )
    if args.json:
        print(json.dumps(out))
        return
    print(f"fish T={T}, {k} iterations, workers={args.threads} ({s.parallel}), line-search batch={backend.batch}")
    print(f"  one iteration        {1e3 * out['iteration_s']:8.1f} ms")
    print(f"  floor (in the run)   {1e3 * out['floor_s']:8.1f} ms   "
          + ", ".join(f"{n} {1e3 * v:.1f} ms" for n, v in out["per_iteration_s"].items()))
    print(f"  floor (standalone)   {1e3 * out['standalone_floor_s']:8.1f} ms   derivatives {1e3 * t_deriv:.1f} ms, "
          f"{trials:.1f} trials x {1e3 * t_trial:.1f} ms")
    print(f"  ratio iteration / floor = {out['ratio']:.3f}   (goal <= 1.3)")
    print(f"  CPU seconds per wall second = {out['cpu_per_wall']:.2f}  (2.0 = both cores busy; calling process "
          f"{cpu_main:.2f} s + worker processes {cpu_workers:.2f} s in {wall:.2f} s)")
    print(f"  one backward pass alone {1e3 * t_backward:8.1f} ms   (the largest part above the floor)")
    print(f"  CPU time: iteration {1e3 * out['cpu_iteration_s']:.1f} ms, floor {1e3 * out['cpu_floor_s']:.1f} ms "
          f"(all processes), ratio {out['cpu_ratio']:.3f}")
    table = markdown_table(
        ["fish T", "iterations", "one iteration ms", "floor ms (in the run)", "ratio", "CPU s per wall s",
         "backward pass alone ms", "goal <= 1.3x"],
        [[T, k, f"{1e3 * out['iteration_s']:.1f}", f"{1e3 * out['floor_s']:.1f}", f"{out['ratio']:.3f}",
          f"{out['cpu_per_wall']:.2f}", f"{1e3 * t_backward:.1f}", "met" if out["ratio"] <= 1.3 else "MISSED"]],
    )
    report(
        f"Fish T = {T}: one iLQR iteration vs its floor",
        table,
        notes=[
            f"{k} iterations after a warm-up solve; workers = {args.threads} ({s.parallel}), line-search batch "
            f"{backend.batch}; floor = derivatives (mjd_transitionFD) + line-search rollouts inside the same run "
            f"(standalone: {1e3 * out['standalone_floor_s']:.1f} ms). CPU seconds per wall second summed over the "
            "calling process and its worker processes (2.0 = both cores busy).",
        ],
        append=not args.no_append,
    )


if __name__ == "__main__":
    main()
