"""Initial guesses for the restart horizons of a search: the starts a :class:`Rule` tries.

iLQR is a local method: the FH-OCP optimum it returns at horizon T depends on the controls it
starts from. A :class:`~freehorizon.horizon.Rule` lists the starts tried at each restart
horizon (T = T_min and multiples of ``restart_every``; every horizon under ``warm="cold"``);
the solve with the lowest J_T is kept (:mod:`freehorizon.horizon.rule`). A start is a small
frozen value with a ``label`` (written in each :class:`HorizonRow` as ``start``) and

    controls(system, T, context) -> us [T, m], or None for the system's cold start

``context`` gives what a start may need from the search: the reference plan
(:meth:`StartContext.reference`), computed once per search and only when a start asks for it.

    ZeroStart()                  the system's cold start (zero controls; a MuJoCo system's seed)
    ReferenceStart(T_ref=500)    the infinite-horizon reference plan (phi = 0) cut to T
    ConstantStart(u, steps)      u [m] for the first ``steps`` stages, zeros after (a hard steer)
    RandomStart(scale, seed)     seeded Gaussian controls, scale [m] per input, the same for every T prefix

Every start is deterministic: a Rule with the same starts defines the same T*.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import numpy as np

from freehorizon._checks import as_vector, check_int
from freehorizon.horizon.reference import has_reference, reference_solve
from freehorizon.ilqr import Options, Solution


class StartContext:
    """What a start may ask of the search it runs in: the system and the reference plan.

    ``reference`` is the long-horizon reference Solution (phi = 0) when the caller passed one;
    otherwise :meth:`reference` solves it once (``reference_solve(system, T_ref)``) and keeps it.
    """

    def __init__(self, system, options: Options, reference: Solution | None = None):
        self.system = system
        self.options = options
        self._references: dict[int, Solution] = {}
        if reference is not None:
            self._references[reference.T] = reference

    def reference(self, T_ref: int) -> Solution | None:
        """The reference plan of horizon ``T_ref`` (or a longer one already at hand); None when
        none was given and the system has none (:func:`~freehorizon.horizon.reference.has_reference`)."""
        longer = [T for T in self._references if T >= T_ref]
        if longer:
            return self._references[min(longer)]
        if not has_reference(self.system):
            return None
        ref = reference_solve(self.system, T_ref, options=self.options)
        self._references[T_ref] = ref
        return ref

    @property
    def references(self) -> tuple[Solution, ...]:
        """Every reference plan at hand (given or computed)."""
        return tuple(self._references.values())


@runtime_checkable
class Start(Protocol):
    label: str

    def controls(self, system, T: int, context: StartContext) -> np.ndarray | None: ...


@dataclasses.dataclass(frozen=True)
class ZeroStart:
    """The system's cold start: ``us_init=None`` (zero controls; a MuJoCo system's seed).

    Attributes:
      label: the name of the start in a search's rows (``HorizonRow.start``).
    """

    label: str = "cold"

    def controls(self, system, T: int, context: StartContext) -> None:
        return None


@dataclasses.dataclass(frozen=True)
class ReferenceStart:
    """The reference plan (FH-OCP with phi = 0 at horizon ``T_ref``, from zero controls) cut to T.

    For T <= T_ref the first T controls of the reference; a longer T pads with zeros. It needs a
    system whose reference can be solved (:func:`freehorizon.horizon.reference_problem`: a JAX
    Problem) or a reference passed to the search (``first_hitting_time(..., reference=...)``);
    without either (a MuJoCo system) it gives the cold start, which the search does not solve twice.

    Attributes:
      T_ref: the reference's horizon, in control steps (an integer >= 1).
      label: the name of the start in a search's rows (``HorizonRow.start``).
    """

    T_ref: int = 500
    label: str = "reference"

    def __post_init__(self):
        object.__setattr__(self, "T_ref", check_int(self.T_ref, "T_ref"))

    def controls(self, system, T: int, context: StartContext) -> np.ndarray | None:
        ref = context.reference(self.T_ref)
        if ref is None or not np.isfinite(ref.us).all():  # no reference, or one that failed (NaN): the cold start
            return None
        us = ref.us
        out = np.zeros((T, us.shape[1]))
        n = min(T, us.shape[0])
        out[:n] = us[:n]
        return out


@dataclasses.dataclass(frozen=True)
class ConstantStart:
    """``u`` [m] held for the first ``steps`` stages, zero controls after.

    A hard steer in one direction, forward or reverse, for the car: ``ConstantStart((1.0, 0.5), 10)``.

    Attributes:
      u: the control held, [m] in the system's control units.
      steps: how many stages hold it, in control steps (an integer >= 1).
      label: the name of the start in a search's rows; empty: ``constant(u)xsteps``.
    """

    u: tuple[float, ...]
    steps: int = 10
    label: str = ""

    def __post_init__(self):
        object.__setattr__(self, "u", tuple(float(v) for v in as_vector(self.u, "u")))
        object.__setattr__(self, "steps", check_int(self.steps, "steps"))
        if not self.label:
            object.__setattr__(self, "label", "constant(" + ",".join(f"{v:g}" for v in self.u) + f")x{self.steps}")

    def controls(self, system, T: int, context: StartContext) -> np.ndarray:
        if len(self.u) != system.control_dim:
            raise ValueError(f"`u` of {self.label} must have length control_dim = {system.control_dim}; "
                             f"got {len(self.u)}.")
        out = np.zeros((T, system.control_dim))
        out[: min(T, self.steps)] = self.u
        return out


@dataclasses.dataclass(frozen=True)
class RandomStart:
    """Gaussian controls with standard deviation ``scale`` [m] (or one number for every input).

    Drawn from ``numpy.random.default_rng(seed)`` as one sequence of stages, so horizon T gets the
    first T rows of the same draw: deterministic, and consistent across horizons.

    Attributes:
      scale: the standard deviation of each control, [m] in the system's control units (or one
        number for every input).
      seed: the seed of the draw (an integer >= 0).
      label: the name of the start in a search's rows; empty: ``random(seed=...)``.
    """

    scale: tuple[float, ...] | float = 0.1
    seed: int = 0
    label: str = ""

    def __post_init__(self):
        scale = np.atleast_1d(np.asarray(self.scale, dtype=np.float64))
        object.__setattr__(self, "scale", tuple(float(v) for v in as_vector(scale, "scale")))
        object.__setattr__(self, "seed", check_int(self.seed, "seed", min=0))
        if not self.label:
            object.__setattr__(self, "label", f"random(seed={self.seed})")

    def controls(self, system, T: int, context: StartContext) -> np.ndarray:
        m = system.control_dim
        scale = np.broadcast_to(np.asarray(self.scale), (m,)) if len(self.scale) in (1, m) else None
        if scale is None:
            raise ValueError(f"`scale` of {self.label} must have length 1 or control_dim = {m}; got {len(self.scale)}.")
        z = np.random.default_rng(self.seed).standard_normal((T, m))
        return z * scale


def corner_starts(u_max, steps: int = 10) -> tuple[ConstantStart, ...]:
    """The 2^m hard starts ``ConstantStart(s * u_max, steps)`` for every sign pattern s in {-1, 1}^m.

    For the car (u = [a, delta]): full acceleration or braking, each with a hard steer left or right.
    """
    u_max = as_vector(u_max, "u_max")
    m = u_max.shape[0]
    signs = [np.array([1.0 if (i >> j) & 1 == 0 else -1.0 for j in range(m)]) for i in range(2**m)]
    return tuple(ConstantStart(tuple(s * u_max), steps) for s in signs)
