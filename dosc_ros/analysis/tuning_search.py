"""The ask/tell loop of a gain search on the engine, resumable from its Optuna journal.

See :mod:`dosc_ros.analysis.tuning` for the file format, the scores and the
determinism and resumption rules this loop keeps.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..core.parameters import ConfigError
from .tuning import JOURNAL, TuningSpec, evaluate_trial

STUDY_NAME = "dosc-ros-tune"


def _repair_journal(path: Path) -> int:
    """Cut a line torn by a kill off the journal's end; remove a stale lock. Returns the
    bytes cut. (The caller holds the output folder's lock: no other writer is alive.)"""
    cut = 0
    if path.is_file() and path.stat().st_size:
        data = path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            cut = len(data) - end
            with open(path, "r+b") as stream:
                stream.truncate(end)
                stream.flush()
                os.fsync(stream.fileno())
    lock = path.with_name(path.name + ".lock")
    if lock.is_symlink() or lock.exists():
        lock.unlink()
    return cut


def open_study(spec: TuningSpec, out_dir):
    """The Optuna study of ``spec`` in ``out_dir/journal.log`` (created or loaded)."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    path = Path(out_dir) / JOURNAL
    _repair_journal(path)
    storage = JournalStorage(JournalFileBackend(str(path)))
    study = optuna.create_study(storage=storage, study_name=STUDY_NAME, load_if_exists=True,
                                directions=["minimize"] * len(spec.objectives),
                                sampler=spec.make_sampler(0))
    if spec.start is not None and not study.get_trials(deepcopy=False):
        study.enqueue_trial(spec.start, skip_if_exists=True)
    return study


def counted(trial) -> bool:
    """Whether a finished trial counts against the budget (not one failed by a kill)."""
    import optuna
    state = trial.state
    if state == optuna.trial.TrialState.COMPLETE:
        return True
    return state == optuna.trial.TrialState.FAIL and not trial.user_attrs.get("interrupted")


def run_search(spec: TuningSpec, study, engine, progress=None) -> dict:
    """Ask, run and tell ``spec``'s trials in batches until the budget is spent.

    Parameters
    ----------
    progress : callable, optional
        ``progress(done, total, best_value, best_number)`` after each batch.

    Returns
    -------
    dict
        ``resumed`` (trials found done), ``reevaluated`` (asked before an interruption,
        run now), ``ran`` (run now in all), ``interrupted_failed``.
    """
    from optuna.trial import TrialState

    distributions = {p.name: p.distribution() for p in spec.parameters}
    counts = {"resumed": 0, "reevaluated": 0, "ran": 0, "interrupted_failed": 0}
    trials = study.get_trials(deepcopy=False)
    counts["resumed"] = sum(1 for t in trials if counted(t))
    # Trials asked before an interruption: complete their asks or fail the torn ones.
    for trial in trials:
        if trial.state == TrialState.RUNNING and (set(trial.params) != set(distributions)
                                                  or "batch" not in trial.user_attrs):
            study._storage.set_trial_user_attr(trial._trial_id, "interrupted", True)
            study.tell(trial.number, state=TrialState.FAIL)
            counts["interrupted_failed"] += 1
    while True:
        trials = study.get_trials(deepcopy=False)
        done = sum(1 for t in trials if counted(t))
        pending = [t for t in trials if t.state == TrialState.RUNNING]
        if done >= spec.trials and not pending:
            break
        batch_index = pending[0].user_attrs["batch"] if pending else \
            max([t.user_attrs.get("batch", -1) for t in trials], default=-1) + 1
        members = [t for t in trials if t.user_attrs.get("batch") == batch_index
                   and not t.user_attrs.get("interrupted")]
        before = done - sum(1 for t in members if counted(t))
        size = min(spec.batch, spec.trials - before)
        asked = list(pending)
        counts["reevaluated"] += len(pending)
        for _ in range(size - len(members)):
            number = sum(1 for t in study.get_trials(deepcopy=False)
                         if t.state != TrialState.WAITING)
            study.sampler = spec.make_sampler(number)
            trial = study.ask(fixed_distributions=distributions)
            trial.set_user_attr("batch", batch_index)
            asked.append(study._storage.get_trial(trial._trial_id))
        _run_batch(spec, study, sorted(asked, key=lambda t: t.number), engine)
        counts["ran"] += len(asked)
        if progress is not None:
            finished = [t for t in study.get_trials(deepcopy=False)
                        if t.state == TrialState.COMPLETE]
            best = min(finished, key=lambda t: t.values[0], default=None)
            progress(sum(1 for t in study.get_trials(deepcopy=False) if counted(t)),
                     spec.trials, None if best is None else best.values[0],
                     None if best is None else best.number)
    return counts


def _run_batch(spec: TuningSpec, study, asked, engine) -> None:
    """Run the batch's trials on the engine; tell them in trial order."""
    from optuna.trial import TrialState

    tasks, refused = [], {}
    for trial in asked:
        try:
            params = spec.trial_params(trial.params)
        except ConfigError as exc:
            refused[trial.number] = str(exc)
            continue
        tasks.append((trial.number, params, spec.objectives, spec.aggregate,
                      spec.criterion.threshold))
    results = {r["number"]: r for r in engine.run(
        evaluate_trial, tasks, keys=[f"dosc-tune-{spec.name}-{t[0]}-{os.getpid()}"
                                     for t in tasks])}
    storage = study._storage
    for trial in asked:
        if trial.number in refused:
            storage.set_trial_user_attr(trial._trial_id, "refused", refused[trial.number])
            study.tell(trial.number, state=TrialState.FAIL)
            continue
        result = results[trial.number]
        storage.set_trial_user_attr(trial._trial_id, "scores", result["scores"])
        storage.set_trial_user_attr(trial._trial_id, "outcomes", [
            {k: o.get(k) for k in ("verdict", "finished", "diverged_at", "rms_error",
                                   "rms_error_last10s", "max_abs_v", "wall_s")}
            for o in result["outcomes"]])
        study.tell(trial.number, result["values"])
