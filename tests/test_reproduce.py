"""`freehorizon reproduce`: the verdict rules, the report's structure, resuming and skipping, bad flags.

The fast CLI test runs ``--quick --only car,theory`` once into a temporary folder (the file takes
about 45 s on an idle 2-core VM, compilation included) and checks the report: one section per part, every row with the
paper's (or documented) number, ours, the ratio ours / reference and a verdict, the HTML with its
figures embedded; a rerun runs no part; a part with a deleted step resumes at that step only; a
part stored by other code (the code fingerprint monkeypatched) is refused, kept by ``--touch`` or
recomputed, alone, by ``--redo``, on a copy of that folder.
"""

from __future__ import annotations

import base64
import dataclasses
import importlib
import json
import re
import shutil
import sys

import pytest
from typer.testing import CliRunner

from freehorizon.cli import app
from freehorizon.reproduce import car, references, render, stamps, verdicts
from freehorizon.reproduce.parts import PARTS
from freehorizon.reproduce.plan import Action, plan
from freehorizon.reproduce.stamps import code_fingerprint, code_stamp
from freehorizon.reproduce.steps import STEPS, Part, PartResult, Steps
from freehorizon.reproduce.verdicts import VERDICTS, compare

runner = CliRunner()
PNG = b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------------------- the verdict rules


@pytest.fixture
def refs(monkeypatch):
    table = {
        "exact": references.Reference(80, "test"),
        "one per cent": references.Reference(100.0, "test", tol=1e-2, known="a documented reason"),
        "above": references.Reference(1.0, "test", kind="above", tol=1e-3),
        "below": references.Reference(1.0, "test", kind="below"),
        "claim": references.Reference(False, "test", kind="same"),
    }
    for key, ref in table.items():
        monkeypatch.setitem(references.PAPER, key, ref)
    monkeypatch.setitem(references.PROJECT, "exact", references.Reference(81, "docs"))
    return table


def _verdict(quantity, ours):
    (row,) = compare(quantity, ours)[:1]
    return row


def test_verdicts_follow_each_references_rule(refs):
    assert _verdict("exact", 80).verdict == "reproduced"
    assert _verdict("exact", 81).verdict == "differs"
    assert _verdict("one per cent", 100.99).verdict == "reproduced"
    row = _verdict("one per cent", 101.01)
    assert row.verdict == "differs" and "a documented reason" in row.why
    assert row.ratio == pytest.approx(1.0101)
    assert _verdict("above", 1.002).verdict == "reproduced"
    assert _verdict("above", 1.0005).verdict == "differs"  # within the tolerance is not "costlier"
    assert _verdict("below", 0.5).verdict == "reproduced" and _verdict("below", 1.0).verdict == "differs"
    assert _verdict("claim", False).verdict == "reproduced" and _verdict("claim", False).ratio is None
    assert _verdict("claim", True).verdict == "differs"
    missing = _verdict("exact", None)
    assert missing.verdict == "differs" and "not obtained" in missing.why and missing.ratio is None
    (new,) = compare("no such quantity", 3.0)
    assert new.verdict == "new" and new.reference is None and new.ratio is None


def test_a_quantity_with_a_paper_and_a_documented_value_gets_a_row_for_each(refs):
    paper_row, docs_row = compare("exact", 81)
    assert (paper_row.source, paper_row.verdict, paper_row.family) == ("test", "differs", "paper")
    assert (docs_row.source, docs_row.verdict, docs_row.family) == ("docs", "reproduced", "published")


def test_verdicts_are_counted_per_family(refs):
    rows = [*compare("exact", 81), *compare("claim", False), *compare("no such quantity", 1.0)]
    assert verdicts.counts(rows) == {"paper reproduced": 1, "paper differs": 1, "published reproduced": 1,
                                     "published differs": 0, "new": 1}
    result = PartResult("p", "a part", False, tuple(rows), (), (), 1.0)
    md = render.report_markdown([result], None, quick=False, command="c", invocation="c", wall_seconds=0.0)
    assert "| [p](#p) | 4 | 1 | 1 | 1 | 0 | 1 | 1 |" in md and "| **all parts** | 4 | 1 | 1 | 1 | 0 | 1 | 1 |" in md


def test_a_quick_run_says_its_new_rows_are_not_comparable(refs, tmp_path):
    class Out:
        path = tmp_path

    rows = [*compare("exact", 80), *compare("no such quantity", 1.0)]
    quick = Steps("p", Out, 0, None).result("a part", True, rows, config={})
    assert [r.why for r in quick.rows if r.verdict == "new"] == [verdicts.QUICK_NEW]
    assert quick.rows[0] == rows[0]  # a compared row keeps its verdict and reason
    full = Steps("p", Out, 0, None).result("a part", False, rows, config={})
    assert "measured by this run" in full.rows[-1].why and full.rows[-1].why != verdicts.QUICK_NEW


def test_a_reference_rule_is_checked_when_it_is_made():
    with pytest.raises(ValueError, match="`kind`"):
        references.Reference(1.0, "x", kind="close")
    with pytest.raises(ValueError, match="`value`"):
        references.Reference(0.0, "x")  # a ratio to zero
    with pytest.raises(ValueError, match="`tol`"):
        references.Reference(1.0, "x", tol=-1.0)


def test_the_papers_table_ii_and_t_star_are_exact():
    for case, row in ((1, (80, 70, 130, 130)), (2, (40, 60, 90, 90))):
        for policy, value in zip(("ours", "MPC-20", "MPC-40", "MPC-80"), row):
            ref = references.PAPER[f"mpc case {case}: {policy} transfer time (10-step grid)"]
            assert (ref.value, ref.kind, ref.tol) == (value, "equal", 0.0) and "Table II" in ref.source
    assert references.PAPER["car case 1: T* (10-step grid)"].value == 80


# ----------------------------------------------------------------------------- the command


def test_bad_only_is_a_one_line_error(tmp_path):
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car,nope", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "`--only`" in lines[0] and "nope" in lines[0]
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())


def test_out_that_is_a_file_is_refused_before_any_work(tmp_path):
    (tmp_path / "file").write_text("x")
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car", "--out", str(tmp_path / "file")])
    assert res.exit_code == 2 and "`--out`" in res.output


def _assert_reported(out, *names):
    sections = _sections((out / "report.md").read_text())
    for name in names:
        assert _table_rows(sections[name]), name


def _sections(md: str) -> dict[str, str]:
    parts = re.split(r"^## (\S+)$", md, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2]))


def _table_rows(section: str) -> list[list[str]]:
    lines = [ln for ln in section.splitlines() if ln.startswith("| ") and not ln.startswith("| quantity")]
    return [[c.strip() for c in re.split(r"(?<!\\)\|", ln)[1:-1]] for ln in lines]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car,theory", "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out


def test_quick_report_has_a_section_per_part_and_complete_rows(quick_run):
    md = (quick_run / "report.md").read_text()
    sections = _sections(md)
    assert list(sections) == list(PARTS)  # every part has its section; those not run say how to run them
    for name, body in sections.items():
        if name not in ("car", "theory"):
            assert f"not run yet: `freehorizon reproduce --quick --only {name} --out {quick_run}`" in body
            continue
        rows = _table_rows(body)
        assert rows, name
        for quantity, reference, source, ours, ratio, verdict, why in rows:
            assert verdict in VERDICTS and why
            if verdict == "new":
                assert (reference, ratio) == ("-", "-")
            elif ratio != "-":  # the ratio is ours / the reference
                assert float(ratio) == pytest.approx(float(ours) / float(reference), rel=1e-5)
        stored = json.loads((quick_run / name / "result.json").read_text())
        assert len(stored["rows"]) == len(rows)
    # car case 2 is the paper's case whose T* the quick run does reach: the grid value is the paper's 40
    car_rows = {r[0]: r for r in _table_rows(sections["car"])}
    assert car_rows["car case 2: T* (10-step grid)"][5] == "reproduced"


def test_quick_report_html_embeds_every_figure(quick_run):
    md = (quick_run / "report.md").read_text()
    page = (quick_run / "report.html").read_text()
    linked = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    embedded = re.findall(r"src='data:image/png;base64,([^']+)'", page)
    assert linked and len(embedded) == len(linked)
    for path, data in zip(linked, embedded):
        assert base64.b64decode(data) == (quick_run / path).read_bytes()
        assert base64.b64decode(data).startswith(PNG)
    assert "src='car/" not in page and "src='theory/" not in page  # nothing outside the file


def _forbid(monkeypatch, module, *names):
    def boom(*args, **kwargs):
        raise AssertionError("a finished experiment ran again")

    for name in names:
        monkeypatch.setattr(module, name, boom)


def test_rerun_skips_every_finished_part(quick_run, monkeypatch):
    from freehorizon.experiments import car as car_experiment
    from freehorizon.experiments import theory as theory_experiment

    _forbid(monkeypatch, car_experiment, "run")
    _forbid(monkeypatch, theory_experiment, "system_sweep", "m_convergence_experiment", "discount_experiment")
    before = {p: p.stat().st_mtime_ns for p in quick_run.glob("*/result.json")}
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car,theory", "--out", str(quick_run)])
    assert res.exit_code == 0, res.output
    assert "car: complete" in res.output and "theory: complete" in res.output
    assert {p: p.stat().st_mtime_ns for p in quick_run.glob("*/result.json")} == before
    _assert_reported(quick_run, "car", "theory")


def test_a_rerun_derives_the_rows_again_with_the_current_references(quick_run, monkeypatch):
    from freehorizon.experiments import car as car_experiment

    _forbid(monkeypatch, car_experiment, "run")
    key = "car case 2: J^M"
    monkeypatch.setitem(references.PROJECT, key, references.Reference(1.0, "a changed reference", tol=1e-3))
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car", "--out", str(quick_run)])
    assert res.exit_code == 0, res.output
    row = next(r for r in _table_rows(_sections((quick_run / "report.md").read_text())["car"]) if r[0] == key)
    assert row[2] == "a changed reference" and row[5] == "differs"


def test_an_unfinished_part_resumes_at_its_first_unfinished_step(quick_run, monkeypatch):
    from freehorizon.experiments import theory as theory_experiment

    rows_before = json.loads((quick_run / "theory" / "result.json").read_text())["rows"]
    (quick_run / "theory" / "result.json").unlink()
    (quick_run / "theory" / STEPS / "discount.json").unlink()

    _forbid(monkeypatch, theory_experiment, "system_sweep", "m_convergence_experiment")
    calls = []
    discount = theory_experiment.discount_experiment
    monkeypatch.setattr(theory_experiment, "discount_experiment", lambda *a, **k: calls.append(1) or discount(*a, **k))
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "theory", "--out", str(quick_run)])
    assert res.exit_code == 0, res.output
    assert calls == [1]
    assert json.loads((quick_run / "theory" / "result.json").read_text())["rows"] == rows_before
    _assert_reported(quick_run, "car", "theory")  # car is still reported


def test_a_folder_of_other_settings_is_refused_without_force(quick_run):
    res = runner.invoke(app, ["reproduce", "--only", "car", "--out", str(quick_run)])  # the full run's settings
    assert res.exit_code == 2 and "`--out`" in res.output and "`--force`" in res.output


def test_a_part_that_cannot_run_here_is_reported_as_skipped_with_why(tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("a part that cannot run was run")

    why = "freehorizon.batch.first_hitting_times is not importable (test)"
    monkeypatch.setitem(PARTS, "maps", dataclasses.replace(PARTS["maps"], run=boom, missing=lambda: why))
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "maps", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert f"maps: skipped ({why})" in res.output
    section = _sections((tmp_path / "report.md").read_text())["maps"]
    assert why in section and not (tmp_path / "maps" / "result.json").exists()
    assert why in (tmp_path / "report.html").read_text()


# ----------------------------------------------------------------------------- the code a part ran with


def _package(root, name, files: dict[str, str]):
    for rel, text in files.items():
        path = root / name / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def _fresh_fingerprint(monkeypatch, root, name, module):
    monkeypatch.syspath_prepend(str(root))
    for key in [k for k in sys.modules if k == name or k.startswith(name + ".")]:
        monkeypatch.delitem(sys.modules, key)
    return code_fingerprint(f"{name}.{module}")


CODE = {"__init__.py": "", "a.py": '"""A."""\n\ndef f(x):\n    from .b import g\n    return g(x) + 1\n',
        "b.py": "def g(x):\n    return 2 * x\n", "c.py": "def h(x):\n    return 3 * x\n"}


def test_code_fingerprint_follows_imports_and_ignores_docstrings_comments_and_the_folder(tmp_path, monkeypatch):
    _package(tmp_path / "one", "fhcodepkg", CODE)
    base = _fresh_fingerprint(monkeypatch, tmp_path / "one", "fhcodepkg", "a")
    edited = dict(CODE, **{"a.py": '"""Another docstring."""\n# a comment\n\n\ndef f(x):  # why\n'
                                   '    """What f does."""\n    from .b import g\n\n    return g(x) + 1\n',
                           "c.py": "def h(x):\n    return 4 * x\n"})  # c is not imported by a
    _package(tmp_path / "two", "fhcodepkg", edited)
    assert _fresh_fingerprint(monkeypatch, tmp_path / "two", "fhcodepkg", "a") == base
    _package(tmp_path / "three", "fhcodepkg", dict(CODE, **{"b.py": "def g(x):\n    return 2.5 * x\n"}))
    assert _fresh_fingerprint(monkeypatch, tmp_path / "three", "fhcodepkg", "a") != base  # imported inside f


def test_code_stamps_are_per_part():
    stamps = {name: code_stamp(part) for name, part in PARTS.items()}
    assert stamps == {name: code_stamp(part) for name, part in PARTS.items()}  # stable
    assert len({s["code"] for s in stamps.values()}) == len(stamps)  # each part its own code


def test_a_stamp_is_taken_once_per_process_and_imports_what_it_hashes(tmp_path, monkeypatch):
    _package(tmp_path, "fhstamppkg", CODE)
    monkeypatch.syspath_prepend(str(tmp_path))
    for key in [k for k in sys.modules if k.startswith("fhstamppkg")]:
        monkeypatch.delitem(sys.modules, key)
    a = importlib.import_module("fhstamppkg.a")
    monkeypatch.setattr(stamps, "_STAMPS", {})
    part = Part("fhstamp", "a temporary part", a.f, lambda quick: {})
    first = code_stamp(part)
    assert "fhstamppkg.b" in sys.modules  # imported when stamped, though only f's body imports it
    (tmp_path / "fhstamppkg" / "b.py").write_text("def g(x):\n    return 3 * x\n")  # edited mid-run
    assert code_stamp(part) == first  # the stamp is of the code this process loaded
    assert code_fingerprint(a.f, Steps, "freehorizon.report.serialize") != first["code"]  # the disk's is other
    for key in [k for k in sys.modules if k.startswith("fhstamppkg")]:
        del sys.modules[key]


SETTINGS = {"part": "car", "config": {"T": 1}, "code": {"freehorizon": "1", "code": "new"}}
OLD = dict(SETTINGS, code={"freehorizon": "1", "code": "old"})


def test_plan_never_replays_a_stale_part_unasked():
    A = Action
    no_code = {k: v for k, v in SETTINGS.items() if k != "code"}
    assert plan("car", SETTINGS, SETTINGS, complete=True) is A.REPLAY
    assert plan("car", SETTINGS, SETTINGS, complete=False) is A.COMPUTE  # resumed
    assert plan("car", None, SETTINGS, complete=False) is A.COMPUTE
    for stored in (OLD, no_code):  # another code, or none recorded ("unknown code")
        for complete in (True, False):
            assert plan("car", stored, SETTINGS, complete=complete) is A.STALE
            assert plan("car", stored, SETTINGS, complete=complete, redo="stale") is A.REDO
            assert plan("car", stored, SETTINGS, complete=complete, touch=("car",)) is A.TOUCH
            assert plan("car", stored, SETTINGS, complete=complete, redo=("mpc",)) is A.STALE
    assert plan("car", SETTINGS, SETTINGS, complete=True, redo="stale") is A.REPLAY  # current: not stale
    assert plan("car", SETTINGS, SETTINGS, complete=True, redo="all") is A.REDO
    assert plan("car", SETTINGS, SETTINGS, complete=True, redo=("car",)) is A.REDO
    other = dict(OLD, config={"T": 2})  # other settings: open_results refuses them unless --force
    assert plan("car", other, SETTINGS, complete=True) is A.COMPUTE
    with pytest.raises(ValueError, match="`redo`"):
        plan("car", OLD, SETTINGS, complete=True, redo="stal")
    with pytest.raises(ValueError, match="`touch`"):
        plan("car", OLD, SETTINGS, complete=True, touch=("nope",))
    with pytest.raises(ValueError, match="both select"):
        plan("car", OLD, SETTINGS, complete=True, redo="stale", touch="all")


@pytest.mark.parametrize("args, flag", [(["--redo", "nope"], "`--redo`"), (["--touch", ""], "`--touch`"),
                                        (["--redo", "theory"], "`--redo`"),  # not a part --only selects
                                        (["--redo", "car", "--touch", "all"], "`--touch`")])
def test_bad_redo_or_touch_is_a_one_line_error(tmp_path, args, flag):
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car", "--out", str(tmp_path / "r"), *args])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0]


@pytest.fixture
def copied_run(quick_run, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(quick_run, out)
    return out


def _other_code(monkeypatch):
    monkeypatch.setattr(stamps, "code_fingerprint", lambda *code: "0" * 64)
    monkeypatch.setattr(stamps, "_STAMPS", {})  # stamps are taken once per process: take them again


def _mtimes(out):
    return {p: p.stat().st_mtime_ns for p in out.glob("*/result.json")}


def test_a_part_stored_by_other_code_is_not_replayed(copied_run, monkeypatch):
    from freehorizon.experiments import car as car_experiment
    from freehorizon.experiments import theory as theory_experiment

    _forbid(monkeypatch, car_experiment, "run")
    _forbid(monkeypatch, theory_experiment, "system_sweep", "m_convergence_experiment", "discount_experiment")
    settings = json.loads((copied_run / "theory" / "result.json").read_text())
    del settings["settings"]["code"]  # a folder from before code stamps: unknown code, the same rule
    (copied_run / "theory" / "result.json").write_text(json.dumps(settings))
    report_before = (copied_run / "report.md").read_text()
    before = _mtimes(copied_run)
    _other_code(monkeypatch)
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car,theory", "--out", str(copied_run)])
    assert res.exit_code == 2
    (line,) = res.output.strip().splitlines()
    assert "car is computed by other code" in line and "theory is computed by other code (no code recorded" in line
    assert "`--redo stale`" in line and "`--touch stale`" in line
    assert _mtimes(copied_run) == before and (copied_run / "report.md").read_text() == report_before

    # --touch keeps car's stored results as this code's; theory, outside --only, is reported stale, not replayed
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car", "--touch", "car", "--out", str(copied_run)])
    assert res.exit_code == 0, res.output
    assert json.loads((copied_run / "car" / "result.json").read_text())["settings"]["code"] == code_stamp(
        PARTS["car"])
    sections = _sections((copied_run / "report.md").read_text())
    assert _table_rows(sections["car"]) and "Code: freehorizon" in sections["car"]
    assert not _table_rows(sections["theory"]) and "stale: computed by other code" in sections["theory"]
    assert "--redo theory` recomputes it" in sections["theory"]
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car", "--out", str(copied_run)])
    assert res.exit_code == 0 and "car: complete" in res.output  # stamped: replayed, nothing computed


def test_redo_part_recomputes_exactly_that_part(copied_run, monkeypatch):
    from freehorizon.experiments import car as car_experiment
    from freehorizon.experiments import theory as theory_experiment

    _forbid(monkeypatch, theory_experiment, "system_sweep", "m_convergence_experiment", "discount_experiment")
    calls = []
    run = car_experiment.run
    monkeypatch.setattr(car_experiment, "run", lambda *a, **k: calls.append(a) or run(*a, **k))
    rows_before = json.loads((copied_run / "car" / "result.json").read_text())["rows"]
    theory_before = _mtimes(copied_run)[copied_run / "theory" / "result.json"]
    res = runner.invoke(app, ["reproduce", "--quick", "--only", "car,theory", "--redo", "car", "--out",
                              str(copied_run)])
    assert res.exit_code == 0, res.output
    assert len(calls) == len(car.config(True)["cases"])  # every step of car computed again, once
    assert json.loads((copied_run / "car" / "result.json").read_text())["rows"] == rows_before  # deterministic
    assert _mtimes(copied_run)[copied_run / "theory" / "result.json"] == theory_before
    assert "theory: complete" in res.output


@pytest.mark.slow
def test_quick_run_of_every_part(tmp_path):
    res = runner.invoke(app, ["reproduce", "--quick", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    sections = _sections((tmp_path / "report.md").read_text())
    assert list(sections) == list(PARTS)
    for name, body in sections.items():
        part = PARTS[name]
        assert ("Skipped: " + part.missing()) in body if part.missing() else _table_rows(body), name


def test_fish_box_rows_read_the_exact_pass():
    pytest.importorskip("mujoco")
    from freehorizon.reproduce import fish_box
    from freehorizon.systems.fish import RADIUS

    exact = [{"T": 123, "phi_T": 31.0, "status": "MAX_ITERATIONS", "iterations": 100},
             {"T": 124, "phi_T": 30.0, "status": "MAX_ITERATIONS", "iterations": 100}]
    d = {"T_grid": 125, "T_star": 124, "J_M": 48.2, "M": 30.0, "exact": exact, "grid": [{"iterations": 7}]}
    rows = {r.quantity.removeprefix("fish: "): r.ours for r in fish_box.box_rows("fish", d)}
    assert rows["horizons of the exact pass"] == 2 and rows["converged horizons of the exact pass"] == 0
    assert rows["the plan at T* converged"] is False  # the row at T* stopped at its budget
    assert rows["iLQR iterations, both passes"] == 207
    # phi = M at T*: the torso on the sphere of radius RADIUS about the target (round-off only)
    assert rows["torso's distance to the target at T* (m)"] == pytest.approx(RADIUS, rel=1e-15)
    exact[1]["status"] = "CONVERGED"
    rows = {r.quantity.removeprefix("fish: "): r.ours for r in fish_box.box_rows("fish", d)}
    assert rows["converged horizons of the exact pass"] == 1 and rows["the plan at T* converged"] is True
