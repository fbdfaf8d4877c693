"""The registry: every part of the report, in the report's order (``--only`` names them)."""

from __future__ import annotations

from freehorizon.reproduce import car, disturbance, fish, fish_box, limits, maps, mpc, swimmer, theory
from freehorizon.reproduce.steps import Part

PARTS: dict[str, Part] = {p.name: p for p in (
    car.PART, mpc.PART, theory.PART, fish.PART, fish_box.PART, disturbance.PART, limits.PART, swimmer.PART,
    maps.PART)}
