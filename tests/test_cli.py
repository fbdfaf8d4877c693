"""The command line: explicit registration, one-line errors, the shared progress bars and results writer."""

from __future__ import annotations

import json

import typer
from typer.testing import CliRunner

from freehorizon.cli import app
from freehorizon.commands._common import comma_list, rich_progress, write_results
from freehorizon.progress import ProgressEvent

EXPECTED = {
    "solve": {"car", "fish", "swimmer", "pendulum", "cartpole"},
    "experiment": {"mpc", "disturbance", "discount", "m-convergence"},
    "certify": {"car"},
}


def test_every_command_is_registered():
    root = typer.main.get_command(app)
    assert set(root.commands) == {"list", *EXPECTED}
    for group, names in EXPECTED.items():
        assert set(root.commands[group].commands) == names, group


def test_horizon_flags_have_one_spelling():
    root = typer.main.get_command(app)
    flags = {opt for group in EXPECTED for cmd in root.commands[group].commands.values()
             for param in cmd.params for opt in param.opts}
    assert not {f for f in flags if f.startswith("--T")}, "horizon flags are spelled --t-max, --t-min, --t-ref"
    assert "--t-max" in flags


def test_a_bad_argument_prints_one_line_and_exits_2(tmp_path):
    # car(3) raises ValueError("`case` must be one of [1, 2]; got 3") before any solve.
    r = CliRunner().invoke(app, ["--no-cache", "solve", "car", "--case", "3", "--out", str(tmp_path / "out")])
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "`case`" in lines[0], r.stderr
    assert "Traceback" not in r.output and r.stdout == ""


def test_a_bad_list_flag_names_the_flag():
    r = CliRunner().invoke(app, ["--no-cache", "experiment", "mpc", "--horizons", "20,x"])
    assert r.exit_code == 2
    assert r.stderr.strip() == "error: `horizons` must be a comma-separated list of int; got '20,x'"


def test_comma_list():
    assert comma_list("20, 40,80,", int, "horizons") == (20, 40, 80)
    assert comma_list("1,0.5", float, "betas") == (1.0, 0.5)


def test_rich_progress_takes_events_of_several_stages():
    with rich_progress(transient=True) as progress:
        for i in range(3):
            progress(ProgressEvent("horizon", i + 1, 3, f"T={i + 1}"))
        progress(ProgressEvent("reference", 0))  # unknown total: an indeterminate bar
        progress(ProgressEvent("reference", 1, 1, "done"))


def test_write_results_writes_result_json_once_and_prints_one_object(tmp_path, capsys):
    out = tmp_path / "res"
    payload = write_results(out, {"T_star": 3, "xs": [[0.0]], "seconds": float("inf")}, [out / "a.png"], True,
                            "summary", stdout_omits=("xs",))
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 1
    assert json.loads(printed[0]) == {"T_star": 3, "seconds": None, "files": [str(out / "a.png"), str(out / "result.json")]}
    assert json.loads((out / "result.json").read_text()) == payload
    assert payload["xs"] == [[0.0]]
    write_results(out, {"T_star": 3}, [], False, "the summary")
    assert capsys.readouterr().out.splitlines() == ["the summary", f"wrote {out}"]
