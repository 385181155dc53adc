"""Issue 22 item 7: a study of a billion runs, a name that leaves the study folder, a
journal line of the wrong shape."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import NamedTuple

import pandas as pd
import pytest
import yaml

from dosc_ros.analysis.study_design import MAX_STUDY_RUNS
from dosc_ros.analysis.study_journal import JOURNAL, journal_entry_error, read_journal_counted
from dosc_ros.cli import main as cli_main

REPO = Path(__file__).resolve().parents[1]


def write_spec(folder: Path, document: dict, name="study.yaml") -> Path:
    path = folder / name
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return path


def small(**changes) -> dict:
    document = {"name": "small", "base": {"example": 2}, "methods": ["paper"],
                "duration": 0.5, "grid": {"tau": [0.02, 0.05]}}
    document.update(changes)
    return document


class Said(NamedTuple):
    returncode: int
    stderr: str


def study(*args, cwd=REPO) -> Said:
    """``dosc-ros study ARGS`` run from ``cwd`` in this process (the command line's own
    ``main``, without a Python start-up and the imports of Dask per case): its exit status
    and what it wrote to stderr. A traceback would raise here."""
    stderr = io.StringIO()
    with contextlib.chdir(cwd), contextlib.redirect_stderr(stderr):
        code = cli_main(["study", *map(str, args)])
    return Said(code, stderr.getvalue())


def one_error_line(proc) -> str:
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr
    return lines[0]


@pytest.mark.parametrize("changes, field", [
    ({"random": {"samples": 1_000_000_000, "seed": 1, "parameters": {
        "deadzone.b_r": {"distribution": "uniform", "low": -0.1, "high": 0.1,
                         "mode": "relative"}}}}, "random.samples"),
    ({"grid": {"tau": {"linspace": [0.01, 0.1, 1_000_000_000]}}}, "grid.tau.linspace[2]"),
    # Each axis is small, their product is not.
    ({"grid": {"tau": {"linspace": [0.01, 0.1, 1000]},
               "deadzone.b_r": {"linspace": [1.0, 3.0, 1000]}}}, "study"),
])
def test_a_study_too_large_is_one_line_naming_the_size_and_the_limit(tmp_path, changes, field):
    line = one_error_line(study(write_spec(tmp_path, small(**changes)), "--dry-run"))
    assert f"{field}: " in line and f"limit of {MAX_STUDY_RUNS}" in line, line


@pytest.mark.parametrize("name", ["../other", "a/b", "..", ".", "x\\y", "/abs"])
def test_a_name_that_is_not_one_plain_path_component_is_refused(tmp_path, name):
    victim = tmp_path / "other"
    victim.mkdir()
    (victim / "results.csv").write_text("someone else's\n")
    work = tmp_path / "results" / "study"
    work.mkdir(parents=True)
    line = one_error_line(study(write_spec(tmp_path, small(name=name)), cwd=work))
    assert line.startswith("dosc-ros study: error: name: must be one plain file name"), line
    assert (victim / "results.csv").read_text() == "someone else's\n"
    assert not (victim / "study.md").exists()


def test_journal_lines_of_the_wrong_shape_are_skipped_and_counted(tmp_path, capsys):
    spec = write_spec(tmp_path, small())
    out = tmp_path / "out"
    assert cli_main(["study", str(spec), "--out", str(out), "--jobs", "1"]) == 0
    first = pd.read_parquet(out / "results.parquet")
    journal = out / JOURNAL
    good, second = journal.read_text().splitlines()
    wrong_type = json.loads(good)
    wrong_type["rms_error"] = "0.1"          # valid JSON, a string where a number goes
    journal.write_text("\n".join([json.dumps(wrong_type), "[1, 2]", '{"key": 5}', "{torn",
                                  second]) + "\n")
    done, bad = read_journal_counted(journal)
    assert bad == 4 and list(done) == [json.loads(second)["key"]]
    capsys.readouterr()
    assert cli_main(["study", str(spec), "--out", str(out), "--jobs", "1"]) == 0
    said = capsys.readouterr().out
    assert "resumed: 1 runs taken" in said and "4 line(s)" in said and "skipped" in said, said
    again = pd.read_parquet(out / "results.parquet")
    assert again.drop(columns=["wall_s"]).equals(first.drop(columns=["wall_s"]))


def test_the_journal_schema_takes_what_execute_writes_and_nothing_else():
    from dosc_ros.analysis.study import execute
    from dosc_ros.analysis.study_design import run_key
    from dosc_ros.core.config import example_config_path, load_suite_params

    params = load_suite_params(example_config_path(2), {"duration": 0.2})
    outcome = execute((run_key(params), params, 0.05))
    assert journal_entry_error(json.loads(json.dumps(outcome))) is None
    assert "steps" in journal_entry_error({**outcome, "steps": True})
    assert "unknown field" in journal_entry_error({**outcome, "extra": 1})
    assert "no 'key'" in journal_entry_error({"tau": 0.1})


def test_a_symlinked_journal_is_refused_and_its_target_kept(tmp_path):
    victim = tmp_path / "precious.jsonl"
    victim.write_text("the user's own lines\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / JOURNAL).symlink_to(victim)
    line = one_error_line(study(write_spec(tmp_path, small()), "--out", out, "--jobs", 1))
    assert "runs.jsonl is a symlink" in line, line
    assert victim.read_text() == "the user's own lines\n"
