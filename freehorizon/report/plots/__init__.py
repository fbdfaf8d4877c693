"""Figures as free functions over result data, one module per area.

    car     the car experiment: J_T and phi(x_T) against T, the path     (experiments.car)
    mpc     Table II / Fig. 4 and the disturbance experiment             (experiments.mpc, .disturbance)
    theory  LQR-terminal sweeps, M -> 0, the discount's region           (experiments.theory)
    mujoco  the fish / swimmer sweep: J_T and phi(x_T) against T         (experiments.mujoco)
    limits  T* and J^M of the car against an actuator limit              (experiments.limits)
    maps    value maps: T*, J^M, status, region of attraction            (batch.first_hitting_times)

Every figure function takes the data first and ``path`` after it; it returns the matplotlib
Figure, and when ``path`` is given it saves the figure there and closes it (so a long run does not
accumulate open figures). matplotlib is imported by :func:`_pyplot` on the first figure, with the
non-interactive Agg backend, so the library never depends on a display or on plotting.
"""

from __future__ import annotations

import functools


@functools.cache
def _pyplot():
    """matplotlib.pyplot with the Agg backend, set once on the first call."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, path, *, dpi: int = 120, **savefig):
    """Save ``fig`` to ``path`` and close it (when ``path`` is given); return ``fig``."""
    if path is not None:
        fig.savefig(path, dpi=dpi, **savefig)
        _pyplot().close(fig)
    return fig
