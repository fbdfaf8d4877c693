"""The command line of control limits: `solve car --accel-max/--steer-max`, `experiment limits`.

Bad flags and folders of other limits are refused before any work (``ilqr.compile_count()``
does not move, no folder appears); the flags reach the library call 1:1; a small real run of
``experiment limits`` writes its three files, and every plan in them keeps to its limit.
"""

from __future__ import annotations

import csv
import json
import math

import pytest
import typer
from typer.testing import CliRunner

from freehorizon import ilqr
from freehorizon.cli import app
from freehorizon.commands._common import RESULT, STARTED, open_results
from freehorizon.experiments import car as car_experiment
from freehorizon.experiments import limits as limits_experiment
from freehorizon.systems.car import M


def _invoke(args, **kwargs):
    return CliRunner().invoke(app, ["--no-cache", *args], **kwargs)


def _assert_one_line_error(r, *names):
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for name in names:
        assert name in lines[0], lines[0]
    assert "Traceback" not in r.output and r.stdout == ""


def test_the_commands_and_flags_are_registered():
    root = typer.main.get_command(app)
    assert "limits" in root.commands["experiment"].commands
    car_flags = {opt for p in root.commands["solve"].commands["car"].params for opt in p.opts}
    assert {"--accel-max", "--steer-max"} <= car_flags
    limit_flags = {opt for p in root.commands["experiment"].commands["limits"].params for opt in p.opts}
    assert {"--case", "--input", "--limits", "--t-max", "--out", "--force", "--json"} <= limit_flags


BAD = [
    (["solve", "car", "--steer-max", "0"], "`--steer-max`"),
    (["solve", "car", "--steer-max", "-0.1"], "`--steer-max`"),
    (["solve", "car", "--steer-max", str(math.pi / 2)], "`--steer-max`"),  # tan(delta) turns at pi/2
    (["solve", "car", "--steer-max", "nan"], "`--steer-max`"),
    (["solve", "car", "--accel-max", "0"], "`--accel-max`"),
    (["solve", "car", "--accel-max", "inf"], "`--accel-max`"),
    (["solve", "car", "--accel-max", "nan"], "`--accel-max`"),
    (["experiment", "limits", "--case", "3"], "`--case`"),
    (["experiment", "limits", "--input", "brake"], "`--input`"),
    (["experiment", "limits", "--limits", "0.05,0"], "`--limits`"),
    (["experiment", "limits", "--limits", "0.05,nan"], "`--limits`"),
    (["experiment", "limits", "--limits", "0.05,x"], "`--limits`"),
    (["experiment", "limits", "--limits", ","], "`--limits`"),
    (["experiment", "limits", "--limits", "2"], "`--limits`"),  # steering: below pi/2
    (["experiment", "limits", "--input", "accel", "--limits", "inf"], "`--limits`"),
    (["experiment", "limits", "--t-max", "0"], "`--t-max`"),
]


@pytest.mark.parametrize("args, flag", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_a_bad_flag_is_refused_before_any_work(tmp_path, args, flag):
    traced = ilqr.compile_count()
    r = _invoke([*args, "--out", str(tmp_path / "out")])
    _assert_one_line_error(r, flag)
    assert ilqr.compile_count() == traced and not (tmp_path / "out").exists()


def test_an_accel_limit_above_pi_over_2_is_a_limit_not_an_error(tmp_path):
    """Only steering has the pi/2 bound; --input accel --limits 2 passes the checks (and a folder
    of other settings then refuses it, still before any work)."""
    out = tmp_path / "lim"
    open_results(out, {"command": "experiment limits", "case": 1, "input": "accel", "limits": [3.0],
                       "t_max": 300}).finish({}, [], True, "")
    traced = ilqr.compile_count()
    r = _invoke(["experiment", "limits", "--input", "accel", "--limits", "2", "--out", str(out)])
    _assert_one_line_error(r, "`--out`", "limits: [3.0] -> [2.0]")
    assert ilqr.compile_count() == traced


@pytest.mark.parametrize("stored, args, change", [
    ({"steer_max": 0.03}, ["--steer-max", "0.02"], "steer_max: 0.03 -> 0.02"),
    ({}, ["--steer-max", "0.03"], "steer_max: '-' -> 0.03"),  # the paper's folder refuses a limited run
    ({"accel_max": 2.0}, [], "accel_max: 2.0 -> '-'"),  # and a limited folder refuses the paper's run
    ({"accel_max": 2.0}, ["--steer-max", "0.03"], "accel_max: 2.0 -> '-', steer_max: '-' -> 0.03"),
])
def test_a_car_folder_of_other_limits_is_refused_before_any_work(tmp_path, stored, args, change):
    out = tmp_path / "car"
    open_results(out, {"command": "solve car", "case": 1, "t_max": 150, **stored}).finish({}, [], True, "")
    traced = ilqr.compile_count()
    r = _invoke(["solve", "car", "--case", "1", *args, "--out", str(out)])
    _assert_one_line_error(r, "`--out`", "`--force`", change)
    assert ilqr.compile_count() == traced


def test_an_experiment_folder_of_other_limits_is_refused_before_any_work(tmp_path):
    out = tmp_path / "lim"
    open_results(out, {"command": "experiment limits", "case": 1, "input": "steer", "limits": [0.05, 0.03],
                       "t_max": 300}).finish({}, [], True, "")
    traced = ilqr.compile_count()
    r = _invoke(["experiment", "limits", "--limits", "0.05,0.02", "--out", str(out)])
    _assert_one_line_error(r, "`--out`", "limits: [0.05, 0.03] -> [0.05, 0.02]")
    r = _invoke(["experiment", "limits", "--input", "accel", "--limits", "0.05,0.03", "--out", str(out)])
    _assert_one_line_error(r, "`--out`", "input: 'steer' -> 'accel'")
    assert ilqr.compile_count() == traced


class _Stop(Exception):
    """Raised by the stand-in for the library call once it has seen its arguments."""


@pytest.mark.parametrize("args, limits, folder", [
    ([], {}, "car-case1"),
    (["--steer-max", "0.03"], {"steer_max": 0.03}, "car-case1-steer0.03"),
    (["--case", "2", "--accel-max", "1.5", "--steer-max", "0.2"], {"accel_max": 1.5, "steer_max": 0.2},
     "car-case2-accel1.5-steer0.2"),
])
def test_solve_car_passes_the_limits_to_the_experiment(tmp_path, monkeypatch, args, limits, folder):
    """The flags reach ``experiments.car.run`` 1:1 (as the settings the experiment checked), the
    default folder is named after the problem, and the folder's settings hold exactly the limits
    given (none for the paper's problem)."""
    seen = {}

    def run(settings, **kwargs):
        seen.update(settings.limits, name=settings.name, problem=settings.problem)
        raise _Stop

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(car_experiment, "run", run)
    r = _invoke(["solve", "car", *args])
    assert isinstance(r.exception, _Stop), r.output
    assert {k: seen.get(k) for k in ("accel_max", "steer_max")} == {"accel_max": None, "steer_max": None, **limits}
    u_max = [limits.get("accel_max", math.inf), limits.get("steer_max", math.inf)]
    assert seen["name"] == folder and list(seen["problem"].u_max) == u_max  # the problem run solves
    started = json.loads((tmp_path / "results" / folder / STARTED).read_text())["settings"]
    case = 2 if "--case" in args else 1
    assert started == {"command": "solve car", "case": case, "t_max": 150, **limits}


def _fake_experiment(case, input, limits, T_max):  # noqa: A002 - the experiment's keyword
    """A LimitsExperiment as ``run`` returns it: the unbounded row, then one row per limit (the
    tightest not reached), without solving anything."""
    rows = [limits_experiment.LimitRow(math.inf, 77, 287.0, 0.09, "REACHED", 0.05, 1.0)]
    for i, L in enumerate(limits):
        reached = i < len(limits) - 1
        rows.append(limits_experiment.LimitRow(L, 77 + i if reached else None, 288.0 + i if reached else None,
                                               0.09 if reached else None, "REACHED" if reached else "NOT_REACHED",
                                               L if reached else None, 2.0))
    return limits_experiment.LimitsExperiment(case, input, T_max, tuple(rows), ())


@pytest.mark.parametrize("args, input_name, limits", [
    ([], "steer", limits_experiment.DEFAULT_LIMITS["steer"]),
    (["--input", "accel"], "accel", limits_experiment.DEFAULT_LIMITS["accel"]),
    (["--case", "2", "--limits", "0.04, 0.02", "--t-max", "90"], "steer", (0.04, 0.02)),
])
def test_experiment_limits_maps_its_flags_and_writes_three_files(tmp_path, monkeypatch, args, input_name, limits):
    """The flags reach ``experiments.limits.run`` 1:1 (the default limits when none are given, as
    the settings record them); the folder holds limits.md (one line per row), limits.png and
    result.json, whose rows are the experiment's with inf written as null."""
    seen = {}

    def run(settings, **kwargs):
        seen.update(kwargs, case=settings.case, input=settings.input, limits=settings.limits, T_max=settings.T_max)
        return _fake_experiment(settings.case, settings.input, settings.limits, settings.T_max)

    monkeypatch.setattr(limits_experiment, "run", run)
    out = tmp_path / "lim"
    r = _invoke(["experiment", "limits", *args, "--json", "--out", str(out)])
    assert r.exit_code == 0, r.output
    case, t_max = (2, 90) if "--case" in args else (1, 300)
    assert seen == {"case": case, "input": input_name, "limits": limits, "T_max": t_max, "progress": seen["progress"]}
    stored = json.loads((out / RESULT).read_text())
    assert json.loads(r.stdout) == stored
    assert sorted(p.name for p in out.iterdir()) == ["limits.md", "limits.png", RESULT]
    assert stored["settings"] == {"command": "experiment limits", "case": case, "input": input_name,
                                  "limits": list(limits), "t_max": t_max}
    assert [row["limit"] for row in stored["rows"]] == [None, *limits]
    assert stored["rows"][-1]["status"] == "NOT_REACHED" and stored["rows"][-1]["T_star"] is None
    table = (out / "limits.md").read_text().strip().splitlines()
    assert len(table) == 2 + 1 + len(limits) and table[2].startswith("| none |")
    assert (out / "limits.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_experiment_limits_writes_the_table_figure_and_result(tmp_path):
    """Car case 2 (T* = 39 unbounded, steering at most ~2e-4 rad) with an active steering limit:
    the folder holds the three files, the rows are the unbounded problem then the limit, and each
    plan keeps |delta| <= its limit."""
    limit = 1e-4
    out = tmp_path / "lim"
    r = _invoke(["experiment", "limits", "--case", "2", "--limits", f"{limit}", "--t-max", "45", "--json",
                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    printed = json.loads(r.stdout)
    stored = json.loads((out / RESULT).read_text())
    assert printed == stored
    assert sorted(p.name for p in out.iterdir()) == ["limits.md", "limits.png", RESULT]
    assert stored["settings"] == {"command": "experiment limits", "case": 2, "input": "steer", "limits": [limit],
                                  "t_max": 45}
    rows = stored["rows"]
    assert [row["limit"] for row in rows] == [None, limit]  # inf is written as null
    free, limited = rows
    assert free["status"] == "REACHED" and free["max_abs_input"] > limit  # the limit is active
    assert limited["status"] == "REACHED" and limited["max_abs_input"] <= limit
    # At one horizon the box's plans are plans of the open problem, so its FH-OCP cost sum c + phi
    # (= J^M - M + phi inside Omega_M) cannot be lower. J^M itself (sum c + M) may be: the FH-OCP
    # optimum trades running cost for phi, and the box's plan ends with a larger phi.
    if limited["T_star"] == free["T_star"]:
        fh_cost = {k: r["J_M"] - M + r["phi_T_star"] for k, r in (("free", free), ("limited", limited))}
        assert fh_cost["limited"] >= fh_cost["free"] * (1 - 1e-9)
    table = (out / "limits.md").read_text().strip().splitlines()
    assert len(table) == 2 + len(rows) and table[2].startswith("| none |") and table[3].startswith(f"| {limit:g} |")
    assert (out / "limits.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_solve_car_with_a_steering_limit_keeps_every_control_in_the_box(tmp_path):
    """The whole `solve car` with --steer-max on case 2: the plan in trajectory.csv keeps
    |delta| <= D, and result.json records the limit and the plan's largest inputs."""
    limit = 1e-4
    out = tmp_path / "car"
    r = _invoke(["solve", "car", "--case", "2", "--steer-max", f"{limit}", "--t-max", "60", "--json",
                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    stored = json.loads((out / RESULT).read_text())
    assert stored["settings"] == {"command": "solve car", "case": 2, "t_max": 60, "steer_max": limit}
    assert stored["T_star"] is not None, stored["status"]
    assert stored["limits"]["steer_max"] == limit and stored["limits"]["max_abs_u"][1] <= limit
    with open(out / "trajectory.csv", newline="") as fh:
        deltas = [float(row["delta"]) for row in csv.DictReader(fh) if row["delta"]]
    assert deltas and max(abs(d) for d in deltas) <= limit
