"""dm_control's swimmer (3 or 6 links) as a MujocoSystem: the nose to dm_control's target.

    x = (qpos [links + 2], qvel [links + 2])   planar root (slide x, slide y, hinge) + links - 1 hinges
    u [links - 1] in [-1, 1]                   joint motors
    c(x, u) = 0.5 * 9 |p(x) - p*|^2 + 0.5 * 0.1 |u|^2      p = nose (x, y), p* = the target geom (x, y)
    phi(x)  = 0.5 * S |p(x) - p*|^2,  S = 2 M / r^2       M = 30, r = RADIUS = 0.05 m

The paper gives no parameters for the swimmer beyond its target: the weights copy
the fish's. The physics timestep is 0.002 s; one control step is ``substeps`` = 10 physics steps
(0.02 s) so that the seconds a swimmer needs fit in a few hundred control steps. Start: the
model's qpos0 (straight, at the origin), at rest. Initial guess: a travelling wave :func:`wave`
(period 1 s, amplitude 0.5), the same on the common prefix of every T, also in place of an
all-zero guess (:class:`InitialGuess`).
"""

from __future__ import annotations

import functools

import numpy as np

from freehorizon.systems.mujoco import InitialGuess, MujocoSystem, PointTerm, QuadraticCost, suite_model

Q_NOSE = 9.0
R_CONTROL = 0.1
M = 30.0
RADIUS = 0.05
S_NOSE = 2 * M / RADIUS**2
SUBSTEPS = 10
WAVE_PERIOD = 1.0
WAVE_AMPLITUDE = 0.5


def wave(T: int, m: int, dt: float) -> np.ndarray:
    """us [T, m]: sin(2 pi t / period - j pi / m) on joint j, a wave travelling to the tail."""
    t = np.arange(T)[:, None] * dt
    j = np.arange(m)[None, :]
    return WAVE_AMPLITUDE * np.sin(2 * np.pi * t / WAVE_PERIOD - j * np.pi / m)


def swimmer(links: int = 6, *, x0=None, M: float = M, S: float = S_NOSE, beta: float = 1.0,
            substeps: int = SUBSTEPS, threads: int | None = None, seed_padding: bool = False, squash: bool = True) -> MujocoSystem:
    """The swimmer problem; ``seed_padding`` continues the wave in a warm start's zero padding
    (``InitialGuess(pad="seed")``; default: the authors' zero padding). ``squash=False``: u is
    ctrl, kept in the ctrlrange by box limits instead of the tanh squash (name ``-box``)."""
    if links not in (3, 6):
        raise ValueError(f"`links` must be 3 or 6 (the dm_control suite's swimmers); got {links!r}")
    model = suite_model("swimmer", links)
    target = model.geom_pos[model.geom("target").id].copy()
    W = lambda w: np.diag([w, w, 0.0])  # noqa: E731 - the plane: z is not weighted
    point = lambda w: PointTerm("geom", "nose", target, W(w))  # noqa: E731
    x0 = np.concatenate([model.qpos0, np.zeros(model.nv)]) if x0 is None else x0
    dt = substeps * model.opt.timestep
    return MujocoSystem(
        model,
        x0,
        QuadraticCost((point(Q_NOSE),), R=R_CONTROL * np.eye(model.nu)),
        QuadraticCost((point(S),)),
        M=M,
        beta=beta,
        substeps=substeps,
        threads=threads,
        initial_guess=InitialGuess(functools.partial(wave, m=model.nu, dt=dt), replace_zeros=True,
                                   pad="seed" if seed_padding else "zeros"),
        squash=squash,
        name=f"swimmer{links}" + ("" if squash else "-box"),
    )
