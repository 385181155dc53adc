"""What a gain search writes: the trials, the best parameters, the plots and ``tuning.md``.

- ``trials.parquet``: one row per trial (number, state, values, drawn
  parameters, each scenario's score, verdict and divergence time);
- ``best_params.yaml`` (the first scenario; ``best_params_scenario<j>.yaml``
  for the others): the best trial's complete parameters as a ROS 2 params
  file, which ``dosc-ros simulate --config`` and ``run --config`` accept and
  which reproduces the reported value exactly;
- ``optimization_history.png`` and ``param_importances.png``: Optuna's
  matplotlib visualizations (the importances need two complete trials and
  two parameters);
- ``tuning.md``: the design, the best trial and the table of the best trials.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pandas as pd

from ..core.config import write_params_file
from ..plotting import save_png
from .tuning import TuningSpec, finite_or_none

#: Trials listed in tuning.md.
TOP = 10


def best_trial(study):
    """The best complete trial: the minimum (of the first objective among the Pareto
    trials when there are several objectives); None if none completed."""
    from optuna.trial import TrialState
    done = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if not done:
        return None
    pool = study.best_trials if len(study.directions) > 1 else done
    return min(pool, key=lambda t: (t.values[0], t.number))


def trials_frame(spec: TuningSpec, study) -> pd.DataFrame:
    """One row per trial, in trial order."""
    rows = []
    for trial in study.get_trials(deepcopy=False):
        row = {"number": trial.number, "state": trial.state.name,
               "batch": trial.user_attrs.get("batch")}
        for j, name in enumerate(spec.objectives):
            row[name] = trial.values[j] if trial.values else None
        row.update({p.name: trial.params.get(p.name) for p in spec.parameters})
        outcomes = trial.user_attrs.get("outcomes") or []
        scores = trial.user_attrs.get("scores") or []
        for j, outcome in enumerate(outcomes):
            row[f"s{j}_score"] = scores[j][0] if j < len(scores) else None
            for key in ("verdict", "diverged_at", "rms_error_last10s", "max_abs_v"):
                row[f"s{j}_{key}"] = outcome.get(key)
        row["refused"] = trial.user_attrs.get("refused")
        row["interrupted"] = bool(trial.user_attrs.get("interrupted", False))
        rows.append(row)
    return pd.DataFrame(rows)


def _write_whole(path: Path, writer) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    writer(tmp)
    os.replace(tmp, path)
    return path


def best_params_paths(out_dir, scenarios: int) -> list[Path]:
    """Where the best parameters of each scenario are written."""
    out_dir = Path(out_dir)
    return [out_dir / ("best_params.yaml" if j == 0 else f"best_params_scenario{j}.yaml")
            for j in range(scenarios)]


def write_tuning_outputs(spec: TuningSpec, study, out_dir) -> tuple[str, list[Path]]:
    """Write every output; returns tuning.md's text and the paths written."""
    out_dir = Path(out_dir)
    frame = trials_frame(spec, study)
    written = [_write_whole(out_dir / "trials.parquet",
                            lambda p: frame.to_parquet(p, index=False))]
    best = best_trial(study)
    if best is not None:
        for j, (path, params) in enumerate(zip(best_params_paths(out_dir, len(spec.scenarios)),
                                               spec.trial_params(best.params))):
            outcome = best.user_attrs["outcomes"][j]
            written.append(write_params_file(path, params, comment=(
                f"Best trial {best.number} of the gain search {spec.name!r} ({spec.source}), "
                f"scenario {j}: {spec.scenario_labels[j]}.\n"
                f"score {best.user_attrs['scores'][j][0]!r}, verdict {outcome['verdict']}, "
                f"rms_error_last10s {outcome['rms_error_last10s']!r}.\n"
                f"reproduce: dosc-ros simulate --config {path}")))
    written += _plots(spec, study, out_dir)
    text = tuning_markdown(spec, study, frame, best, out_dir)
    written.append(_write_whole(out_dir / "tuning.md",
                                lambda p: p.write_text(text, encoding="utf-8")))
    return text, written


def _plots(spec: TuningSpec, study, out_dir: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import optuna.visualization.matplotlib as ovm
    from optuna.exceptions import ExperimentalWarning
    import warnings

    from optuna.trial import TrialState
    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if not complete:
        return []
    target = (lambda t: t.values[0]) if len(spec.objectives) > 1 else None
    name = spec.objectives[0]
    written = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExperimentalWarning)
        ax = ovm.plot_optimization_history(study, target=target, target_name=name)
        low, high = (f(t.values[0] for t in complete) for f in (min, max))
        if low > 0 and high > 10 * low:
            ax.set_yscale("log")      # finished runs' rms and divergence scores together
        ax.set_title(f"{spec.name}: optimization history ({name}; divergence scores > "
                     f"{spec.base['divergence_bound']:g})", fontsize=9)
        ax.figure.tight_layout()
        written.append(save_png(ax.figure, out_dir / "optimization_history.png", dpi=110))
        if len(complete) >= 2 and len(spec.parameters) >= 2:
            try:
                ax = ovm.plot_param_importances(study, target=target, target_name=name)
            except (RuntimeError, ValueError) as exc:   # e.g. every value the same
                print(f"note: no parameter-importance plot: {exc}")
            else:
                ax.figure.tight_layout()      # room for the parameter names
                written.append(save_png(ax.figure, out_dir / "param_importances.png",
                                        dpi=110))
    return written


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def tuning_markdown(spec: TuningSpec, study, frame: pd.DataFrame, best, out_dir: Path) -> str:
    """tuning.md: the design, the best trial with its command, the best trials' table."""
    lines = [f"# Gain search {spec.name}", "", *[f"{line}  " for line in spec.describe()], ""]
    counted = frame[(frame["state"] == "COMPLETE")
                    | ((frame["state"] == "FAIL") & ~frame["interrupted"])]
    lines.append(f"Trials: {len(counted)} of a budget of {spec.trials} "
                 f"({(frame['state'] == 'COMPLETE').sum()} complete, "
                 f"{frame['refused'].notna().sum()} refused by the schema, "
                 f"{frame['interrupted'].sum()} interrupted while asked, not counted).")
    lines.append("")
    if best is None:
        lines.append("No trial completed.")
        return "\n".join(lines) + "\n"
    drawn = ", ".join(f"{k} = {_cell(v)}" for k, v in best.params.items())
    lines += ["## Best trial", "", f"Trial {best.number}: {drawn}.", ""]
    for j, path in enumerate(best_params_paths(out_dir, len(spec.scenarios))):
        outcome = best.user_attrs["outcomes"][j]
        score = best.user_attrs["scores"][j][0]
        diverged = outcome["diverged_at"]
        when = "" if diverged is None else f", diverged at {_cell(diverged)} s"
        lines.append(f"- scenario {j} ({spec.scenario_labels[j]}): score {score!r}, verdict "
                     f"**{outcome['verdict']}**, rms_error_last10s "
                     f"{_cell(finite_or_none(outcome['rms_error_last10s']))}"
                     f"{when}"
                     f"; reproduce: `dosc-ros simulate --config {path}`")
    lines += ["", f"## The {min(TOP, len(frame))} best trials", ""]
    key = spec.objectives[0]
    top = frame[frame["state"] == "COMPLETE"].sort_values([key, "number"]).head(TOP)
    columns = ["number", *spec.objectives, *[p.name for p in spec.parameters],
               *[c for c in frame.columns if c.endswith(("_verdict", "_diverged_at",
                                                          "_rms_error_last10s"))]]
    lines.append("| " + " | ".join(columns) + " |")
    lines.append("|" + "---|" * len(columns))
    for _, row in top.iterrows():
        lines.append("| " + " | ".join(_cell(row[c]) for c in columns) + " |")
    lines += ["", "Scores: rms_error_last10s of a finished run; a diverged run scores "
              "divergence_bound + sum |reference amplitudes| + (T - t_d) / T (worse than any "
              "finished run, and the worse the earlier). Plots: optimization_history.png, "
              "param_importances.png; every trial: trials.parquet."]
    return "\n".join(lines) + "\n"
