"""Quadratic costs of a MuJoCo state: point terms, state terms and a control term.

A :class:`QuadraticCost` is a sum of

    PointTerm   0.5 (p(x) - p_target)' W (p(x) - p_target)   p = world position of a named body,
                                                              site or geom
    StateTerm   0.5 (x (-) x_target)' W (x (-) x_target)     in tangent coordinates
    controls    0.5 (u - u_target)' R (u - u_target)         (running cost only)

:class:`CompiledCost` binds one to a model (names resolved to ids once, arrays float64) and
evaluates it three ways: ``values`` (stage costs [T] from a recorded rollout, vectorized),
``value`` (one state) and ``quadratic`` (the Gauss-Newton model cx, cxx = J' W J, cu, cuu with
J = mj_jacBody/Site/Geom for points and the identity for state terms: exact for hinges and
slides, first-order for a quaternion).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from freehorizon._checks import as_vector, weight_matrix
from freehorizon.systems.mujoco.model import mujoco
from freehorizon.systems.mujoco.tangent import difference

POINT_KINDS = ("body", "site", "geom")


@dataclasses.dataclass(frozen=True)
class PointTerm:
    """0.5 (p - target)' W (p - target), p the world position of body/site/geom ``name``."""

    kind: str
    name: str
    target: np.ndarray
    W: np.ndarray

    def __post_init__(self):
        if self.kind not in POINT_KINDS:
            raise ValueError(f"`kind` must be one of {POINT_KINDS}; got {self.kind!r}")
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


class Point(NamedTuple):
    """A PointTerm bound to a model: the object's kind, its id, target [3] and W [3, 3]."""

    kind: str
    id: int
    target: np.ndarray
    W: np.ndarray


def position_array(data, kind: str) -> np.ndarray:
    """The array of ``data`` holding the world positions of objects of ``kind`` (a view)."""
    return {"body": data.xpos, "site": data.site_xpos, "geom": data.geom_xpos}[kind]


_JACOBIAN = {"body": "mj_jacBody", "site": "mj_jacSite", "geom": "mj_jacGeom"}


class CompiledCost:
    """A QuadraticCost bound to a model: ids resolved by name once, arrays in float64.

    ``points`` (:class:`Point`) and ``states`` ((x_target, W)) are the terms; ``R`` [m, m]
    (None: no control term) and ``u_target`` [m] the control term.
    """

    def __init__(self, model, cost: QuadraticCost, name: str, *, running: bool):
        if not isinstance(cost, QuadraticCost):
            raise TypeError(f"`{name}` must be a QuadraticCost; got {type(cost).__name__}")
        nq, nv, na, nu = model.nq, model.nv, model.na, model.nu
        n = 2 * nv + na
        objects = {"body": mujoco.mjtObj.mjOBJ_BODY, "site": mujoco.mjtObj.mjOBJ_SITE, "geom": mujoco.mjtObj.mjOBJ_GEOM}
        self.points: list[Point] = []
        self.states: list[tuple[np.ndarray, np.ndarray]] = []
        for term in cost.terms:
            if isinstance(term, PointTerm):
                i = mujoco.mj_name2id(model, objects[term.kind], term.name)
                if i < 0:
                    raise ValueError(f"`{name}`: the model has no {term.kind} named {term.name!r}")
                self.points.append(Point(term.kind, i, term.target, term.W))
            elif isinstance(term, StateTerm):
                x_t = as_vector(term.x_target, f"{name}.x_target", size=nq + nv + na)
                self.states.append((x_t, weight_matrix(term.W, f"{name}.W", n)))
            else:
                raise TypeError(f"`{name}.terms` must hold PointTerm or StateTerm; got {type(term).__name__}")
        if cost.R is not None and not running:
            raise ValueError(f"`{name}`: a terminal cost has no control term; set R=None")
        self.R = None if cost.R is None else weight_matrix(cost.R, f"{name}.R", nu)
        self.u_target = np.zeros(nu) if cost.u_target is None else as_vector(cost.u_target, f"{name}.u_target", size=nu)
        self.n, self.nv, self.nu = n, nv, nu

    def values(self, model, xs, us, points) -> np.ndarray:
        """Stage costs [T] from states xs [T, nx], controls us [T, m], point positions [T, 3] each."""
        total = np.zeros(xs.shape[0])
        for point, p in zip(self.points, points):
            e = p - point.target
            total += 0.5 * np.einsum("ti,ij,tj->t", e, point.W, e)
        for x_t, W in self.states:
            e = np.stack([difference(model, x_t, x) for x in xs])
            total += 0.5 * np.einsum("ti,ij,tj->t", e, W, e)
        if self.R is not None:
            w = us - self.u_target
            total += 0.5 * np.einsum("ti,ij,tj->t", w, self.R, w)
        return total

    def value(self, model, data, x, u) -> float:
        """The cost at x (and u), with the kinematics of x already in ``data``."""
        total = 0.0
        for point in self.points:
            e = position_array(data, point.kind)[point.id] - point.target
            total += 0.5 * e @ point.W @ e
        for x_t, W in self.states:
            e = difference(model, x_t, x)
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
        for point in self.points:
            e = position_array(data, point.kind)[point.id] - point.target
            getattr(mujoco, _JACOBIAN[point.kind])(model, data, jacp, None, point.id)
            WJ = point.W @ jacp
            cx[:nv] += jacp.T @ (point.W @ e)
            cxx[:nv, :nv] += jacp.T @ WJ
        for x_t, W in self.states:
            e = difference(model, x_t, x)
            cx += W @ e
            cxx += W
        if self.R is None:
            return cx, cxx, np.zeros(self.nu), np.zeros((self.nu, self.nu))
        return cx, cxx, self.R @ (u - self.u_target), self.R
