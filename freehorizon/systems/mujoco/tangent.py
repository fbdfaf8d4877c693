"""The tangent space of a MuJoCo state and the control squash, each defined once.

    x = (qpos [nq], qvel [nv], act [na])                         a state, nx = nq + nv + na
    x (-) x_ref = (mj_differentiatePos(qpos_ref -> qpos), qvel - qvel_ref, act - act_ref)
    x (+) dx    = (mj_integratePos(qpos, dq), qvel + dv, act + da)      tangent, n = 2 nv + na
    sigma(u)    = mid + half tanh((u - mid) / half)   on ctrl-limited actuators (range mid +- half),
                  u                                   on the others

The slow single-state paths (:class:`MujocoSystem`'s ``difference``, the costs) and the
backend's hot loop call the same functions: :func:`difference_into` and
:meth:`Squash.apply_into` write into buffers the caller owns, so the hot loop allocates nothing
per stage. sigma is smooth, so f has no kink at the ctrl limits (with MuJoCo's own clamping,
iLQR's linear model jumps there and its steps stall).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from freehorizon.systems.mujoco.model import mujoco


def difference_into(dx: np.ndarray, model, x_ref: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Write x (-) x_ref [2 nv + na] into ``dx`` (no allocation) and return it."""
    nq, nv = model.nq, model.nv
    mujoco.mj_differentiatePos(model, dx[:nv], 1.0, x_ref[:nq], x[:nq])
    np.subtract(x[nq:], x_ref[nq:], out=dx[nv:])
    return dx


def difference(model, x_ref: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x (-) x_ref [2 nv + na], a new array."""
    return difference_into(np.empty(2 * model.nv + model.na), model, x_ref, x)


def integrate(model, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """x (+) dx [nq + nv + na], a new array."""
    nq, nv = model.nq, model.nv
    q = np.array(x[:nq], dtype=np.float64)
    mujoco.mj_integratePos(model, q, np.asarray(dx[:nv], dtype=np.float64), 1.0)
    return np.concatenate([q, x[nq:] + dx[nv:]])


@dataclasses.dataclass(frozen=True, eq=False)
class Squash:
    """ctrl = sigma(u) (module docstring) and its diagonal slope, per actuator.

    limited [m]: which actuators are squashed; mid, half [m]: their ctrl range mid +- half
    (0 and 1 on the others). :meth:`of` builds it from a model.
    """

    limited: np.ndarray
    mid: np.ndarray
    half: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "_free", ~np.asarray(self.limited, dtype=bool))  # the identity's actuators

    @classmethod
    def of(cls, model, *, enabled: bool = True) -> "Squash":
        """The squash of ``model``'s ctrl-limited actuators (none when not ``enabled``)."""
        limited = np.array([bool(model.actuator_ctrllimited[i]) for i in range(model.nu)]) & bool(enabled)
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        return cls(limited, np.where(limited, 0.5 * (lo + hi), 0.0), np.where(limited, 0.5 * (hi - lo), 1.0))

    @property
    def active(self) -> bool:
        """Whether any actuator is squashed (otherwise sigma is the identity)."""
        return bool(self.limited.any())

    def apply_into(self, ctrl: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Write sigma(u) into ``ctrl`` (same shape [..., m], not ``u`` itself; no allocation)."""
        if not self.active:
            ctrl[...] = u
            return ctrl
        np.subtract(u, self.mid, out=ctrl)
        np.divide(ctrl, self.half, out=ctrl)
        np.tanh(ctrl, out=ctrl)
        np.multiply(self.half, ctrl, out=ctrl)
        np.add(self.mid, ctrl, out=ctrl)
        np.copyto(ctrl, u, where=self._free)
        return ctrl

    def apply(self, u) -> np.ndarray:
        """sigma(u) [..., m], a new array."""
        u = np.asarray(u, dtype=np.float64)
        return self.apply_into(np.empty_like(u), u)

    def slope(self, u) -> np.ndarray:
        """d sigma / du [..., m] (the Jacobian is diagonal)."""
        u = np.asarray(u, dtype=np.float64)
        if not self.active:
            return np.ones_like(u)
        return np.where(self.limited, 1.0 - np.tanh((u - self.mid) / self.half) ** 2, 1.0)
