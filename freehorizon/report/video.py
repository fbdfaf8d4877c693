"""Offscreen video of a MuJoCo plan: the states xs [T+1, nq+nv+na] of a Solution, as a GIF.

    frames_k = render(xs[k])  for k = 0, stride, 2 stride, ..., T     (kinematics only: mj_forward)

Rendering needs an OpenGL context: ``MUJOCO_GL=egl`` (headless, libEGL) or ``osmesa``. mujoco picks
the backend when it is first imported, so :mod:`freehorizon.systems.mujoco` sets ``MUJOCO_GL=egl``
before importing it when the variable is unset (import mujoco yourself only after, or set it); without a
working context :func:`render_plan` raises :class:`NoGLError`, whose message says what to install,
and nothing else in a run depends on it. GIFs are written with Pillow (no ffmpeg needed).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


class NoGLError(RuntimeError):
    """No OpenGL context for offscreen rendering."""


_GL_HELP = (
    "MuJoCo could not create an offscreen OpenGL context (MUJOCO_GL={gl!r}): {exc}. "
    "Install EGL (e.g. `apt-get install libegl1 libgl1`) and set MUJOCO_GL=egl, or install OSMesa "
    "(`apt-get install libosmesa6`) and set MUJOCO_GL=osmesa; or run without --video."
)


def gl_available() -> tuple[bool, str]:
    """(True, '') when an offscreen context can be made, else (False, the reason)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='.1'/></worldbody></mujoco>")
        with mujoco.Renderer(model, 8, 8) as r:
            r.update_scene(mujoco.MjData(model))
            r.render()
    except Exception as exc:  # noqa: BLE001 - the reason is reported
        return False, _GL_HELP.format(gl=os.environ.get("MUJOCO_GL"), exc=exc)
    return True, ""


def render_plan(system, xs, path, *, fps: int = 25, width: int = 320, height: int = 240,
                camera: int | str = -1, max_frames: int = 200) -> Path:
    """Write the plan ``xs`` [T+1, nx] of a MujocoSystem to ``path`` (.gif); returns the path.

    Frames are subsampled to at most ``max_frames`` and played at ``fps`` (the GIF's time runs
    at ``(T * system.dt) / (frames / fps)`` x real time; both are in the GIF's comment).
    ``camera``: a camera name or id of the model (-1: the free camera).
    """
    ok, why = gl_available()
    if not ok:
        raise NoGLError(why)
    import mujoco
    from PIL import Image

    xs = np.asarray(xs, dtype=np.float64)
    model = system.model
    if xs.ndim != 2 or xs.shape[1] != model.nq + model.nv + model.na:
        raise ValueError(f"`xs` must have shape [T+1, {model.nq + model.nv + model.na}]; got {xs.shape}")
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"`path` must end in .gif; got {path.name!r}")
    stride = max(1, int(np.ceil(len(xs) / max_frames)))
    idx = list(range(0, len(xs), stride))
    if idx[-1] != len(xs) - 1:
        idx.append(len(xs) - 1)
    data = mujoco.MjData(model)
    frames = []
    with mujoco.Renderer(model, height, width) as r:
        for k in idx:
            x = xs[k]
            data.qpos[:] = x[: model.nq]
            data.qvel[:] = x[model.nq : model.nq + model.nv]
            mujoco.mj_forward(model, data)
            r.update_scene(data, camera=camera)
            frames.append(Image.fromarray(r.render()))
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0,
                   optimize=True, comment=f"{getattr(system, 'name', '')}: {len(xs) - 1} steps of {system.dt} s".encode())
    return path
