"""A MuJoCo model with costs as a :class:`freehorizon.problem.System`.

    f(x, u)  = ``substeps`` calls of mj_step with ctrl = sigma(u)   one control step of substeps * timestep s
    c(x, u)  = running_cost at x (before the step) and u,   phi(x) = terminal_cost at x_T

with states, tangent differences and sigma as in :mod:`freehorizon.systems.mujoco.tangent` and
the costs of :mod:`freehorizon.systems.mujoco.costs`. :meth:`MujocoSystem.solve` runs
:func:`freehorizon.ilqr.solve_backend` over a :class:`MujocoBackend` (one per capacity, cached)
from the controls its :class:`InitialGuess` gives.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
from typing import Callable

import numpy as np

from freehorizon import ilqr
from freehorizon._checks import (as_vector, check_beta, check_bounds, check_choice, check_fits, check_controls, check_horizon, check_int,
                                 check_scalar)
from freehorizon.systems.mujoco.backend import MujocoBackend, advance, get_state, linearize, set_state
from freehorizon.systems.mujoco.costs import CompiledCost, QuadraticCost
from freehorizon.systems.mujoco.model import mujoco, require_mujoco
from freehorizon.systems.mujoco.tangent import Squash, difference, integrate

PADDINGS = ("zeros", "seed")
SMALLEST_CAPACITY = 16  # the first capacity bucket of a sweep (capacities)
CAPACITY_FACTOR = 4  # each bucket this many times the last: at most 4x wasted stages


@dataclasses.dataclass(frozen=True)
class InitialGuess:
    """The controls a solve starts from, given what the caller passed (``us_init`` [T, m] or None).

    Args:
      seed: ``seed(T) -> us [T, m]``, the guess when none is passed (None: zeros). A function
        of T whose rows are the same on the common prefix of every T (a gait in absolute time).
      replace_zeros: an all-zero ``us_init`` is replaced by ``seed(T)`` too. Where u = 0 is a
        stationary point of iLQR (the fish: no gravity, drag with zero derivative at rest, so
        the gradient in u vanishes) an all-zero guess, which a search passes for its cold
        horizons, carries no information.
      pad: what the trailing exactly-zero rows of ``us_init`` (the zero padding of a warm start
        from a shorter plan) become: "zeros" keeps them (the authors' rule), "seed" takes the
        seed's rows for those stages (the gait continues in phase: at u = 0 the linearization
        sees little way to move). A row is padding only if it is exactly zero.
    """

    seed: Callable[[int], np.ndarray] | None = None
    replace_zeros: bool = False
    pad: str = "zeros"

    def __post_init__(self):
        if self.seed is not None and not callable(self.seed):
            raise TypeError(f"`seed` must be callable seed(T) -> us [T, m]; got {self.seed!r}")
        check_choice(self.pad, "pad", PADDINGS)
        if self.seed is None and (self.replace_zeros or self.pad == "seed"):
            raise ValueError("`replace_zeros` and `pad`='seed' need a `seed`; pass seed=callable T -> us [T, m]")

    def controls(self, T: int, m: int) -> np.ndarray:
        """The guess at horizon T when none is passed: ``seed(T)`` or zeros [T, m]."""
        if self.seed is None:
            return np.zeros((T, m))
        us = np.asarray(self.seed(T), dtype=np.float64)
        if us.shape != (T, m):
            raise ValueError(f"`seed({T})` must return shape ({T}, {m}); got {us.shape}")
        return us

    def resolve(self, us_init, T: int, m: int) -> np.ndarray:
        """The controls [T, m] iLQR starts from when the caller passed ``us_init`` (or None)."""
        if us_init is None:
            return self.controls(T, m)
        us = check_controls(us_init, "us_init", T=T, m=m)
        if self.replace_zeros and not us.any():
            return self.controls(T, m)
        if self.pad == "seed":
            nonzero = np.flatnonzero(np.any(us != 0.0, axis=1))
            start = 0 if nonzero.size == 0 else int(nonzero[-1]) + 1
            if start < T:
                us = us.copy()
                us[start:] = self.controls(T, m)[start:]
        return us


def _check_model(m) -> None:
    if not isinstance(m, mujoco.MjModel):
        raise TypeError(f"`model` must be a mujoco.MjModel; got {type(m).__name__}")
    if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        raise ValueError("`model`: mjd_transitionFD does not support the RK4 integrator; use Euler or implicit")
    if m.nu < 1:
        raise ValueError("`model` has no actuators: nothing to control")


def _check_parallel(parallel: str | None) -> str:
    can_fork = "fork" in multiprocessing.get_all_start_methods()
    parallel = check_choice(("process" if can_fork else "thread") if parallel is None else parallel,
                            "parallel", ("process", "thread"))
    if parallel == "process" and not can_fork:
        raise ValueError("`parallel`='process' needs the fork start method, which this OS lacks; use 'thread'")
    return parallel


def _control_box(m, squash: bool, u_min, u_max) -> tuple[np.ndarray, np.ndarray]:
    """(u_min, u_max) [nu]: as given, else ``ctrlrange`` on ctrl-limited actuators when u is ctrl."""
    limited = np.array([bool(m.actuator_ctrllimited[i]) for i in range(m.nu)], dtype=bool)
    lo = np.where(limited & ~squash, m.actuator_ctrlrange[:, 0], -np.inf)
    hi = np.where(limited & ~squash, m.actuator_ctrlrange[:, 1], np.inf)
    return check_bounds(lo if u_min is None else u_min, hi if u_max is None else u_max, m.nu)


@dataclasses.dataclass(frozen=True, eq=False)
class MujocoSystem:
    """A MuJoCo model with costs: a System that iLQR and the horizon search take.

    Args:
      model: the ``mujoco.MjModel`` (see :func:`load_model`, :func:`suite_model`); RK4 is
        rejected (``mjd_transitionFD`` does not support it).
      x0: initial state (qpos, qvel, act) [nq + nv + na]; qpos quaternions are normalized.
      running_cost: the :class:`QuadraticCost` c(x, u).
      terminal_cost: the :class:`QuadraticCost` phi(x) (without R).
      M: terminal-set level, Omega_M = {phi <= M} (> 0).
      beta: discount in (0, 1].
      substeps: physics steps per control step (>= 1); the control step is
        ``substeps * model.opt.timestep`` seconds.
      centered: centered finite differences in ``mjd_transitionFD`` (2x the cost, error
        O(eps^2) instead of O(eps)).
      fd_eps: the difference step.
      threads: parallel workers for derivatives and line searches (default: the CPU count).
      parallel: "process" (default where the OS can fork) runs workers 1..threads-1 as forked
        processes; "thread" as threads, which share one core (calls into mujoco's Python
        bindings from two threads do not overlap), so only processes use a second core.
      line_search_batch: step sizes tried at once per line-search trial (default: threads).
      squash: ctrl = sigma(u) on ctrl-limited actuators (u itself unbounded); False: ctrl = u,
        kept inside the box [u_min, u_max] by the box-constrained iLQR.
      u_min: lower box limits on u ([m] or a scalar, -inf open). Default (None): with
        ``squash=False`` the model's ``ctrlrange`` on ctrl-limited actuators (open on the
        others); with the squash unbounded (sigma already maps every u into the range).
      u_max: upper box limits on u (inf open); the same default.
      initial_guess: the :class:`InitialGuess` (default: zeros, used as given).
      name: a label.

    Attributes set at construction: ``sigma`` (the :class:`Squash`), ``compiled_running_cost``
    and ``compiled_terminal_cost`` (the costs bound to the model, :class:`CompiledCost`).
    """

    model: object
    x0: np.ndarray
    running_cost: QuadraticCost
    terminal_cost: QuadraticCost
    _: dataclasses.KW_ONLY
    M: float
    beta: float = 1.0
    substeps: int = 1
    centered: bool = False
    fd_eps: float = 1e-6
    threads: int | None = None
    parallel: str | None = None
    line_search_batch: int | None = None
    squash: bool = True
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    initial_guess: InitialGuess = InitialGuess()
    name: str = "mujoco"
    starts: tuple = ()  # the system's own initial guesses for a search's restart horizons

    def __post_init__(self):
        require_mujoco("MujocoSystem")
        m = self.model
        _check_model(m)
        x0 = as_vector(self.x0, "x0", size=m.nq + m.nv + m.na).copy()
        mujoco.mj_normalizeQuat(m, x0[: m.nq])
        fields = dict(
            x0=x0,
            M=check_scalar(self.M, "M", positive=True),
            beta=check_beta(self.beta),
            substeps=check_int(self.substeps, "substeps"),
            threads=check_int((os.cpu_count() or 1) if self.threads is None else self.threads, "threads"),
            parallel=_check_parallel(self.parallel),
        )
        check_scalar(self.fd_eps, "fd_eps", positive=True)
        if not isinstance(self.squash, (bool, np.bool_)):
            raise TypeError(f"`squash` must be True or False; got {self.squash!r}")
        fields["u_min"], fields["u_max"] = _control_box(m, self.squash, self.u_min, self.u_max)
        batch = fields["threads"] if self.line_search_batch is None else self.line_search_batch
        fields["line_search_batch"] = check_int(batch, "line_search_batch")
        if not isinstance(self.initial_guess, InitialGuess):
            raise TypeError(f"`initial_guess` must be an InitialGuess; got {type(self.initial_guess).__name__}")
        fields.update(
            sigma=Squash.of(m, enabled=self.squash),
            compiled_running_cost=CompiledCost(m, self.running_cost, "running_cost", running=True),
            compiled_terminal_cost=CompiledCost(m, self.terminal_cost, "terminal_cost", running=False),
            _data=mujoco.MjData(m),
            _backends={},
        )
        for key, value in fields.items():
            object.__setattr__(self, key, value)
        if not np.all(np.isfinite(self.step(x0, np.zeros(m.nu)))):
            raise ValueError("`x0`: mj_step from (x0, u = 0) is not finite or raised a MuJoCo warning; check x0")

    # -- sizes
    @property
    def state_dim(self) -> int:
        return int(self.x0.shape[0])

    @property
    def tangent_dim(self) -> int:
        return 2 * self.model.nv + self.model.na

    @property
    def control_dim(self) -> int:
        return int(self.model.nu)

    @property
    def bounded(self) -> bool:
        """Whether any control limit is finite (the solver then runs the box-constrained sweep)."""
        return bool(np.any(np.isfinite(self.u_min)) or np.any(np.isfinite(self.u_max)))

    @property
    def dt(self) -> float:
        """Seconds per control step."""
        return float(self.substeps * self.model.opt.timestep)

    def replace(self, **changes) -> "MujocoSystem":
        """A validated copy with some fields changed (the model is shared, not copied).

        Changing ``squash`` without passing ``u_min`` / ``u_max`` resets the limits to the new
        mode's default (the ctrlrange box, or none under the squash).
        """
        if "squash" in changes:
            changes.setdefault("u_min", None)
            changes.setdefault("u_max", None)
        return dataclasses.replace(self, **changes)

    # -- the System protocol: one state at a time (the backend is the fast path)
    def difference(self, x_ref, x) -> np.ndarray:
        """x (-) x_ref [2 nv + na]."""
        return difference(self.model, np.asarray(x_ref, float), np.asarray(x, float))

    def integrate(self, x, dx) -> np.ndarray:
        """x (+) dx [nq + nv + na]."""
        return integrate(self.model, np.asarray(x, float), np.asarray(dx, float))

    def guess(self, T: int) -> np.ndarray:
        """The controls [T, m] a solve at horizon T starts from when given none."""
        return self.initial_guess.controls(T, self.control_dim)

    def step(self, x, u) -> np.ndarray:
        """f(x, u) [nx]; NaNs when MuJoCo warned (bad qpos/qvel/qacc) or the state is not finite."""
        d = self._data
        set_state(self.model, d, np.asarray(x, float))
        self.sigma.apply_into(d.ctrl, np.asarray(u, dtype=np.float64))
        ok = advance(self.model, d, self.substeps)
        out = get_state(self.model, d)
        return out if ok else np.full_like(out, np.nan)

    def running(self, x, u) -> float:
        """c(x, u)."""
        d = self._data
        set_state(self.model, d, np.asarray(x, float))
        mujoco.mj_kinematics(self.model, d)
        return self.compiled_running_cost.value(self.model, d, np.asarray(x, float), np.asarray(u, float))

    def phi(self, x) -> float:
        """phi(x)."""
        d = self._data
        set_state(self.model, d, np.asarray(x, float))
        mujoco.mj_kinematics(self.model, d)
        return self.compiled_terminal_cost.value(self.model, d, np.asarray(x, float), None)

    def stage_costs(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        """(c(xs[k], us[k]) [T], phi(xs[k]) [T+1]) along a plan xs [T+1, nx], us [T, m]."""
        xs, us = np.asarray(xs, float), np.asarray(us, float)
        c = np.array([self.running(x, u) for x, u in zip(xs[:-1], us)])
        return c, np.array([self.phi(x) for x in xs])

    def in_terminal_set(self, x) -> bool:
        """x in Omega_M = {phi(x) <= M}."""
        return self.phi(x) <= self.M

    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(A [n, n], B [n, m]) of f at (x, u) in the tangent space (mjd_transitionFD)."""
        n, m = self.tangent_dim, self.control_dim
        A, B = np.empty((n, n)), np.empty((n, m))
        linearize(self.model, self._data, np.asarray(x, float), self.sigma.apply(u), self.substeps,
                  self.fd_eps, self.centered, A, B)
        return A, B * self.sigma.slope(u)

    # -- solving
    def capacities(self, T_max: int) -> list[int]:
        """The padded horizons a sweep up to T_max uses: 16, 64, 256, ... capped at T_max.

        Each T runs on the smallest capacity >= T, so short horizons do not pay for T_max stages
        (at most ``CAPACITY_FACTOR`` x wasted work) and a sweep uses O(log T_max) backends, not
        T_max.
        """
        T_max = check_int(T_max, "T_max")
        check_fits(T_max, self.tangent_dim, self.control_dim, second_order=False, batch=self.line_search_batch,
                   name="T_max")
        out, c = [], SMALLEST_CAPACITY
        while c < T_max:
            out.append(c)
            c *= CAPACITY_FACTOR
        return out + [T_max]

    def backend(self, capacity: int) -> MujocoBackend:
        """The iLQR backend of padded horizon ``capacity`` (cached)."""
        capacity = check_int(capacity, "capacity")
        b = self._backends.get(capacity)
        if b is None:
            b = self._backends[capacity] = MujocoBackend(self, capacity, u_min=self.u_min, u_max=self.u_max)
        return b

    def solve(self, T: int, us_init=None, *, options: ilqr.Options | None = None, capacity: int | None = None,
              x0=None, extends: ilqr.Solution | None = None) -> ilqr.Solution:
        """FH-OCP at horizon T by the one iLQR (:func:`freehorizon.ilqr.solve_backend`).

        Args:
          T: the horizon (>= 1).
          us_init: initial controls [T, m], or None; :attr:`initial_guess` turns it into the
            controls iLQR starts from (:meth:`InitialGuess.resolve`).
          options: iLQR Options.
          capacity: the padded horizon (>= T, default T); picks the cached backend.
          x0: a start state overriding the system's.
          extends: a Solution at another horizon: start from its controls padded with zeros (or
            cut) to T, as ``us_init`` (the initial-guess rules apply). When it is a solve of this
            system from the same x0 and beta and the rollout of the start reproduces its states
            bit for bit on the stages they share (:meth:`_shared_stages`), its derivatives of
            those stages are reused and only the new ones computed: the result is the same as
            from ``us_init``, one linearization cheaper (a 1-step chain linearizes one stage).

        Solution.xs are full states (qpos, qvel, act); K acts on tangent differences ``x (-) xs[k]``.
        """
        T, capacity = check_horizon(T, capacity)
        check_fits(capacity, self.tangent_dim, self.control_dim, second_order=False, batch=self.line_search_batch)
        m = self.control_dim
        if extends is not None:
            if us_init is not None:
                raise ValueError("Pass `us_init` or `extends`, not both: `extends` starts from its own controls.")
            prev = np.asarray(extends.us, dtype=np.float64)
            us_init = np.zeros((T, m))
            us_init[: min(T, prev.shape[0])] = prev[:T]
        us = self.initial_guess.resolve(us_init, T, m)
        x0 = self.x0 if x0 is None else as_vector(x0, "x0", size=self.state_dim)
        backend = self.backend(capacity)
        start = 0 if extends is None else self._shared_stages(backend, extends, x0, us)
        previous = extends._linearization.D if start else None
        return ilqr.solve_backend(backend, x0, T, us, beta=self.beta, options=options, previous=previous, start=start)

    def _shared_stages(self, backend: MujocoBackend, extends: ilqr.Solution, x0, us) -> int:
        """How many leading stages of ``extends``' derivatives a solve from ``us`` [T, m] may reuse.

        Those of a solve of this system (any capacity) from the same x0 and beta, on the stages
        k < min(extends.T, T) when the start's controls there are extends' and its rollout
        reproduces extends' states bit for bit (then each stage's (x, u), hence its derivatives,
        are the same numbers); else 0 (all recomputed).
        """
        lin = extends._linearization
        other = None if lin is None else getattr(lin.program, "system", None)
        if other is not self or extends.beta != self.beta or not np.array_equal(lin.x0, x0):
            return 0
        start = min(extends.T, us.shape[0])
        if not np.array_equal(us[:start], extends.us[:start]):
            return 0
        us_pad = np.zeros((backend.capacity, us.shape[1]))
        us_pad[:start] = us[:start]
        prefix = backend.rollout(x0, us_pad, start, self.beta)
        return start if np.array_equal(prefix.xs[: start + 1], extends.xs[: start + 1]) else 0
