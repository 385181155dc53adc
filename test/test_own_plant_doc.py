"""docs/own-plant.md, section 1, run as written: its commands on a copy of examples/, and
the figures its table quotes for them."""

from __future__ import annotations

import csv
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "own-plant.md"


def section_one() -> str:
    text = DOC.read_text(encoding="utf-8")
    start = text.index("## 1. A Python plant of your own (any order)")
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def command_lines(which: int = 0) -> list[str]:
    """The lines of section 1's ``sh`` block number ``which``."""
    blocks = re.findall(r"```sh\n(.*?)```", section_one(), re.S)
    assert len(blocks) > which, "section 1 has too few sh blocks"
    return [line.strip() for line in blocks[which].splitlines() if line.strip()]


def run_block(lines: list[str], cwd: Path, said: dict | None = None) -> Path:
    """Run ``cd DIR`` and ``dosc-ros ...``/``python ...`` lines as written; the last cwd.
    ``said`` (if given) gets each command's stdout by its subcommand (``sweep``, ...)."""
    assert lines[0] == "cd examples"
    for line in lines:
        words = shlex.split(line)
        if words[0] == "cd":
            cwd = cwd / words[1]
            continue
        assert words[0] in ("dosc-ros", "python"), line
        program = [sys.executable, "-m", "dosc_ros.cli"] if words[0] == "dosc-ros" else \
            [sys.executable]
        done = subprocess.run([*program, *words[1:]], cwd=cwd, capture_output=True, text=True,
                              timeout=540)
        assert done.returncode == 0, f"{line}\n{done.stderr}"
        if said is not None:
            said[words[1]] = done.stdout
    return cwd


def test_the_section_names_only_files_that_exist():
    for name in re.findall(r"\(\.\./(examples/[^)]+)\)", section_one()):
        assert (REPO / name).is_file(), name


@pytest.mark.slow
@pytest.mark.ros
def test_the_commands_of_section_one_run_as_written(ros_domain, tmp_path):
    pytest.importorskip("rclpy")
    shutil.copytree(REPO / "examples", tmp_path / "examples")
    lines = command_lines()
    assert all(line.startswith("dosc-ros ") for line in lines[1:])
    # The sweep and the study on an embedded LocalCluster (--jobs 2): its worker processes
    # must import the user's module (my_plant4.py in the cwd). This test is where that is
    # shown (test_any_order.py's order-4 sweep, margin and study ran the same commands).
    for command in ("sweep", "study"):
        assert "--jobs 2" in next(line for line in lines if line.split()[1] == command)
    said = {}
    cwd = run_block(lines, tmp_path, said)
    results = cwd / "results" / "arm4"
    # The table of section 1 quotes these two runs.
    table = section_one()
    for folder, method in (("paper", "`paper`"), ("predictor", "`predictor`")):
        summary = json.loads((results / folder / "summary.json").read_text())
        row = next(line for line in table.splitlines() if line.startswith(f"| {method} ("))
        quoted = float(row.split("|")[2])
        assert summary["finished"] and f"{summary['rms_error_last10s']:.3g}" == f"{quoted:.3g}"
    run = json.loads((results / "run" / "summary.json").read_text())
    assert run["mode"] == "lockstep" and run["finished"]
    assert "plant my_plant4:flexible_arm" in said["sweep"]
    assert (results / "sweep" / "table.md").read_text().startswith(
        "plant my_plant4:flexible_arm: rms_error_last10s")
    with open(results / "sweep" / "runs.csv", newline="", encoding="utf-8") as stream:
        runs = list(csv.DictReader(stream))
    assert sorted((row["method"], row["tau"]) for row in runs) == [
        ("paper", "0.02"), ("paper", "0.05"), ("predictor", "0.02"), ("predictor", "0.05")]
    assert all(row["finished"] == "True" for row in runs if row["tau"] == "0.02")
    margins = json.loads((results / "margin" / "margin.json").read_text())["margins"]
    assert margins[0]["method"] == "predictor" and margins[0]["margin"] >= 0.02
    assert (results / "study" / "study.md").is_file()
    # The study perturbs the plant's declared coefficient c by its name, within +-10 %.
    with open(results / "study" / "results.csv", newline="", encoding="utf-8") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 3 and all(row["finished"] == "True" for row in rows)
    drawn = [float(row["plant_coefficients[c]"]) for row in rows]
    assert all(0.9 <= c <= 1.1 for c in drawn) and len(set(drawn)) == 3


@pytest.mark.slow
def test_the_chain_block_runs_as_written_and_gives_the_order_4_row(tmp_path):
    shutil.copytree(REPO / "examples", tmp_path / "examples")
    cwd = run_block(command_lines(1), tmp_path)
    assert all((cwd / f"chain{n}.yaml").is_file() for n in (2, 4, 5, 6, 8, 10))
    row = next(line for line in section_one().splitlines() if line.startswith("| 4 |"))
    quoted = [float(cell.split(",")[0]) for cell in row.split("|")[2:4]]
    for folder, value in zip(("paper", "predictor"), quoted):
        summary = json.loads((cwd / "results" / "chain4" / folder / "summary.json").read_text())
        assert summary["finished"] and f"{summary['rms_error_last10s']:.3g}" == f"{value:.3g}"
