"""What the MuJoCo parts (fish, swimmer) share: the extra they need, the checkpointed sweep step
(:func:`freehorizon.experiments.mujoco.sweep`) and its rows.
"""

from __future__ import annotations

from freehorizon.reproduce.steps import CHECKPOINT
from freehorizon.report.serialize import to_jsonable


def missing() -> str:
    """Why the MuJoCo parts cannot run here (the extra and its install command), "" when they can."""
    try:
        import dm_control  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError as exc:
        return f"{exc}; install the MuJoCo extra: pip install \"freehorizon[mujoco]\""
    return ""


def sweep_step(system_of, config, out, step: str):
    """A step computing :func:`freehorizon.experiments.mujoco.sweep` (checkpointed) and its figure."""
    def compute(staging, inner):
        from freehorizon.experiments.mujoco import SweepConfig, sweep
        from freehorizon.report.plots.mujoco import plot_sweep

        res = sweep(system_of(), config=SweepConfig(**config), out=out.path / CHECKPOINT / step, progress=inner)
        payload = {k: v for k, v in to_jsonable(res).items() if k not in ("xs", "us")}
        plot_sweep(payload, staging / "sweep.png")
        return payload, [staging / "sweep.png"]

    return compute


def sweep_name(name: str, config: dict) -> str:
    """``name`` with the settings that define a sweep's numbers (grid step, iteration budget)."""
    return f"{name} (grid {config['grid_step']}, {config['max_iter']} iterations)"


def sweep_pairs(name: str, d: dict) -> tuple[tuple[str, object], ...]:
    """(quantity, ours) of T* of both passes and J^M, for :func:`~freehorizon.reproduce.verdicts.compared`."""
    return (f"{name}: T* (grid)", d["T_grid"]), (f"{name}: T* (1-step)", d["T_star"]), (f"{name}: J^M", d["J_M"])
