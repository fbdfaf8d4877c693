"""MuJoCo models: an ``MjModel`` from a file, an MJCF string or a dm_control suite domain.

mujoco picks its OpenGL backend when it is first imported, so this module (imported before any
other part of the package touches mujoco) sets ``MUJOCO_GL=egl`` (headless) unless the user chose
one: rendering (:mod:`freehorizon.report.video`) then works without a display, and dm_control does not
warn about a missing GLFW display.
"""

from __future__ import annotations

import importlib
import os

os.environ.setdefault("MUJOCO_GL", "egl")

try:  # keep the error for a clear failure at construction, not at import
    import mujoco
except ImportError as _exc:  # pragma: no cover - mujoco is a dependency
    mujoco = None
    _MUJOCO_IMPORT_ERROR = _exc


def require_mujoco(what: str) -> None:
    """Raise an ImportError naming ``what`` when mujoco is not installed."""
    if mujoco is None:  # pragma: no cover
        raise ImportError(f"{what} needs `mujoco`: {_MUJOCO_IMPORT_ERROR}")


def load_model(source: str, *, assets: dict | None = None) -> "mujoco.MjModel":
    """An MjModel from a file path (``.xml`` / ``.mjb``) or an MJCF string."""
    require_mujoco("freehorizon's MuJoCo systems")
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
    require_mujoco("freehorizon's MuJoCo systems")
    try:
        module = importlib.import_module(f"dm_control.suite.{domain}")
    except ImportError as exc:
        raise ValueError(f"`domain`: no dm_control suite domain {domain!r} ({exc})") from exc
    xml, assets = module.get_model_and_assets(*args)
    return mujoco.MjModel.from_xml_string(xml, assets)
