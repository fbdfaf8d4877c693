"""The edge between results and files: serialization, figures and video.

- :mod:`freehorizon.report.serialize`: ``to_jsonable``, the one serializer (enums by ``.name``).
- :mod:`freehorizon.report.plots`: figures as free functions over result data, one module per
  area (``car``, ``mpc``, ``theory``, ``mujoco``); matplotlib is imported inside them.
- :mod:`freehorizon.report.video`: an offscreen GIF of a MuJoCo plan (needs OpenGL).

Nothing below :mod:`freehorizon.report` imports it: the solver and the experiments return data,
and this package turns that data into files.
"""

from freehorizon.report.serialize import to_jsonable

__all__ = ["to_jsonable"]
