"""Robustness studies: grids and random perturbations of any parameter, run on the engine.

A study file (:mod:`dosc_ros.analysis.study_file`) gives a :class:`~.study_design.Study`:
every run a complete validated parameter set with a stable key. :func:`run_study` runs
those its journal (:mod:`dosc_ros.analysis.study_journal`) does not hold, each by
:func:`execute` on a worker of the engine (the same parameters give, bit for bit, the same
numbers on any worker or in this process), and returns every run's row.
"""

from __future__ import annotations

from pathlib import Path

from ..core.builders import make_plant_from_params
from ..core.open_loop import open_loop_escape_time
from ..core.simulator import simulate, summarise
from .criterion import TrackingCriterion
from .study_design import Study
from .study_journal import JOURNAL, appending, read_journal_counted

#: The figures each run reports (besides its key, method, coordinates and perturbed values).
SUMMARY_FIELDS = ("verdict", "finished", "diverged_at", "rms_error", "rms_error_last10s",
                  "max_abs_error_last10s", "max_abs_v", "steps", "escape_time", "diagnosis",
                  "wall_s")


def execute(task: tuple) -> dict:
    """Simulate one run, ``(key, params)``, and return its summary figures (on a worker).

    The escape time (for the *beyond escape* verdict) is that of the run's own
    plant, computed only for a run that did not track at a constant delay.
    """

    key, params, threshold = task
    result = simulate(params)
    summary = summarise(result, params)
    criterion = TrackingCriterion(threshold)
    outcome = {"key": key, "tau": params["tau.offset"],
               "tau_constant": params["tau.amplitude"] == 0.0,
               **{name: summary.get(name) for name in SUMMARY_FIELDS if name in summary}}
    escape = None
    if not criterion.tracks(outcome) and outcome["tau_constant"]:
        escape = open_loop_escape_time(make_plant_from_params(params),
                                       bound=params["divergence_bound"])
    outcome["escape_time"] = escape
    outcome["verdict"] = criterion.verdict(outcome, escape)
    return outcome


def run_study(study: Study, out_dir, engine, label: str | None = None) -> tuple[list, dict]:
    """Run every run of ``study`` not already in ``out_dir``'s journal; return all rows.

    Each outcome is appended to ``out_dir/runs.jsonl`` (flushed and synced) as
    it comes, so a study interrupted and restarted skips the runs it has: a
    run is identified by its key, the hash of its parameters.

    Returns
    -------
    rows : list of dict
        One row per run of the study (study order): its identifying columns
        (:meth:`~.study_design.StudyRun.row`) and its figures (:data:`SUMMARY_FIELDS`).
    counts : dict
        ``runs``, ``reused`` (found in the journal), ``ran``, ``foreign`` (journal
        entries of no run of this study, ignored), ``bad`` (lines skipped: not JSON, or
        not of :data:`~.study_journal.JOURNAL_SCHEMA`; the runs they were are run again).
    """

    runs = study.runs()
    journal = Path(out_dir) / JOURNAL
    done, bad = read_journal_counted(journal)
    keys = {run.key for run in runs}
    foreign = sum(1 for key in done if key not in keys)
    todo = [run for run in runs if run.key not in done]
    reused = len(runs) - len(todo)
    with appending(journal) as write:

        def record(_index, outcome):
            write(outcome)
            done[outcome["key"]] = outcome

        threshold = study.criterion.threshold
        engine.run(execute, [(run.key, run.params, threshold) for run in todo],
                   keys=[f"dosc-run-{run.key}" for run in todo], label=label,
                   on_result=record)
    rows = []
    for run in runs:
        outcome = {k: v for k, v in done[run.key].items() if k != "key"}
        rows.append({**run.row(), **outcome})
    return rows, {"runs": len(runs), "reused": reused, "ran": len(todo), "foreign": foreign,
                  "bad": bad}
