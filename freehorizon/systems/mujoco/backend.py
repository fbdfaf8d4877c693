"""The iLQR backend of a MujocoSystem: rollouts, line searches and linearizations.

:func:`freehorizon.ilqr.solve_backend` drives it. For a padded horizon ``capacity`` = Tp, stages
``k < T`` are computed and stages ``k >= T`` are no-ops (x frozen, zero cost, fx = I, fu = 0):

    rollout       xs[k+1] = f(xs[k], clip(us[k]))                   open loop
    line_search   u_k = clip(us[k] + alpha k[k] + K[k] (x_k (-) xs[k]))   closed loop, one trial per alpha
    derivatives   fx [Tp, n, n], fu [Tp, n, m] by mjd_transitionFD (composed over the substeps,
                  fu scaled by sigma'(u)), cx, cxx, cu, cuu by the Gauss-Newton cost model

clip is the box [u_min, u_max] of the backend's control limits (none without them): every
control the solver applies is inside it, an initial guess outside is projected, and the
iteration's backward pass solves the box QP of control-limited DDP at each stage, as for JAX
systems (:mod:`freehorizon.ilqr.riccati`).

f is a pure function of (x, u): every control step starts from a zero warm start and the time
is not part of the state, so results are independent of the worker count and kind, bit for bit.
A step that raises MuJoCo's bad-qpos / bad-qvel / bad-qacc warning (MuJoCo then silently resets
the data) or leaves a non-finite state makes the rollout's cost infinite, so the line search
rejects it.
"""

from __future__ import annotations

import concurrent.futures

import numpy as np

from freehorizon import ilqr
from freehorizon._checks import check_bounds
from freehorizon.systems.mujoco.costs import position_array
from freehorizon.systems.mujoco.model import mujoco
from freehorizon.systems.mujoco.tangent import difference_into
from freehorizon.systems.mujoco.workers import ForkedWorkers

BAD_WARNINGS = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")  # MuJoCo reset the data


# ----------------------------------------------------------------------------- one control step


def set_state(model, d, x) -> None:
    """Put state x into ``d``, with a zero warm start and time 0 (f is a pure function of (x, u))."""
    nq, nv = model.nq, model.nv
    d.qpos[:] = x[:nq]
    d.qvel[:] = x[nq : nq + nv]
    if model.na:
        d.act[:] = x[nq + nv :]
    d.qacc_warmstart[:] = 0.0
    d.time = 0.0
    d.warning.number[:] = 0  # type: ignore[attr-defined]


def get_state(model, d) -> np.ndarray:
    """The state (qpos, qvel, act) held in ``d``, a new array."""
    if model.na:
        return np.concatenate([d.qpos, d.qvel, d.act])
    return np.concatenate([d.qpos, d.qvel])


def warned(d) -> bool:
    """Whether MuJoCo raised a bad-qpos / bad-qvel / bad-qacc warning since :func:`set_state`."""
    number = d.warning.number
    return any(number[int(getattr(mujoco.mjtWarning, w))] for w in BAD_WARNINGS)


def advance(model, d, substeps: int) -> bool:
    """``substeps`` mj_steps; False when MuJoCo warned (it then resets) or the state is not finite."""
    for _ in range(substeps):
        mujoco.mj_step(model, d)
    if warned(d):
        return False
    return bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())


def linearize(model, d, x, ctrl, substeps, eps, centered, A, B) -> None:
    """A [n, n], B [n, m] of one control step at (x, ctrl), written in place; composed over substeps."""
    set_state(model, d, x)
    d.ctrl[:] = ctrl
    if substeps == 1:
        mujoco.mjd_transitionFD(model, d, eps, centered, A, B, None, None)
        return
    n = A.shape[0]
    Ai, Bi = np.empty_like(A), np.empty_like(B)
    A[:] = np.eye(n)
    B[:] = 0.0
    for _ in range(substeps):
        mujoco.mjd_transitionFD(model, d, eps, centered, Ai, Bi, None, None)
        A[:] = Ai @ A
        B[:] = Ai @ B + Bi
        mujoco.mj_step(model, d)


# ----------------------------------------------------------------------------- the backend


class MujocoBackend:
    """Rollouts, line searches and linearizations of a MujocoSystem for ilqr.solve_backend.

    Derivatives are split into ``threads`` contiguous blocks of stages, one MjData per worker;
    line searches try ``batch`` step sizes at once, one per worker. Both run in the calling
    process below ``parallel_min_T`` stages, where handing work to a worker costs more than it
    saves. Workers 1.. are forked processes (:class:`ForkedWorkers`) or threads
    (``system.parallel``).

    ``u_min``, ``u_max`` ([m] or scalars, +-inf open) are the control limits; None takes the
    system's ``u_min`` / ``u_max`` (none when it has no such attributes). Limits that are all
    open leave the backend unbounded (``self.u_min`` None: the unbounded iteration, unchanged).
    """

    traceable = False  # MuJoCo is C code: the solver's step runs in Python
    blocked = False  # the backward pass runs over all Tp stages (padded ones are no-ops)
    second_order = False  # MuJoCo gives no second derivatives of f: no DDP terms
    parallel_min_T = 64

    def __init__(self, system, capacity: int, *, u_min=None, u_max=None):
        self.system = system
        self.model = system.model
        self.capacity = int(capacity)
        self.threads = system.threads
        self.batch = system.line_search_batch
        n_data = max(self.threads, self.batch)
        self._datas = [mujoco.MjData(self.model) for _ in range(n_data)]
        self._forked = system.parallel == "process" and self.threads > 1
        self._pool = concurrent.futures.ThreadPoolExecutor(n_data) if n_data > 1 and not self._forked else None
        self._workers = None  # the forked workers, started at the first parallel call
        self.n, self.m = system.tangent_dim, system.control_dim
        lo, hi = check_bounds(
            getattr(system, "u_min", None) if u_min is None else u_min,
            getattr(system, "u_max", None) if u_max is None else u_max,
            self.m,
        )
        bounded = bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))
        self.u_min, self.u_max = (lo, hi) if bounded else (None, None)  # read by the iteration
        self.stats = {"rollouts": 0, "derivative_stages": 0}

    def _parallel(self, T) -> bool:
        return (self._forked or self._pool is not None) and T >= self.parallel_min_T

    def _get_workers(self) -> ForkedWorkers:
        if self._workers is None:
            self._workers = ForkedWorkers(self, self.threads)
        return self._workers

    def close(self) -> None:
        """Stop the forked workers (also done when the backend is collected or at exit)."""
        if self._workers is not None:
            self._workers.close()
            self._workers = None

    # -- rollouts
    def _rollout(self, d, x0, us_ref, T, beta, xs_ref=None, K=None, kff=None, alpha=0.0) -> ilqr.Rollout:
        """Open loop (xs_ref None) or closed loop u = us_ref + alpha kff + K (x (-) xs_ref), each
        clamped to [u_min, u_max] with limits (the returned us are the clamped controls).

        The hot loop only steps and records (no allocation per stage beyond MuJoCo's own);
        costs are evaluated vectorized afterwards from the recorded point positions (the
        kinematics of x_i are in ``d`` right after the first mj_step of stage i).
        """
        model, system = self.model, self.system
        nq, nv, na = model.nq, model.nv, model.na
        cost, squash = system.compiled_running_cost, system.sigma
        xs = np.empty((self.capacity + 1, x0.shape[0]))
        us = np.array(us_ref, dtype=np.float64, copy=True)
        xs[0] = x0
        set_state(model, d, x0)
        sources = [(position_array(d, point.kind), point.id) for point in cost.points]
        P = [np.empty((T + 1, 3)) for _ in cost.points]
        dx = np.empty(self.n)
        Kdx = np.empty(self.m)
        qpos, qvel, act, ctrl, warm = d.qpos, d.qvel, d.act, d.ctrl, d.qacc_warmstart
        closed = xs_ref is not None
        lo, hi = self.u_min, self.u_max
        bounded = lo is not None
        if closed:
            kff_alpha = us_ref[:T] + alpha * kff[:T]
        else:
            if bounded:
                np.clip(us[:T], lo, hi, out=us[:T])
            ctrls = squash.apply(us[:T])
        for i in range(T):
            if closed:  # xs[i] holds x_i, the state now in d
                difference_into(dx, model, xs_ref[i], xs[i])
                np.add(kff_alpha[i], np.matmul(K[i], dx, out=Kdx), out=us[i])
                if bounded:
                    np.clip(us[i], lo, hi, out=us[i])
                squash.apply_into(ctrl, us[i])
            else:
                ctrl[:] = ctrls[i]
            warm[:] = 0.0
            mujoco.mj_step(model, d)  # the kinematics in d are now those of x_i
            for p, (positions, j) in zip(P, sources):
                p[i] = positions[j]
            for _ in range(system.substeps - 1):
                mujoco.mj_step(model, d)
            row = xs[i + 1]
            row[:nq] = qpos
            row[nq : nq + nv] = qvel
            if na:
                row[nq + nv :] = act
        if warned(d) or not np.isfinite(xs[: T + 1]).all():
            xs[:] = np.nan
            return ilqr.Rollout(xs, us, np.inf, np.inf)
        xs[T + 1 :] = xs[T]
        mujoco.mj_kinematics(model, d)  # d holds x_T
        for p, (positions, j) in zip(P, sources):
            p[T] = positions[j]
        weights = beta ** np.arange(T)
        stage = cost.values(model, xs[:T], us[:T], [p[:T] for p in P])
        phi = system.compiled_terminal_cost.value(model, d, xs[T], None)
        return ilqr.Rollout(xs, us, float(weights @ stage), phi)

    def rollout(self, x0, us, T, beta) -> ilqr.Rollout:
        self.stats["rollouts"] += 1
        return self._rollout(self._datas[0], np.asarray(x0, float), np.asarray(us, float), int(T), float(beta))

    def line_search(self, x0, xs, us, K, k, alphas, T, beta) -> ilqr.Rollout:
        """One closed-loop trial per alpha, stacked: xs [B, Tp+1, nx], us [B, Tp, m], costs [B]."""
        x0, xs, us, K, k = (np.asarray(a, dtype=np.float64) for a in (x0, xs, us, K, k))
        alphas = [float(a) for a in np.asarray(alphas)]
        T, beta = int(T), float(beta)
        self.stats["rollouts"] += len(alphas)

        def one(j):
            return self._rollout(self._datas[j], x0, us, T, beta, xs, K, k, alphas[j])

        if len(alphas) == 1 or not self._parallel(T):
            outs = [one(j) for j in range(len(alphas))]
        elif self._forked:
            outs = self._get_workers().line_search(
                x0, xs, us, K, k, alphas, T, beta, lambda a: self._rollout(self._datas[0], x0, us, T, beta, xs, K, k, a))
        else:
            outs = list(self._pool.map(one, range(len(alphas))))
        return ilqr.Rollout(
            np.stack([o.xs for o in outs]),
            np.stack([o.us for o in outs]),
            np.array([o.running for o in outs]),
            np.array([o.phi for o in outs]),
        )

    # -- derivatives
    def _derivative_block(self, j, lo, hi, xs, us, out) -> None:
        """Stages lo..hi-1 on worker j's MjData, written into ``out`` = (fx, fu, cx, cu, cxx, cuu)."""
        model, system = self.model, self.system
        d = self._datas[j]
        fx, fu, cx, cu, cxx, cuu = out
        cost = system.compiled_running_cost
        ctrls, slopes = system.sigma.apply(us[lo:hi]), system.sigma.slope(us[lo:hi])
        for i in range(lo, hi):
            x, u = xs[i], us[i]
            linearize(model, d, x, ctrls[i - lo], system.substeps, system.fd_eps, system.centered, fx[i], fu[i])
            fu[i] *= slopes[i - lo]
            set_state(model, d, x)
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            cx[i], cxx[i], cu[i], cuu[i] = cost.quadratic(model, d, x, u)

    def derivatives(self, xs, us, T, second=False, *, start=0, previous=None) -> ilqr.Derivatives:
        """The Gauss-Newton model along (xs [Tp+1, nx], us [Tp, m]) on stages k < T.

        ``second`` (DDP terms) is ignored: MuJoCo gives no second derivatives of f. With
        ``previous`` (a continuation: derivatives along a plan whose stages k < ``start`` are
        these xs, us, which :meth:`MujocoSystem.solve` checks bit for bit) stages k < start are
        copied from it (any capacity >= start) and only stages start..T-1 are computed: the same
        numbers, f being pure.
        """
        xs, us = np.asarray(xs, dtype=np.float64), np.asarray(us, dtype=np.float64)
        T = int(T)
        start = 0 if previous is None else min(int(start), T)
        Tp, n, m = self.capacity, self.n, self.m
        self.stats["derivative_stages"] += T - start
        fx = np.zeros((Tp, n, n))
        fx[T:] = np.eye(n)
        fu = np.zeros((Tp, n, m))
        cx, cu = np.zeros((Tp, n)), np.zeros((Tp, m))
        cxx, cuu, cux = np.zeros((Tp, n, n)), np.zeros((Tp, m, m)), np.zeros((Tp, m, n))
        out = (fx, fu, cx, cu, cxx, cuu)
        if start:
            for a, b in zip(out + (cux,), previous[:7]):  # fx .. cux: the stage fields
                a[:start] = np.asarray(b)[:start]
        blocks = np.linspace(start, T, self.threads + 1).astype(int)
        if self.threads == 1 or not self._parallel(T - start):
            self._derivative_block(0, start, T, xs, us, out)
        elif self._forked:
            self._get_workers().derivatives(xs, us, blocks, out, lambda lo, hi: self._derivative_block(0, lo, hi, xs, us, out))
        else:
            futures = [
                self._pool.submit(self._derivative_block, j, blocks[j], blocks[j + 1], xs, us, out)
                for j in range(self.threads)
            ]
            for fut in futures:
                fut.result()
        d = self._datas[0]
        set_state(self.model, d, xs[T])
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        px, pxx, _, _ = self.system.compiled_terminal_cost.quadratic(self.model, d, xs[T], np.zeros(m))
        return ilqr.Derivatives(fx, fu, cx, cu, cxx, cuu, cux, px, pxx)
