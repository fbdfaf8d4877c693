"""dm_control's fish with the authors' cost, as a MujocoSystem.

    x = (qpos [14], qvel [13])   free root joint (3 position + 4 quaternion) + 7 hinges; tangent n = 26
    u [5] in [-1, 1]             tail, tail_twist, fins_flap, finleft_pitch, finright_pitch
    c(x, u) = 0.5 * 9 |p(x) - p*|^2 + 0.5 * 0.1 |u|^2      p = torso position, p* = (0, 0.4, 0.2)
    phi(x)  = 0.5 * S |p(x) - p*|^2,  S = 2 M / r^2       M = 30, r = RADIUS = 0.05 m

Choice of S: with the authors' 1500 the terminal set {phi <= 30} is a ball of radius 0.2 m
about p*, and case 1 starts 0.11 m from p* (inside it: T* = 0 would be trivial). We keep M = 30
and choose S = 24000 so that Omega_M is the ball of radius 5 cm (a third of the fish's length)
about the target. The model has 5 actuators; the paper says 6 inputs (no public model has a sixth).

Cases (our reading of the paper's table of start states): (torso y, torso z, quaternion w) =
(0.5, 0.25, 1) and (-0.2, -0.1, -0.5), torso x = 0, the quaternion a rotation about the vertical
axis (w = -0.5: 240 degrees), all joints at 0, at rest. The model's contacts are disabled
(dm_control's fish has ``<flag contact="disable"/>``-equivalent disableflags), so z < 0 is water.

Initial guess: at u = 0 the fish is a stationary point of iLQR (no gravity, and the drag has
zero derivative at rest, so the gradient in u vanishes), so the guess at horizon T is the gait
:func:`gait` (sinusoidal tail and fins, period 0.4 s, amplitude 0.5, in absolute time: identical
on the common prefix of every T), also in place of an all-zero guess (:class:`InitialGuess`).
"""

from __future__ import annotations

import functools

import numpy as np

from freehorizon.systems.mujoco import InitialGuess, MujocoSystem, PointTerm, QuadraticCost, suite_model

TARGET = np.array([0.0, 0.4, 0.2])
Q_TORSO = 9.0
R_CONTROL = 0.1
M = 30.0
RADIUS = 0.05
S_TORSO = 2 * M / RADIUS**2  # 24000
CASES = {1: (0.5, 0.25, 1.0), 2: (-0.2, -0.1, -0.5)}
GAIT_PERIOD = 0.4
GAIT_AMPLITUDE = 0.5


def case_state(model, case: int) -> np.ndarray:
    """x0 of ``case``: torso (0, y, z), yaw quaternion with scalar part w, joints 0, at rest."""
    if case not in CASES:
        raise ValueError(f"`case` must be one of {sorted(CASES)}; got {case!r}")
    y, z, w = CASES[case]
    qpos = model.qpos0.copy()
    qpos[:3] = (0.0, y, z)
    qpos[3:7] = (w, 0.0, 0.0, np.sqrt(1.0 - w * w))
    return np.concatenate([qpos, np.zeros(model.nv)])


def gait(T: int, dt: float) -> np.ndarray:
    """us [T, 5] at control steps of ``dt`` s: the tail's sinusoid, the fins flapping a quarter
    period ahead of it (tail_twist and the fins' pitch at 0)."""
    t = np.arange(T) * dt
    phase = 2 * np.pi * t / GAIT_PERIOD
    us = np.zeros((T, 5))
    us[:, 0] = np.sin(phase)  # tail
    us[:, 2] = np.sin(phase + np.pi / 2)  # fins_flap
    return GAIT_AMPLITUDE * us


def fish(case: int = 1, *, x0=None, M: float = M, S: float = S_TORSO, beta: float = 1.0, substeps: int = 1,
         centered: bool = False, threads: int | None = None, terminal: bool = True,
         seed_padding: bool = False, squash: bool = True) -> MujocoSystem:
    """The fish problem; ``terminal=False`` drops phi (the paper's no-terminal-cost variant).

    The initial guess is :func:`gait` at the control step ``substeps * model.opt.timestep``, in
    place of an all-zero guess too; ``seed_padding`` also continues the gait in a warm start's
    zero padding (``InitialGuess(pad="seed")``; default: the authors' zero padding).
    ``squash=False`` passes u to the actuators as ctrl, kept in their ctrlrange by box limits
    (the box-constrained iLQR) instead of the tanh squash; the name gains ``-box``.
    """
    model = suite_model("fish")
    model.geom_pos[model.geom("target").id] = TARGET  # show the target where the cost puts it
    x0 = case_state(model, case) if x0 is None else x0
    point = lambda w: PointTerm("body", "torso", TARGET, w * np.eye(3))  # noqa: E731
    dt = substeps * model.opt.timestep
    return MujocoSystem(
        model,
        x0,
        QuadraticCost((point(Q_TORSO),), R=R_CONTROL * np.eye(model.nu)),
        QuadraticCost((point(S if terminal else 0.0),)),
        M=M,
        beta=beta,
        substeps=substeps,
        centered=centered,
        threads=threads,
        initial_guess=InitialGuess(functools.partial(gait, dt=dt), replace_zeros=True,
                                   pad="seed" if seed_padding else "zeros"),
        squash=squash,
        name=f"fish-case{case}" + ("" if squash else "-box"),
    )
