"""The command line: explicit registration, one-line errors before any work, the results folder.

Every bad argument or ``--out`` must be refused before anything is compiled or solved:
``ilqr.compile_count()`` (programs traced in this process) does not move and no folder appears.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import typer
from typer.testing import CliRunner

from freehorizon import ilqr, systems
from freehorizon.cli import SOLVE_COMMANDS, app
from freehorizon.commands._common import RESULT, STARTED, comma_list, open_results, rich_progress
from freehorizon.progress import ProgressEvent

EXPECTED = {
    "solve": {"car", "fish", "swimmer", "pendulum", "cartpole", "unicycle"},
    "experiment": {"mpc", "disturbance", "discount", "m-convergence", "limits"},
    "certify": {"car"},
}


def test_every_command_is_registered():
    root = typer.main.get_command(app)
    assert {"list", "map", *EXPECTED} <= set(root.commands)
    for group, names in EXPECTED.items():
        assert set(root.commands[group].commands) == names, group


def test_horizon_flags_have_one_spelling():
    root = typer.main.get_command(app)
    flags = {opt for group in EXPECTED for cmd in root.commands[group].commands.values()
             for param in cmd.params for opt in param.opts}
    assert not {f for f in flags if f.startswith("--T")}, "horizon flags are spelled --t-max, --t-min, --t-ref"
    assert "--t-max" in flags


def test_a_bad_list_flag_names_the_flag():
    r = CliRunner().invoke(app, ["--no-cache", "experiment", "mpc", "--horizons", "20,x"])
    assert r.exit_code == 2
    assert r.stderr.strip() == "error: `--horizons` must be a comma-separated list of int; got '20,x'"


def test_comma_list():
    assert comma_list("20, 40,80,", int, "horizons") == (20, 40, 80)
    assert comma_list("1,0.5", float, "betas") == (1.0, 0.5)


def test_rich_progress_draws_one_bar_per_stage_at_its_last_event(capsys):
    with rich_progress() as progress:
        for i in range(3):
            progress(ProgressEvent("horizon", i + 1, 3, f"T={i + 1}"))
        progress(ProgressEvent("reference", 0))  # unknown total: an indeterminate bar
        progress(ProgressEvent("reference", 1, 1, "done"))
    bars = [line.split() for line in capsys.readouterr().err.splitlines() if line.strip()]
    # the final frame (stderr is no terminal: drawn once, on exit): stage, bar, count, info
    assert [b[0] for b in bars] == ["horizon", "reference"]
    assert bars[0][2:4] == ["3/3", "T=3"] and bars[1][2:4] == ["1/1", "done"]  # after the bar itself
    with rich_progress(transient=True) as progress:
        progress(ProgressEvent("horizon", 1, 3, "T=1"))
    assert capsys.readouterr().err.strip() == ""  # transient (--json): erased, nothing left


def test_finish_writes_result_json_last_and_prints_one_object(tmp_path, capsys):
    out = tmp_path / "res"
    folder = open_results(out, {"case": 1})
    assert (out / STARTED).exists() and not (out / RESULT).exists()
    with folder.staged() as staging:
        (staging / "a.png").write_bytes(b"png")
        assert not (out / "a.png").exists()
    files = folder.moved(["a.png"]) + [folder.write_text("t.csv", "k\n")]
    payload = folder.finish({"T_star": 3, "xs": [[0.0]], "seconds": float("inf")}, files, True, "summary",
                            stdout_omits=("xs",))
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 1
    assert json.loads(printed[0]) == {"T_star": 3, "seconds": None, "settings": {"case": 1},
                                      "files": [str(out / "a.png"), str(out / "t.csv"), str(out / RESULT)]}
    assert json.loads((out / RESULT).read_text()) == payload and payload["xs"] == [[0.0]]
    assert sorted(p.name for p in out.iterdir()) == ["a.png", RESULT, "t.csv"]  # no markers, no temporaries
    assert oct((out / RESULT).stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    folder = open_results(out, {"case": 1})  # the same settings: replaced when the new run completes
    assert "holds a complete result of these settings" in capsys.readouterr().err
    assert json.loads((out / RESULT).read_text()) == payload  # the old result stays meanwhile
    folder.finish({"T_star": 4}, [], False, "the summary")
    assert json.loads((out / RESULT).read_text())["T_star"] == 4
    assert capsys.readouterr().out.splitlines() == ["the summary", f"wrote {out}"]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_other_settings_are_refused_unless_forced(tmp_path):
    out = tmp_path / "res"
    (out / "checkpoint").mkdir(parents=True)
    open_results(out, {"case": 1, "t_max": 150}).finish({}, [], True, "")
    with pytest.raises(ValueError, match=r"`--out` .* complete result of other settings \(case: 1 -> 2\).*`--force`"):
        open_results(out, {"case": 2, "t_max": 150})
    assert (out / RESULT).exists() and (out / "checkpoint").exists()
    open_results(out, {"case": 1, "t_max": 200}, may_differ=("t_max",))  # a longer sweep of the same run
    assert (out / RESULT).exists()  # kept until the longer run completes
    with pytest.raises(ValueError, match="complete result of other settings"):
        open_results(out, {"case": 2, "t_max": 200}, checkpoints=("checkpoint",))
    open_results(out, {"case": 2, "t_max": 200}, force=True, checkpoints=("checkpoint",))
    assert not (out / "checkpoint").exists() and not (out / RESULT).exists()
    (out / RESULT).write_text("{}")  # a result.json that records no settings (another command or version)
    with pytest.raises(ValueError, match="settings not recorded"):
        open_results(out, {"case": 2, "t_max": 200})


def _invoke(args, **kwargs):
    return CliRunner().invoke(app, ["--no-cache", *args], **kwargs)


def _assert_one_line_error(r, *names):
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for name in names:
        assert name in lines[0], lines[0]
    assert "Traceback" not in r.output and r.stdout == ""


BAD_ARGUMENTS = [
    (["solve", "car", "--case", "3"], "`--case`"),
    (["solve", "car", "--t-max", "0"], "`--t-max`"),
    (["solve", "car", "--t-max", "9"], "`--t-max`"),  # below the grid pass's first horizon
    (["experiment", "mpc", "--steps", "5"], "`--steps`"),
    (["experiment", "mpc", "--horizons", "20,0"], "`--horizons`"),
    (["experiment", "disturbance", "--trials", "0"], "`--trials`"),
    (["experiment", "disturbance", "--levels", "-0.1"], "`--levels`"),
    (["solve", "pendulum", "--start", "up"], "`--start`"),
    (["certify", "car", "--warm", "hot"], "`--warm`"),
    (["certify", "car", "--t-min", "200"], "`--t-min`"),
    (["experiment", "discount", "--betas", "1.5"], "`--betas`"),
    (["experiment", "discount", "--n-grid", "1"], "`--n-grid`"),
    (["experiment", "m-convergence", "--cases", "3"], "`--cases`"),
    (["experiment", "m-convergence", "--Ms", "0"], "`--Ms`"),
    (["solve", "fish", "--t-max", "10"], "`--t-max`"),
    (["solve", "swimmer", "--links", "4"], "`--links`"),
    (["solve", "fish", "--anderson", "11"], "`--anderson`"),
    (["solve", "car", "--x0", "6,-6,1.05"], "`--x0`"),  # 3 numbers for 4 states
    (["solve", "car", "--x0", "-6,-6,1.05,10,0"], "`--x0`"),  # a leading minus is a value, not an option
    (["solve", "car", "--x0", "6,-6,nan,10"], "`--x0`"),
    (["solve", "car", "--x0", "6,-6,inf,10"], "`--x0`"),
    (["solve", "car", "--x0", "6,-6,north,10"], "`--x0`"),
    (["solve", "car", "--x0", "6,-6,1,10", "--case", "2"], "`--case`"),
    (["solve", "car", "--grid-to", "5"], "`--grid-to`"),
    (["solve", "car", "--grid-to", "200"], "`--grid-to`"),  # beyond --t-max = 150
    (["solve", "pendulum", "--x0", "1"], "`--x0`"),
    (["solve", "cartpole", "--x0", "0,0,3.14,nan"], "`--x0`"),
    (["solve", "unicycle", "--x0", "1,0"], "`--x0`"),
    (["solve", "unicycle", "--t-max", "0"], "`--t-max`"),
    (["solve", "car", "--t-max", "abc"], "`--t-max`"),  # click's own usage errors: one line too
    (["solve", "car", "--case", "one"], "`--case`"),
    (["solve", "car", "--bogus"], "--bogus"),
    (["solve", "carr"], "carr"),
    (["--bogus", "solve", "car"], "--bogus"),
]


@pytest.mark.parametrize("args, flag", BAD_ARGUMENTS, ids=[" ".join(a) for a, _ in BAD_ARGUMENTS])
def test_a_bad_flag_is_refused_before_any_work(tmp_path, args, flag):
    traced = ilqr.compile_count()
    r = _invoke([*args, "--out", str(tmp_path / "out")])
    _assert_one_line_error(r, flag)
    assert ilqr.compile_count() == traced and not (tmp_path / "out").exists()


def _bad_outs(tmp_path):
    (tmp_path / "file").write_text("")
    return {"a file": tmp_path / "file", "under a file": tmp_path / "file" / "out",
            "too long": tmp_path / ("x" * 300), "uncreatable": "/proc/freehorizon-out"}


@pytest.mark.parametrize("kind", ["a file", "under a file", "too long", "uncreatable"])
@pytest.mark.parametrize("command", [["solve", "car"], ["experiment", "mpc"], ["solve", "cartpole"],
                                     ["certify", "car"], ["experiment", "discount"], ["solve", "fish"]])
def test_a_bad_out_is_refused_before_any_work(tmp_path, kind, command):
    traced = ilqr.compile_count()
    r = _invoke([*command, "--out", str(_bad_outs(tmp_path)[kind])])
    _assert_one_line_error(r, "`--out`")
    assert ilqr.compile_count() == traced


def test_a_folder_of_other_settings_is_refused_before_any_work(tmp_path):
    out = tmp_path / "car"
    open_results(out, {"command": "solve car", "case": 1, "t_max": 150}).finish({}, [], True, "")
    traced = ilqr.compile_count()
    r = _invoke(["solve", "car", "--case", "2", "--out", str(out)])
    _assert_one_line_error(r, "`--out`", "`--force`", "case: 1 -> 2")
    assert ilqr.compile_count() == traced
    assert json.loads((out / RESULT).read_text())["settings"]["case"] == 1


def test_list_names_every_registered_system_with_a_solve_command_that_parses():
    r = _invoke(["list"])
    assert r.exit_code == 0, r.output
    rows = [line.split(None, 1) for line in r.stdout.splitlines()]
    assert [name for name, _ in rows] == list(systems.names())
    assert set(SOLVE_COMMANDS) == set(systems.names())  # a new system needs its command here
    for name, command in rows:
        assert command == f"freehorizon {SOLVE_COMMANDS[name]}"
        # The command exists and takes these options: parsed (not run) with --help appended.
        parsed = _invoke([*command.split()[1:], "--help"])
        assert parsed.exit_code == 0 and "Usage" in parsed.stdout, (command, parsed.output)


def test_root_flags_are_accepted_after_the_subcommand(tmp_path):
    (tmp_path / "file").write_text("")
    env = {"FREEHORIZON_CACHE_DIR": str(tmp_path / "file")}  # an unusable cache folder: warns when on
    on = CliRunner().invoke(app, ["list"], env=env)
    assert on.exit_code == 0 and on.stderr.startswith("warning: compilation cache off")
    for args in (["list", "--no-cache"], ["--no-cache", "list"]):
        off = CliRunner().invoke(app, args, env=env)
        assert off.exit_code == 0 and off.stderr == "" and off.stdout == on.stdout, args
    # After a subcommand's own options too; the bad --case proves the line was parsed and checked.
    r = CliRunner().invoke(app, ["solve", "car", "--case", "3", "--no-cache"], env=env)
    _assert_one_line_error(r, "`--case`")


def test_a_usage_error_names_the_commands_help():
    r = _invoke(["solve", "car", "--t-max", "abc"])
    _assert_one_line_error(r, "`--t-max`", "integer", "solve car --help`")


def test_a_group_without_a_command_still_prints_its_help():
    r = _invoke(["solve"])
    assert "Usage" in r.output and "car" in r.output


def test_solve_fish_without_the_mujoco_extra_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dm_control", None)  # find_spec: not installed
    for args in (["solve", "fish"], ["solve", "swimmer"]):
        r = _invoke([*args, "--out", str(tmp_path / "out")])
        _assert_one_line_error(r, 'pip install "freehorizon[mujoco]"', "dm_control")
        assert not (tmp_path / "out").exists()


def test_ctrl_c_leaves_the_car_folder_resumable(tmp_path, monkeypatch):
    from freehorizon.experiments import car as car_experiment

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(car_experiment, "run", interrupted)
    out = tmp_path / "car"
    r = _invoke(["solve", "car", "--case", "2", "--out", str(out)])
    assert r.exit_code == 130
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("interrupted:") and "rerun" in lines[0], r.stderr
    assert (out / STARTED).exists() and not (out / RESULT).exists()  # unfinished: the same flags resume
    open_results(out, {"command": "solve car", "case": 2, "t_max": 150})  # not refused


def test_x0_and_grid_to_are_settings_of_the_folder(tmp_path):
    out = tmp_path / "car"
    open_results(out, {"command": "solve car", "x0": [6.0, -6.0, 1.0, 10.0], "t_max": 150}).finish({}, [], True, "")
    traced = ilqr.compile_count()
    r = _invoke(["solve", "car", "--x0", "6,-6,1.5,10", "--out", str(out)])
    _assert_one_line_error(r, "`--out`", "x0")
    r = _invoke(["solve", "car", "--out", str(out)])  # the case's start is another start
    _assert_one_line_error(r, "`--out`", "case")
    assert ilqr.compile_count() == traced
    # grid_to, like t_max, only extends or cuts the checkpointed sweep: given or not, no refusal.
    open_results(out, {"command": "solve car", "x0": [6.0, -6.0, 1.0, 10.0], "t_max": 150, "grid_to": 60},
                 may_differ=("t_max", "grid_to"))


@pytest.mark.parametrize("args, warns", [(["list"], True), (["solve", "car", "--help"], False), (["--help"], False)])
def test_an_unusable_cache_folder_warns_once_and_the_command_runs(tmp_path, args, warns):
    """The cache is turned on when work starts (a help text does none): then one warning line."""
    (tmp_path / "file").write_text("")
    for folder in ("/proc/freehorizon-cache", str(tmp_path / "file")):
        r = CliRunner().invoke(app, args, env={"FREEHORIZON_CACHE_DIR": folder})
        assert r.exit_code == 0, r.output
        assert r.stdout.strip()
        warnings = r.stderr.strip().splitlines()
        if warns:
            assert len(warnings) == 1 and warnings[0].startswith("warning: compilation cache off") \
                and folder in warnings[0], r.stderr
        else:
            assert warnings == [], r.stderr


@pytest.mark.parametrize("flags, box", [([], True), (["--box"], True), (["--squash"], False)])
def test_solve_fish_defaults_to_box_limits_on_ctrlrange(tmp_path, monkeypatch, flags, box):
    pytest.importorskip("mujoco")
    pytest.importorskip("dm_control")
    import numpy as np

    from freehorizon.commands import mujoco as mujoco_command

    seen = {}

    def captured(system, config, folder, video, as_json, camera):  # the sweep itself is not run
        seen["system"], seen["config"] = system, config

    monkeypatch.setattr(mujoco_command, "_run", captured)
    r = _invoke(["solve", "fish", "--case", "1", *flags, "--out", str(tmp_path / "fish")])
    assert r.exit_code == 0, r.output
    s = seen["system"]
    assert seen["config"].options().anderson == 0
    ctrlrange = s.model.actuator_ctrlrange
    if box:  # u is ctrl, limited to the actuators' ctrlrange by the box QP
        assert not s.sigma.active and s.name.endswith("-box")
        np.testing.assert_array_equal(s.u_min, ctrlrange[:, 0])
        np.testing.assert_array_equal(s.u_max, ctrlrange[:, 1])
    else:  # ctrl = sigma(u) lies inside ctrlrange for any u: no limits on u
        assert s.sigma.active and np.all(np.isinf(s.u_min)) and np.all(np.isinf(s.u_max))
    settings = json.loads((tmp_path / "fish" / STARTED).read_text())["settings"]
    assert settings["squash"] is (not box) and settings["anderson"] == 0  # the documented results' settings


BEFORE_JAX = [["solve", "car", "--case", "9"], ["solve", "car", "--bogus"], ["solve", "car", "--t-max", "9"],
              ["solve", "car", "--x0", "6,-6,nan,10"], ["experiment", "mpc", "--horizons", "20,0"],
              ["experiment", "disturbance", "--levels", "-0.1"], ["experiment", "limits", "--case", "3"],
              ["certify", "car", "--warm", "hot"], ["experiment", "m-convergence", "--Ms", "0"],
              ["experiment", "discount", "--n-grid", "1"], ["solve", "unicycle", "--t-max", "0"],
              ["solve", "pendulum", "--start", "up"], ["solve", "fish", "--case", "3"], ["solve", "carr"]]
CHECK_BEFORE_JAX = """
import json, sys
from freehorizon.cli import app
codes = []
for args in json.loads(sys.argv[1]):
    try:
        app(["--no-cache", *args], prog_name="freehorizon")
    except SystemExit as exc:
        codes.append(exc.code)
print(json.dumps({"codes": codes, "imported": sorted(m for m in ("jax", "mujoco") if m in sys.modules)}))
"""


def test_a_bad_flag_is_answered_before_jax_or_mujoco_is_imported():
    """A fresh process that parses and refuses bad flags (exit code 2 each) has not imported JAX or MuJoCo."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run([sys.executable, "-c", CHECK_BEFORE_JAX, json.dumps(BEFORE_JAX)], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen == {"codes": [2] * len(BEFORE_JAX), "imported": []}, out.stderr


def test_the_experiments_list_the_cars_cases():
    """The experiments check ``case`` before JAX is imported, against their own list of the car's cases."""
    from freehorizon.experiments._common import CAR_CASES
    from freehorizon.systems.car import CASES

    assert CAR_CASES == tuple(sorted(CASES))
