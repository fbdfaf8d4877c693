"""freehorizon.report: the one serializer and the figures (smoke: each writes a PNG from result-shaped data)."""

from __future__ import annotations

import dataclasses
import enum
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from freehorizon.report.plots import car as car_plots
from freehorizon.report.plots import mujoco as mujoco_plots
from freehorizon.report.serialize import to_jsonable


class Colour(enum.Enum):
    RED = "red"


@dataclasses.dataclass(frozen=True)
class Row:
    T: int
    status: Colour
    x: np.ndarray


@dataclasses.dataclass(frozen=True)
class Chosen:
    kept: int
    dropped: object

    def as_dict(self) -> dict:
        return {"kept": self.kept}


def test_to_jsonable_rules():
    value = {
        1: Row(np.int64(3), Colour.RED, np.array([1.0, np.inf])),
        "t": (np.float64(0.5), np.bool_(True), None, "s", Path("a/b")),
        "chosen": Chosen(2, object()),
    }
    out = to_jsonable(value)
    assert out == {
        "1": {"T": 3, "status": "RED", "x": [1.0, None]},
        "t": [0.5, True, None, "s", "a/b"],
        "chosen": {"kept": 2},
    }
    assert type(out["1"]["T"]) is int and type(out["t"][1]) is bool
    json.dumps(out, allow_nan=False)  # strict JSON


def test_to_jsonable_refuses_what_it_cannot_write():
    with pytest.raises(TypeError, match="object"):
        to_jsonable(object())


def _rows(Ts):
    return [SimpleNamespace(T=T, J_T=100.0 / T, phi_T=10.0 / T**2) for T in Ts]


def test_car_figures_write_pngs(tmp_path):
    xs = np.column_stack([np.linspace(0, 10, 20), np.linspace(-6, 5, 20), np.zeros(20), np.zeros(20)])
    car_plots.cost_vs_T(_rows(range(1, 30)), _rows(range(10, 30, 10)), 5.0, tmp_path / "cost.png")
    car_plots.terminal_cost_vs_T(_rows(range(1, 30)), [], 0.1, tmp_path / "phi.png")
    car_plots.car_path(xs, None, tmp_path / "path.png")
    assert all((tmp_path / f).stat().st_size > 0 for f in ("cost.png", "phi.png", "path.png"))


def test_mujoco_sweep_figure_reads_the_json_form(tmp_path):
    result = {"name": "fish-case1", "dt": 0.02, "M": 0.1, "T_star": 20,
              "grid": [vars(r) for r in _rows((10, 20))], "exact": []}
    mujoco_plots.plot_sweep(result, tmp_path / "sweep.png")
    assert (tmp_path / "sweep.png").stat().st_size > 0
