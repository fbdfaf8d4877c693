"""MuJoCo systems under the one iLQR: f by ``mj_step``, its linearization by ``mjd_transitionFD``.

The problem is FH-OCP / AC-OCP of :mod:`freehorizon.ilqr` and :mod:`freehorizon.horizon` with

    x = (qpos [nq], qvel [nv], act [na])                    state, nx = nq + nv + na
    f(x, u)  = ``substeps`` calls of mj_step with ctrl = sigma(u)   one control step of substeps * timestep s
    sigma(u) = mid + half tanh((u - mid) / half) on ctrl-limited actuators (range mid +- half),
               the identity on the others: a smooth squash, so f has no kink at the limits
               (with MuJoCo's own clamping, iLQR's linear model jumps there and its steps stall)
    dx = x (-) x_ref = (mj_differentiatePos(qpos_ref -> qpos), qvel - qvel_ref, act - act_ref)
    x (+) dx = (mj_integratePos(qpos, dq), qvel + dv, act + da)   tangent, n = 2 nv + na

iLQR works in the tangent space: ``fx [n, n]``, ``fu [n, m]`` are ``mjd_transitionFD``'s A and B
(composed over the substeps; the stages split over worker processes), the gains ``K [m, n]`` act
on ``x (-) xs[k]``, so the free joint's unit quaternion (the fish) is never perturbed off the
unit sphere.

Costs (:class:`QuadraticCost`) are sums of

    PointTerm   0.5 (p(x) - p_target)' W (p(x) - p_target)   p = world position of a named body,
                                                              site or geom (id resolved once)
    StateTerm   0.5 (x (-) x_target)' W (x (-) x_target)     in tangent coordinates
    controls    0.5 (u - u_target)' R (u - u_target)         (running cost only)

with the Gauss-Newton model cxx = J' W J (J = mj_jacBody/Site/Geom for points, the identity for
state terms; exact for hinges and slides, first-order for the quaternion). The running cost of
stage k is evaluated at x_k (before the step), phi at x_T.

``f`` is a pure function of (x, u): each control step starts from a fresh warm start
(``qacc_warmstart = 0``) and the time is not part of the state, so rollouts and derivatives are
deterministic bit for bit, on any number of threads. A step that raises MuJoCo's bad-qpos /
bad-qvel / bad-qacc warning (MuJoCo then silently resets the data) or leaves a non-finite state is
reported as an infinite cost, so the line search rejects it.

:class:`MujocoSystem` is the Problem-like object (``x0``, ``M``, ``beta``, ``control_dim``,
``state_dim``, ``step``, ``running_cost``, ``terminal_cost``, ``phi``, ``in_terminal_set``,
``linearize``, ``replace``) and ``solve_fh(T, us_init, *, options, capacity)``, which runs
:func:`freehorizon.ilqr.solve_backend` over a :class:`MujocoBackend` (cached per capacity).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import mmap
import multiprocessing
import os
import warnings
import weakref
from typing import Callable

import numpy as np

from freehorizon import ilqr
from freehorizon.costs import weight_matrix
from freehorizon.problem import as_vector, check_scalar

# mujoco picks its OpenGL backend when imported; headless EGL unless the user chose (video.py)
os.environ.setdefault("MUJOCO_GL", "egl")

try:  # keep the error message for a clear failure at construction
    import mujoco
except ImportError as _exc:  # pragma: no cover - mujoco is a dependency
    mujoco = None
    _MUJOCO_IMPORT_ERROR = _exc

_BAD_WARNINGS = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")


# ----------------------------------------------------------------------------- models


def load_model(source: str, *, assets: dict | None = None) -> "mujoco.MjModel":
    """An MjModel from a file path (``.xml`` / ``.mjb``) or an MJCF string."""
    if mujoco is None:  # pragma: no cover
        raise ImportError(f"freehorizon's MuJoCo systems need `mujoco`: {_MUJOCO_IMPORT_ERROR}")
    if not isinstance(source, str):
        raise TypeError(f"`source` must be a path or an MJCF string; got {type(source).__name__}")
    if source.lstrip().startswith("<"):
        return mujoco.MjModel.from_xml_string(source, assets or {})
    if not os.path.exists(source):
        raise FileNotFoundError(f"`source`: no model file {source!r} (pass a path or an MJCF string)")
    if source.endswith(".mjb"):
        return mujoco.MjModel.from_binary_path(source)
    return mujoco.MjModel.from_xml_path(source, assets or {})


def suite_model(domain: str, *args) -> "mujoco.MjModel":
    """dm_control suite domain's model, read from the installed dm_control package (never copied).

    ``suite_model("fish")``, ``suite_model("swimmer", 6)`` (``args`` go to the domain's
    ``get_model_and_assets``).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")  # dm_control warns about GLFW without a display
    import importlib

    try:
        module = importlib.import_module(f"dm_control.suite.{domain}")
    except ImportError as exc:
        raise ValueError(f"`domain`: no dm_control suite domain {domain!r} ({exc})") from exc
    xml, assets = module.get_model_and_assets(*args)
    return mujoco.MjModel.from_xml_string(xml, assets)


# ----------------------------------------------------------------------------- costs

_POINT_KINDS = ("body", "site", "geom")


@dataclasses.dataclass(frozen=True)
class PointTerm:
    """0.5 (p - target)' W (p - target), p the world position of body/site/geom ``name``."""

    kind: str
    name: str
    target: np.ndarray
    W: np.ndarray

    def __post_init__(self):
        if self.kind not in _POINT_KINDS:
            raise ValueError(f"`kind` must be one of {_POINT_KINDS}; got {self.kind!r}")
        object.__setattr__(self, "target", as_vector(self.target, "target", size=3))
        object.__setattr__(self, "W", weight_matrix(self.W, "W", 3))


@dataclasses.dataclass(frozen=True)
class StateTerm:
    """0.5 (x (-) x_target)' W (x (-) x_target), W [n, n] in tangent coordinates."""

    x_target: np.ndarray
    W: np.ndarray


@dataclasses.dataclass(frozen=True)
class QuadraticCost:
    """A sum of PointTerm / StateTerm plus 0.5 (u - u_target)' R (u - u_target) (R None: none)."""

    terms: tuple = ()
    R: np.ndarray | None = None
    u_target: np.ndarray | None = None


class _CompiledCost:
    """A QuadraticCost bound to a model: ids resolved by name once, arrays in float64."""

    def __init__(self, model, cost: QuadraticCost, name: str, *, running: bool):
        if not isinstance(cost, QuadraticCost):
            raise TypeError(f"`{name}` must be a QuadraticCost; got {type(cost).__name__}")
        nq, nv, na, nu = model.nq, model.nv, model.na, model.nu
        n = 2 * nv + na
        self.points = []  # (kind, id, target, W)
        self.states = []  # (x_target, W)
        for term in cost.terms:
            if isinstance(term, PointTerm):
                obj = {"body": mujoco.mjtObj.mjOBJ_BODY, "site": mujoco.mjtObj.mjOBJ_SITE, "geom": mujoco.mjtObj.mjOBJ_GEOM}
                i = mujoco.mj_name2id(model, obj[term.kind], term.name)
                if i < 0:
                    raise ValueError(f"`{name}`: the model has no {term.kind} named {term.name!r}")
                self.points.append((term.kind, i, term.target, term.W))
            elif isinstance(term, StateTerm):
                x_t = as_vector(term.x_target, f"{name}.x_target", size=nq + nv + na)
                self.states.append((x_t, weight_matrix(term.W, f"{name}.W", n)))
            else:
                raise TypeError(f"`{name}.terms` must hold PointTerm or StateTerm; got {type(term).__name__}")
        if cost.R is not None and not running:
            raise ValueError(f"`{name}`: a terminal cost has no control term; set R=None")
        self.R = None if cost.R is None else weight_matrix(cost.R, f"{name}.R", nu)
        self.u_target = np.zeros(nu) if cost.u_target is None else as_vector(cost.u_target, f"{name}.u_target", size=nu)
        self.nq, self.nv, self.na, self.n, self.nu = nq, nv, na, n, nu

    @staticmethod
    def position_array(data, kind):
        """The data array holding world positions of objects of ``kind`` (a view)."""
        return {"body": data.xpos, "site": data.site_xpos, "geom": data.geom_xpos}[kind]

    def position(self, data, kind, i):
        return self.position_array(data, kind)[i]

    def values(self, model, xs, us, points) -> np.ndarray:
        """Stage costs [T] from states xs [T, nx], controls us [T, m], point positions [T, 3] each."""
        total = np.zeros(xs.shape[0])
        for (_, _, target, W), p in zip(self.points, points):
            e = p - target
            total += 0.5 * np.einsum("ti,ij,tj->t", e, W, e)
        for x_t, W in self.states:
            e = np.stack([_difference(model, x_t, x) for x in xs])
            total += 0.5 * np.einsum("ti,ij,tj->t", e, W, e)
        if self.R is not None:
            w = us - self.u_target
            total += 0.5 * np.einsum("ti,ij,tj->t", w, self.R, w)
        return total

    def value(self, model, data, x, u) -> float:
        """The cost at x (and u), with the kinematics of x already in ``data``."""
        total = 0.0
        for kind, i, target, W in self.points:
            e = self.position(data, kind, i) - target
            total += 0.5 * e @ W @ e
        for x_t, W in self.states:
            e = _difference(model, x_t, x)
            total += 0.5 * e @ W @ e
        if self.R is not None:
            w = u - self.u_target
            total += 0.5 * w @ self.R @ w
        return float(total)

    def quadratic(self, model, data, x, u):
        """(cx [n], cxx [n, n], cu [m], cuu [m, m]) with kinematics and com positions in ``data``."""
        n, nv = self.n, self.nv
        cx = np.zeros(n)
        cxx = np.zeros((n, n))
        jacp = np.zeros((3, nv))
        for kind, i, target, W in self.points:
            e = self.position(data, kind, i) - target
            if kind == "body":
                mujoco.mj_jacBody(model, data, jacp, None, i)
            elif kind == "site":
                mujoco.mj_jacSite(model, data, jacp, None, i)
            else:
                mujoco.mj_jacGeom(model, data, jacp, None, i)
            WJ = W @ jacp
            cx[:nv] += jacp.T @ (W @ e)
            cxx[:nv, :nv] += jacp.T @ WJ
        for x_t, W in self.states:
            e = _difference(model, x_t, x)
            cx += W @ e
            cxx += W
        if self.R is None:
            return cx, cxx, np.zeros(self.nu), np.zeros((self.nu, self.nu))
        return cx, cxx, self.R @ (u - self.u_target), self.R


# ----------------------------------------------------------------------------- tangent space


def _difference(model, x_ref, x) -> np.ndarray:
    """x (-) x_ref [2 nv + na]."""
    nq, nv = model.nq, model.nv
    dq = np.empty(nv)
    mujoco.mj_differentiatePos(model, dq, 1.0, x_ref[:nq], x[:nq])
    return np.concatenate([dq, x[nq:] - x_ref[nq:]])


def _integrate(model, x, dx) -> np.ndarray:
    """x (+) dx [nq + nv + na]."""
    nq, nv = model.nq, model.nv
    q = np.array(x[:nq], dtype=np.float64)
    mujoco.mj_integratePos(model, q, np.asarray(dx[:nv], dtype=np.float64), 1.0)
    return np.concatenate([q, x[nq:] + dx[nv:]])


# ----------------------------------------------------------------------------- the system


@dataclasses.dataclass(frozen=True, eq=False)
class MujocoSystem:
    """A MuJoCo model with costs: the Problem-like object iLQR and the horizon search take.

    Args:
      model: the ``mujoco.MjModel`` (see :func:`load_model`, :func:`suite_model`); RK4 is
        rejected (``mjd_transitionFD`` does not support it).
      x0: initial state (qpos, qvel, act) [nq + nv + na]; qpos quaternions are normalized.
      running_cost, terminal_cost: :class:`QuadraticCost` (the terminal one without R).
      M: terminal-set level, Omega_M = {phi <= M} (> 0). beta: discount in (0, 1].
      substeps: physics steps per control step (>= 1); the control step is
        ``substeps * model.opt.timestep`` seconds.
      centered: centered finite differences in ``mjd_transitionFD`` (2x the cost, error
        O(eps^2) instead of O(eps)). fd_eps: the difference step.
      threads: parallel workers for derivatives and line searches (default: the CPU count).
      parallel: "process" (default where the OS can fork) runs workers 1..threads-1 as forked
        processes; "thread" as threads. Calls of mj_step / mjd_transitionFD from two Python
        threads (each with its own MjData) did not run in parallel with mujoco 4.0.1 here
        (1.0 CPU second per wall second, while two processes, or mujoco.rollout's native
        threads, used both cores), so only processes use a second core.
      line_search_batch: step sizes tried at once per line-search trial (default: threads).
      squash: ctrl = sigma(u) (module docstring) on ctrl-limited actuators; False passes u to
        MuJoCo, which clamps it.
      seed: ``seed(T) -> us [T, m]``, the initial guess used when ``us_init`` is None *or all
        zeros* (default: zeros). The fish at u = 0 is a stationary point of iLQR (no gravity,
        drag with zero derivative at rest: the gradient in u vanishes), so an all-zero guess,
        which the horizon search passes for its first and its cold horizons, carries no
        information and is replaced by the seed.
      seed_padding: also replace the *trailing* all-zero rows of a guess (the zero padding of
        the horizon search's warm start ``extend_controls(us_prev, T)``) by the seed's rows for
        those stages (the seed is a function of absolute time, so the gait continues in phase).
        Off by default (the authors' rule pads with zeros). Why one might want it: at u = 0 the
        linearization sees little way to move, and the 6-link swimmer's zero-padded grid chain
        kept controls ~0 after stage 500 (rms 0.01) at T = 600..1500, coasting. It is not a
        uniform improvement (docs/mujoco.md: the seed-padded chain ended farther from the target
        at T >= 400). A row is padding only if it is exactly zero.
      name: a label.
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
    seed: Callable[[int], np.ndarray] | None = None
    seed_padding: bool = False
    name: str = "mujoco"

    def __post_init__(self):
        if mujoco is None:  # pragma: no cover
            raise ImportError(f"MujocoSystem needs `mujoco`: {_MUJOCO_IMPORT_ERROR}")
        m = self.model
        if not isinstance(m, mujoco.MjModel):
            raise TypeError(f"`model` must be a mujoco.MjModel; got {type(m).__name__}")
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
            raise ValueError("`model`: mjd_transitionFD does not support the RK4 integrator; use Euler or implicit")
        if m.nu < 1:
            raise ValueError("`model` has no actuators: nothing to control")
        x0 = as_vector(self.x0, "x0", size=m.nq + m.nv + m.na).copy()
        mujoco.mj_normalizeQuat(m, x0[: m.nq])
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "M", check_scalar(self.M, "M", positive=True))
        beta = check_scalar(self.beta, "beta")
        if not 0.0 < beta <= 1.0:
            raise ValueError(f"`beta` must lie in (0, 1]; got {beta}. Use 1 for no discount.")
        object.__setattr__(self, "beta", beta)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) or self.substeps < 1:
            raise ValueError(f"`substeps` must be an integer >= 1; got {self.substeps!r}")
        check_scalar(self.fd_eps, "fd_eps", positive=True)
        threads = (os.cpu_count() or 1) if self.threads is None else self.threads
        if not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"`threads` must be an integer >= 1; got {self.threads!r}")
        object.__setattr__(self, "threads", int(threads))
        can_fork = "fork" in multiprocessing.get_all_start_methods()
        parallel = ("process" if can_fork else "thread") if self.parallel is None else self.parallel
        if parallel not in ("process", "thread"):
            raise ValueError(f"`parallel` must be 'process' or 'thread'; got {self.parallel!r}")
        if parallel == "process" and not can_fork:
            raise ValueError("`parallel`='process' needs the fork start method, which this OS lacks; use 'thread'")
        object.__setattr__(self, "parallel", parallel)
        batch = self.threads if self.line_search_batch is None else self.line_search_batch
        if not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ValueError(f"`line_search_batch` must be an integer >= 1; got {self.line_search_batch!r}")
        object.__setattr__(self, "line_search_batch", int(batch))
        if self.seed is not None and not callable(self.seed):
            raise TypeError(f"`seed` must be callable seed(T) -> us [T, m]; got {self.seed!r}")
        limited = np.array([bool(m.actuator_ctrllimited[i]) for i in range(m.nu)]) & bool(self.squash)
        lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
        mid = np.where(limited, 0.5 * (lo + hi), 0.0)
        half = np.where(limited, 0.5 * (hi - lo), 1.0)
        object.__setattr__(self, "_squash", (limited.any(), limited, mid, half))
        object.__setattr__(self, "_c", _CompiledCost(m, self.running_cost, "running_cost", running=True))
        object.__setattr__(self, "_phi", _CompiledCost(m, self.terminal_cost, "terminal_cost", running=False))
        object.__setattr__(self, "_data", mujoco.MjData(m))
        object.__setattr__(self, "_backends", {})
        x1 = self.step(x0, np.zeros(m.nu))
        if not np.all(np.isfinite(x1)):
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
    def dt(self) -> float:
        """Seconds per control step."""
        return float(self.substeps * self.model.opt.timestep)

    def replace(self, **changes) -> "MujocoSystem":
        """A validated copy with some fields changed (the model is shared, not copied)."""
        return dataclasses.replace(self, **changes)

    # -- state helpers
    def difference(self, x_ref, x) -> np.ndarray:
        """x (-) x_ref [2 nv + na]."""
        return _difference(self.model, np.asarray(x_ref, float), np.asarray(x, float))

    def integrate(self, x, dx) -> np.ndarray:
        """x (+) dx [nq + nv + na]."""
        return _integrate(self.model, np.asarray(x, float), np.asarray(dx, float))

    def guess(self, T: int) -> np.ndarray:
        """The initial guess at horizon T when none is given: ``seed(T)`` or zeros [T, m]."""
        if self.seed is None:
            return np.zeros((T, self.control_dim))
        us = np.asarray(self.seed(T), dtype=np.float64)
        if us.shape != (T, self.control_dim):
            raise ValueError(f"`seed({T})` must return shape ({T}, {self.control_dim}); got {us.shape}")
        return us

    def fill_padding(self, us) -> np.ndarray:
        """us [T, m] with its trailing exactly-zero rows replaced by ``guess(T)``'s rows (a copy)."""
        us = np.asarray(us, dtype=np.float64)
        nonzero = np.flatnonzero(np.any(us != 0.0, axis=1))
        start = 0 if nonzero.size == 0 else int(nonzero[-1]) + 1
        if start == us.shape[0] or self.seed is None:
            return us
        out = us.copy()
        out[start:] = self.guess(us.shape[0])[start:]
        return out

    def ctrl(self, u) -> np.ndarray:
        """sigma(u): the ctrl MuJoCo receives for control u [..., m]."""
        on, limited, mid, half = self._squash
        u = np.asarray(u, dtype=np.float64)
        if not on:
            return u
        return np.where(limited, mid + half * np.tanh((u - mid) / half), u)

    def ctrl_slope(self, u) -> np.ndarray:
        """d sigma / du [..., m] (diagonal)."""
        on, limited, mid, half = self._squash
        u = np.asarray(u, dtype=np.float64)
        if not on:
            return np.ones_like(u)
        return np.where(limited, 1.0 - np.tanh((u - mid) / half) ** 2, 1.0)

    # -- one step, costs, linearization (slow, single-state; the backend is the fast path)
    def step(self, x, u) -> np.ndarray:
        """f(x, u) [nx]; NaNs when MuJoCo warned (bad qpos/qvel/qacc) or the state is not finite."""
        d = self._data
        _set_state(self.model, d, np.asarray(x, float))
        d.ctrl[:] = self.ctrl(u)
        ok = _advance(self.model, d, self.substeps)
        out = _get_state(self.model, d)
        return out if ok else np.full_like(out, np.nan)

    def running(self, x, u) -> float:
        """c(x, u)."""
        d = self._data
        _set_state(self.model, d, np.asarray(x, float))
        mujoco.mj_kinematics(self.model, d)
        return self._c.value(self.model, d, np.asarray(x, float), np.asarray(u, float))

    def phi(self, x) -> float:
        """phi(x)."""
        d = self._data
        _set_state(self.model, d, np.asarray(x, float))
        mujoco.mj_kinematics(self.model, d)
        return self._phi.value(self.model, d, np.asarray(x, float), None)

    def in_terminal_set(self, x) -> bool:
        return self.phi(x) <= self.M

    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(A [n, n], B [n, m]) of f at (x, u) in the tangent space (mjd_transitionFD)."""
        n, m = self.tangent_dim, self.control_dim
        A, B = np.empty((n, n)), np.empty((n, m))
        _linearize(self.model, self._data, np.asarray(x, float), self.ctrl(u), self.substeps,
                   self.fd_eps, self.centered, A, B)
        return A, B * self.ctrl_slope(u)

    # -- solving
    def backend(self, capacity: int) -> "MujocoBackend":
        """The iLQR backend of padded horizon ``capacity`` (cached)."""
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"`capacity` must be an integer >= 1; got {capacity!r}")
        b = self._backends.get(int(capacity))
        if b is None:
            b = self._backends[int(capacity)] = MujocoBackend(self, int(capacity))
        return b

    def solve_fh(self, T: int, us_init=None, *, options: ilqr.Options | None = None, capacity: int | None = None, x0=None) -> ilqr.Solution:
        """FH-OCP at horizon T by the one iLQR (:func:`freehorizon.ilqr.solve_backend`).

        ``us_init`` [T, m] (None, or all zeros: :meth:`guess`; trailing zero rows: the seed's rows,
        see ``seed_padding``); ``capacity`` >= T picks the cached backend;
        ``x0`` overrides the system's start state. Solution.xs are full states (qpos, qvel, act);
        K acts on tangent differences ``x (-) xs[k]``.
        """
        T, capacity = ilqr.check_horizon(T, capacity)
        if us_init is not None:
            us_init = np.asarray(us_init, dtype=np.float64)
            if self.seed is not None and us_init.shape == (T, self.control_dim):
                if not us_init.any():
                    us_init = None  # all zeros: replaced by the seed (see the class docstring)
                elif self.seed_padding:
                    us_init = self.fill_padding(us_init)
        us_init = self.guess(T) if us_init is None else us_init
        if us_init.shape != (T, self.control_dim):
            raise ValueError(f"`us_init` must have shape (T, m) = ({T}, {self.control_dim}); got {us_init.shape}.")
        if not np.all(np.isfinite(us_init)):
            raise ValueError("`us_init` contains NaN or inf; pass finite controls.")
        x0 = self.x0 if x0 is None else as_vector(x0, "x0", size=self.state_dim)
        return ilqr.solve_backend(self.backend(int(capacity)), x0, T, us_init, beta=self.beta, options=options)


# ----------------------------------------------------------------------------- low-level stepping


def _set_state(model, d, x):
    nq, nv = model.nq, model.nv
    d.qpos[:] = x[:nq]
    d.qvel[:] = x[nq : nq + nv]
    if model.na:
        d.act[:] = x[nq + nv :]
    d.qacc_warmstart[:] = 0.0  # f is a pure function of (x, u)
    d.time = 0.0
    d.warning.number[:] = 0  # type: ignore[attr-defined]


def _get_state(model, d) -> np.ndarray:
    if model.na:
        return np.concatenate([d.qpos, d.qvel, d.act])
    return np.concatenate([d.qpos, d.qvel])


_BAD_IDX = None


def _bad_indices():
    global _BAD_IDX
    if _BAD_IDX is None:
        _BAD_IDX = [int(getattr(mujoco.mjtWarning, w)) for w in _BAD_WARNINGS]
    return _BAD_IDX


def _advance(model, d, substeps) -> bool:
    """``substeps`` mj_steps; False when MuJoCo warned (it then resets) or the state is not finite."""
    for _ in range(substeps):
        mujoco.mj_step(model, d)
    num = d.warning.number
    for i in _bad_indices():
        if num[i]:
            return False
    return bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())


def _linearize(model, d, x, u, substeps, eps, centered, A, B):
    """A, B of one control step at (x, u), written in place; composed over substeps."""
    _set_state(model, d, x)
    d.ctrl[:] = u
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

    Stages ``k < T`` of the padded horizon ``capacity`` (Tp) are computed; stages ``k >= T``
    are no-ops (x frozen, zero cost, fx = I, fu = 0). Derivatives are split into ``threads``
    contiguous blocks, one MjData per worker; line searches try ``batch`` step sizes at once, one
    per worker (both in the calling process below ``parallel_min_T`` stages, where a hand-off
    costs more). Workers 1.. are forked processes (:class:`_ForkedWorkers`) or threads
    (``system.parallel``). Every result is independent of the worker count and kind (f is pure).
    """

    traceable = False
    parallel_min_T = 64  # below this many stages a thread hand-off costs more than it saves

    def __init__(self, system: MujocoSystem, capacity: int):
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
        self.stats = {"rollouts": 0, "derivative_stages": 0}

    def _parallel(self, T) -> bool:
        return (self._forked or self._pool is not None) and T >= self.parallel_min_T

    def _get_workers(self) -> "_ForkedWorkers":
        if self._workers is None:
            self._workers = _ForkedWorkers(self, self.threads)
        return self._workers

    def close(self) -> None:
        """Stop the forked workers (also done when the backend is collected or at exit)."""
        if self._workers is not None:
            self._workers.close()
            self._workers = None

    # -- rollouts
    def _rollout(self, d, x0, us_ref, T, beta, xs_ref=None, K=None, kff=None, alpha=0.0):
        """Open loop (xs_ref None) or closed loop u = us_ref + alpha kff + K (x (-) xs_ref).

        The hot loop only steps and records; costs are evaluated vectorized afterwards from the
        recorded point positions (the kinematics of x_i are in ``d`` right after mj_step).
        """
        model, sysm = self.model, self.system
        nq, nv, na = model.nq, model.nv, model.na
        Tp = self.capacity
        c = sysm._c
        substeps = sysm.substeps
        xs = np.empty((Tp + 1, x0.shape[0]))
        us = np.array(us_ref, dtype=np.float64, copy=True)
        xs[0] = x0
        _set_state(model, d, x0)
        sources = [(c.position_array(d, kind), i) for kind, i, _, _ in c.points]
        P = [np.empty((T + 1, 3)) for _ in c.points]
        dq = np.empty(nv)
        dx = np.empty(self.n)
        qpos, qvel, act, ctrl, warm = d.qpos, d.qvel, d.act, d.ctrl, d.qacc_warmstart
        closed = xs_ref is not None
        on, limited, mid, half = sysm._squash
        if not closed:
            ctrls = sysm.ctrl(us[:T])
        if closed:
            kff_alpha = us_ref[:T] + alpha * kff[:T]
        step = mujoco.mj_step
        diff = mujoco.mj_differentiatePos
        for i in range(T):
            if closed:
                xr = xs_ref[i]
                diff(model, dq, 1.0, xr[:nq], qpos)
                dx[:nv] = dq
                dx[nv : 2 * nv] = qvel - xr[nq : nq + nv]
                if na:
                    dx[2 * nv :] = act - xr[nq + nv :]
                u = kff_alpha[i] + K[i] @ dx
                us[i] = u
                if on:
                    u = np.where(limited, mid + half * np.tanh((u - mid) / half), u)
                ctrl[:] = u
            else:
                ctrl[:] = ctrls[i]
            warm[:] = 0.0
            step(model, d)  # the kinematics in d are now those of x_i
            for p, (arr, j) in zip(P, sources):
                p[i] = arr[j]
            for _ in range(substeps - 1):
                step(model, d)
            row = xs[i + 1]
            row[:nq] = qpos
            row[nq : nq + nv] = qvel
            if na:
                row[nq + nv :] = act
        ok = not any(d.warning.number[j] for j in _bad_indices()) and bool(np.isfinite(xs[: T + 1]).all())
        if not ok:
            xs[:] = np.nan
            return ilqr.Rollout(xs, us, np.inf, np.inf)
        xs[T + 1 :] = xs[T]
        mujoco.mj_kinematics(model, d)  # d holds x_T
        for p, (arr, j) in zip(P, sources):
            p[T] = arr[j]
        weights = beta ** np.arange(T)
        stage = c.values(model, xs[:T], us[:T], [p[:T] for p in P])
        phi = sysm._phi.value(model, d, xs[T], None)
        return ilqr.Rollout(xs, us, float(weights @ stage), phi)

    def rollout(self, x0, us, T, beta) -> ilqr.Rollout:
        self.stats["rollouts"] += 1
        return self._rollout(self._datas[0], np.asarray(x0, float), np.asarray(us, float), int(T), float(beta))

    def line_search(self, x0, xs, us, K, k, alphas, T, beta) -> ilqr.Rollout:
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
    def _derivative_block(self, j, lo, hi, xs, us, out):
        model, sysm = self.model, self.system
        d = self._datas[j]
        fx, fu, cx, cu, cxx, cuu = out
        c = sysm._c
        ctrls, slopes = sysm.ctrl(us[lo:hi]), sysm.ctrl_slope(us[lo:hi])
        for i in range(lo, hi):
            x, u = xs[i], us[i]
            _linearize(model, d, x, ctrls[i - lo], sysm.substeps, sysm.fd_eps, sysm.centered, fx[i], fu[i])
            fu[i] *= slopes[i - lo]
            _set_state(model, d, x)
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            cx[i], cxx[i], cu[i], cuu[i] = c.quadratic(model, d, x, u)

    def derivatives(self, xs, us, T, second=False) -> ilqr.Derivatives:
        """Gauss-Newton model along (xs, us); ``second`` (DDP terms) is ignored: none from MuJoCo."""
        xs, us = np.asarray(xs, dtype=np.float64), np.asarray(us, dtype=np.float64)
        T = int(T)
        Tp, n, m = self.capacity, self.n, self.m
        self.stats["derivative_stages"] += T
        fx = np.zeros((Tp, n, n))
        fx[T:] = np.eye(n)
        fu = np.zeros((Tp, n, m))
        cx, cu = np.zeros((Tp, n)), np.zeros((Tp, m))
        cxx, cuu, cux = np.zeros((Tp, n, n)), np.zeros((Tp, m, m)), np.zeros((Tp, m, n))
        out = (fx, fu, cx, cu, cxx, cuu)
        blocks = np.linspace(0, T, self.threads + 1).astype(int)
        if self.threads == 1 or not self._parallel(T):
            self._derivative_block(0, 0, T, xs, us, out)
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
        _set_state(self.model, d, xs[T])
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        px, pxx, _, _ = self.system._phi.quadratic(self.model, d, xs[T], np.zeros(m))
        return ilqr.Derivatives(fx, fu, cx, cu, cxx, cuu, cux, px, pxx)


# ----------------------------------------------------------------------------- forked workers


_BLOCK_OUTPUTS = ("fx", "fu", "cx", "cu", "cxx", "cuu")  # what a derivative block writes, in order


def _views(buffer, spec):
    """Numpy views [name -> array] laid out one after another in ``buffer``."""
    out, offset = {}, 0
    for name, shape in spec.items():
        a = np.ndarray(shape, dtype=np.float64, buffer=buffer, offset=offset)
        out[name] = a
        offset += a.nbytes
    return out


def _spec_bytes(spec):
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


class _ForkedWorkers:
    """Workers 1..W-1 of a MujocoBackend as forked processes; worker 0 is the calling process.

    Calls into mujoco's Python bindings from two threads did not overlap (measured: 1.0 CPU s
    per wall s, although the GIL is released: a Python loop runs on while a thread is inside
    mj_step), so threads share one core; processes do not. Inputs (xs, us, K, k) and outputs
    (the derivative blocks, the trial plans) live in one anonymous shared mapping made before
    the fork; commands and the trial costs go
    through pipes. A child computes exactly what the caller would (same code, same MjModel, f
    pure), so results are bit-identical to the sequential path.
    """

    def __init__(self, backend, count):
        Tp, n, m, nx = backend.capacity, backend.n, backend.m, backend.system.state_dim
        B = max(backend.batch, 1)
        spec = dict(xs=(Tp + 1, nx), us=(Tp, m), K=(Tp, m, n), k=(Tp, m), fx=(Tp, n, n), fu=(Tp, n, m),
                    cx=(Tp, n), cu=(Tp, m), cxx=(Tp, n, n), cuu=(Tp, m, m), ls_xs=(B, Tp + 1, nx), ls_us=(B, Tp, m))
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
        self._finalizer = weakref.finalize(self, _ForkedWorkers._stop, self.conns, self.procs)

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
