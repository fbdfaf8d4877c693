"""Quadratic costs about a target.

    running   c(x, u) = 0.5 e(x)' Q e(x) + 0.5 (u - u_target)' R (u - u_target)
    terminal  phi(x)  = 0.5 e(x)' S e(x)
    e(x)_i = x_i - x_target_i,  or for an angle i in ``wrap``:  wrap_angle(x_i - x_target_i) in [-pi, pi]
    wrap_angle(d) = d - 2 pi round(d / (2 pi))    (= atan2(sin d, cos d))

An angle's error is wrapped so that a full turn costs nothing: the pole at theta = 2 pi is
upright. The rounding form equals atan2(sin d, cos d) and is d itself, bit for bit, on
(-pi, pi), so near the target a wrapped cost is the plain one exactly, and its derivatives are
the plain ones at every d (round is piecewise constant: JAX differentiates it to 0). The cost is
2 pi-periodic in each wrapped coordinate and smooth except where |d| = pi (an odd multiple of
pi): there it is continuous but its gradient flips sign (+Q_ii pi to -Q_ii pi across the
ridge), and JAX returns the one-sided derivative of the branch round picks (half to even).

The paper's heuristic terminal cost is ``quadratic_terminal_cost(S, x_target)``. The costs are
small frozen callables, so their weights stay inspectable (``cost.Q``, ``cost.x_target``), and
JAX pytrees: the solver passes their arrays as data, so changing a weight or the target does
not recompile. They declare their sizes (``state_dim``; ``control_dim`` for the running cost),
and a :class:`~freehorizon.Problem` refuses a cost sized for another n or m: a 2x2 R with
``control_dim=1`` would broadcast u [1] against u_target [2] and price u = 1 as two inputs.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from freehorizon._checks import as_vector, weight_matrix  # noqa: F401 - weight_matrix is part of costs' API

TWO_PI = 2.0 * np.pi


def wrap_angle(d):
    """d - 2 pi round(d / (2 pi)): d reduced to [-pi, pi] (= atan2(sin d, cos d)); exactly d on (-pi, pi).

    NumPy in, NumPy out; JAX-traceable, with derivative 1 everywhere (round's derivative is 0).
    A non-finite d is returned as it is, so a diverged rollout still costs inf (not NaN).
    """
    if isinstance(d, (np.ndarray, np.generic, float, int)):
        with np.errstate(invalid="ignore"):  # inf - inf in the branch np.where drops
            return np.where(np.isfinite(d), d - TWO_PI * np.round(d / TWO_PI), d)
    return jnp.where(jnp.isfinite(d), d - TWO_PI * jnp.round(d / TWO_PI), d)


def state_error(x, x_target, wrap: tuple[int, ...] = ()):
    """e = x - x_target [n] with the entries at the indices ``wrap`` reduced by :func:`wrap_angle`.

    ``wrap = ()`` is the plain difference (the same operations, so the same compiled program).
    """
    e = x - x_target
    if not wrap:
        return e
    xp = np if isinstance(e, np.ndarray) else jnp
    mask = np.zeros(np.shape(e)[-1], dtype=bool)
    mask[list(wrap)] = True
    return xp.where(mask, wrap_angle(e), e)


def check_wrap(wrap, n: int) -> tuple[int, ...]:
    """``wrap`` as a sorted tuple of distinct state indices in [0, n) (the angles whose error wraps)."""
    if isinstance(wrap, (int, np.integer)) and not isinstance(wrap, bool):
        raise TypeError(f"`wrap` must be a tuple of state indices, e.g. wrap=({int(wrap)},); got the int {wrap!r}.")
    try:
        items = tuple(wrap)
    except TypeError as exc:
        raise TypeError(f"`wrap` must be a tuple of state indices, e.g. wrap=(2,); got {wrap!r}") from exc
    if not all(isinstance(i, (int, np.integer)) and not isinstance(i, (bool, np.bool_)) for i in items):
        raise TypeError(f"`wrap` must hold integer state indices; got {wrap!r}")
    out = tuple(sorted(int(i) for i in items))
    if len(set(out)) != len(out):
        raise ValueError(f"`wrap` must not repeat an index; got {wrap!r}")
    if out and not (0 <= out[0] and out[-1] < n):
        raise ValueError(f"`wrap` indices must lie in [0, {n}) (the state has n = {n} entries); got {wrap!r}")
    return out


_STATIC = {"static": True}  # a field that is part of the program's structure (a pytree's metadata), not data


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class QuadraticRunningCost:
    """c(x, u) = 0.5 e(x)'Q e(x) + 0.5 w'Rw, e = :func:`state_error` (x, x_target, wrap), w = u - u_target."""

    Q: np.ndarray
    R: np.ndarray
    x_target: np.ndarray
    u_target: np.ndarray
    wrap: tuple[int, ...] = dataclasses.field(default=(), metadata=_STATIC)

    @property
    def state_dim(self) -> int:
        """n: the size of Q and x_target (a :class:`~freehorizon.Problem` checks it against x0)."""
        return int(np.shape(self.Q)[0])

    @property
    def control_dim(self) -> int:
        """m: the size of R and u_target (checked against ``control_dim``: u [1] would broadcast)."""
        return int(np.shape(self.R)[0])

    def __call__(self, x, u):
        e = state_error(x, self.x_target, self.wrap)
        w = u - self.u_target
        return 0.5 * e @ (self.Q @ e) + 0.5 * w @ (self.R @ w)

    def derivatives(self, x, u):
        """(cx [n], cu [m], cxx [n, n], cuu [m, m], cux [m, n]) at one (x, u), in closed form:
        Qs e, Rs w, Qs, Rs, 0 with Qs, Rs the symmetric parts (Q itself for the symmetric Q the
        constructor checks; a wrapped error has de/dx = I, module docstring). The solver uses
        them in place of autodiff: XLA's CPU runtime runs autodiff's small matrix products as a
        kernel each, these as a few fused elementwise loops."""
        e = state_error(x, self.x_target, self.wrap)
        w = u - self.u_target
        Qs, Rs = _sym(self.Q), _sym(self.R)
        return _mv(Qs, e), _mv(Rs, w), Qs, Rs, jnp.zeros((w.shape[0], e.shape[0]), e.dtype)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class QuadraticTerminalCost:
    """phi(x) = 0.5 e(x)'S e(x), e = :func:`state_error` (x, x_target, wrap)."""

    S: np.ndarray
    x_target: np.ndarray
    wrap: tuple[int, ...] = dataclasses.field(default=(), metadata=_STATIC)

    @property
    def state_dim(self) -> int:
        """n: the size of S and x_target (checked against x0)."""
        return int(np.shape(self.S)[0])

    def __call__(self, x):
        e = state_error(x, self.x_target, self.wrap)
        return 0.5 * e @ (self.S @ e)

    def derivatives(self, x):
        """(px [n], pxx [n, n]) at x in closed form: Se, S (see
        :meth:`QuadraticRunningCost.derivatives`)."""
        e = state_error(x, self.x_target, self.wrap)
        Ss = _sym(self.S)
        return _mv(Ss, e), Ss


def _mv(A, x):
    """A @ x as a broadcast product and a sum: XLA's CPU backend fuses it with its neighbours."""
    return jnp.sum(A * x[None, :], axis=1)


def _sym(A):
    """0.5 (A + A'): A itself, bit for bit, when A is symmetric."""
    return 0.5 * (A + A.T)


def zero_terminal_cost(x):
    """phi(x) = 0: the paper's long-horizon reference has no terminal cost.

    One module-level function, so every problem that uses it shares one compiled program.
    """
    return jnp.zeros((), dtype=x.dtype)


def quadratic_running_cost(Q, R, x_target, u_target=None, *, wrap=()) -> QuadraticRunningCost:
    """c(x, u) = 0.5 e'Qe + 0.5 w'Rw with e = x - x_target, w = u - u_target.

    Q must be symmetric PSD, R symmetric positive definite (so that iLQR's Quu is invertible).
    ``wrap``: indices of angles whose error is reduced to [-pi, pi] (module docstring), e.g.
    ``wrap=(2,)`` for the cart-pole's pole angle; part of the compiled program's structure.
    """
    x_target = as_vector(x_target, "x_target")
    Q = weight_matrix(Q, "Q", x_target.shape[0])
    R = weight_matrix(R, "R", definite=True)
    u_target = np.zeros(R.shape[0]) if u_target is None else as_vector(u_target, "u_target", size=R.shape[0])
    wrap = check_wrap(wrap, x_target.shape[0])
    return QuadraticRunningCost(jnp.asarray(Q), jnp.asarray(R), jnp.asarray(x_target), jnp.asarray(u_target), wrap)


def quadratic_terminal_cost(S, x_target, *, wrap=()) -> QuadraticTerminalCost:
    """phi(x) = 0.5 e'Se with e = x - x_target (angles at ``wrap`` wrapped to [-pi, pi]); S symmetric PSD."""
    x_target = as_vector(x_target, "x_target")
    S = weight_matrix(S, "S", x_target.shape[0])
    wrap = check_wrap(wrap, x_target.shape[0])
    return QuadraticTerminalCost(jnp.asarray(S), jnp.asarray(x_target), wrap)
