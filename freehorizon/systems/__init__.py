"""The system registry: every benchmark system by name.

``make(name, **kwargs)`` builds a :class:`freehorizon.problem.System` (a JAX
:class:`~freehorizon.Problem`, or a MuJoCo system for fish and swimmer); ``names()`` lists what
is registered. Each entry of the table below is a factory taking the system's keyword options
and returning it; ``register(name, factory)`` adds one. The contract test in
tests/test_registry.py runs over all of them. The MuJoCo systems are imported when first made,
so listing names or making a JAX system does not load MuJoCo.
"""

from __future__ import annotations

import functools
import importlib
from typing import Callable

from freehorizon.problem import System
from freehorizon.systems import car, cartpole, pendulum, unicycle


def _mujoco(module: str, *args) -> Callable[..., System]:
    """The factory ``freehorizon.systems.<module>.<module>(*args, **kwargs)``, imported on first call."""

    def factory(**kwargs) -> System:
        return getattr(importlib.import_module(f"freehorizon.systems.{module}"), module)(*args, **kwargs)

    return factory


_BUILTIN: dict[str, Callable[..., System]] = {
    "car-case1": functools.partial(car.car, 1),
    "car-case2": functools.partial(car.car, 2),
    "pendulum": functools.partial(pendulum.pendulum, "down"),
    "pendulum-75deg": functools.partial(pendulum.pendulum, "75deg"),
    "cartpole": cartpole.cartpole,
    "unicycle": unicycle.unicycle,
    "fish-case1": _mujoco("fish", 1),
    "fish-case2": _mujoco("fish", 2),
    "swimmer3": _mujoco("swimmer", 3),
    "swimmer6": _mujoco("swimmer", 6),
}

_REGISTRY: dict[str, Callable[..., System]] = dict(_BUILTIN)


def register(name: str, factory: Callable[..., System]) -> None:
    """Add ``factory`` (keyword options -> System) under ``name``; a name is registered once."""
    if name in _REGISTRY:
        raise ValueError(f"system {name!r} is already registered")
    _REGISTRY[name] = factory


def names() -> list[str]:
    return sorted(_REGISTRY)


def make(name: str, **kwargs) -> System:
    if name not in _REGISTRY:
        raise ValueError(f"unknown system {name!r}; registered: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](**kwargs)
