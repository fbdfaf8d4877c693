"""The system registry: every benchmark problem by name.

``make(name, **kwargs)`` builds a :class:`freehorizon.Problem`; ``names()`` lists what is
registered. Each entry is a factory taking keyword options (e.g. ``case``) and returning a
Problem; the contract test in tests/test_registry.py runs over all of them.
"""

from __future__ import annotations

from typing import Callable

from freehorizon.problem import Problem

_REGISTRY: dict[str, Callable[..., Problem]] = {}


def register(name: str, factory: Callable[..., Problem]) -> None:
    if name in _REGISTRY:
        raise ValueError(f"system {name!r} is already registered")
    _REGISTRY[name] = factory


def names() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def make(name: str, **kwargs) -> Problem:
    _load_builtin()
    if name not in _REGISTRY:
        raise ValueError(f"unknown system {name!r}; registered: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](**kwargs)


_LOADED = False


def _load_builtin() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    from freehorizon.systems import car

    register("car-case1", lambda **kw: car.car(1, **kw))
    register("car-case2", lambda **kw: car.car(2, **kw))
    from freehorizon.systems import cartpole, pendulum

    register("pendulum", lambda **kw: pendulum.pendulum("down", **kw))
    register("pendulum-75deg", lambda **kw: pendulum.pendulum("75deg", **kw))
    register("cartpole", lambda **kw: cartpole.cartpole(**kw))
    from freehorizon.systems import unicycle; register("unicycle", unicycle.unicycle)  # noqa: E702
    from freehorizon.systems import fish as _f, swimmer as _s; [register(f"fish-case{c}", lambda c=c, **kw: _f.fish(c, **kw)) for c in (1, 2)]; [register(f"swimmer{n}", lambda n=n, **kw: _s.swimmer(n, **kw)) for n in (3, 6)]  # noqa: E501,E702
