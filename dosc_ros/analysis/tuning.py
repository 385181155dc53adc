"""Gain searches: any number parameters of a run, tuned by Optuna on the Dask engine.

A tuning file (YAML) names a base configuration (as a study file does), the
method, one or more scenarios, the search space, the objectives and the sampler::

    name: example1-pid-smoke
    base: {example: 1}            # or {config: params.yaml}, relative to the tuning file
    method: pid
    duration: 12                  # optional, like dt, set, threshold (0.05)
    scenarios:                    # optional (default: the base as it is)
      - {tau: 0.1}                # each: parameter -> value, as a study's grid values
      - {tau: 0.5, disturbance.source: parameters}
    parameters:                   # the search space
      pid.p: {low: 0.1, high: 1000, log: true}
      k: {low: 0.1, high: 10, log: true, mode: scale}   # the nominal value times a factor
      pid.antiwindup: {choices: [none, back_calculation]}
    objectives: [score]           # optional: score (default), rms_error, max_abs_v
    aggregate: mean               # over the scenarios: mean (default) or max
    sampler: {name: tpe, seed: 1} # tpe or cmaes (Optuna's TPESampler / CmaEsSampler);
                                  # startup_trials: TPE's random trials first (10)
    trials: 60                    # the budget (--trials overrides it)
    batch: 2                      # trials asked, run and told together (default 2)
    start: nominal                # optional: trial 0 is the base's own values (scale 1)

A parameter of the search space is a target of :mod:`dosc_ros.analysis.study_design`
(``pid.p``, ``k[0]``, ``tau``...); ``mode: scale`` multiplies the base value
(a whole array at once) by the drawn factor, ``set`` (the default) sets it;
``log: true`` draws on a log scale; ``integer: true`` draws integers.
``start: nominal`` makes trial 0 the base configuration itself (every scale
factor 1, every set parameter at its base value when that lies within its
bounds; the others drawn), so the best found is never worse than the
configuration the search starts from; ``start: {name: value, ...}`` gives
trial 0's values instead.

The score of one run (the ``score`` objective) is its ``rms_error_last10s``
when it finished; a run that diverged at ``t_d`` scores
``C + (T - t_d) / T`` with ``C = divergence_bound + sum |reference amplitudes|``,
above any finished run's rms (``|y| <= divergence_bound`` while it runs) and
the higher the earlier it diverged, so the search climbs out of divergent
regions. ``rms_error`` (the whole run) is scored the same way; ``max_abs_v``
is the largest command of a finished run, ``C_v (1 + (T - t_d) / T)`` for a
diverged one (``C_v = 1e300``). Over several scenarios the trial's value is
the mean (or max) of their scores.

Determinism and resumption: trials are asked, run on the engine and told in
batches of ``batch``, in trial order, each asked of a sampler seeded from the
spec's seed and the trial's number, so the same spec and seed give the same
trials whatever the number of workers. The Optuna study is kept in
``DIR/journal.log`` (a JournalStorage on a file): a search killed at any
moment and started again evaluates the trials it had asked but not told (its
last batch) and goes on; a trial is told once, and counted once. A trial
killed while it was being asked (its parameters only in part stored) is failed
with ``interrupted: true`` and not counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.methods import METHODS
from ..core.parameters import SPEC_BY_NAME, ConfigError, validate
from ..core.simulator import Loop
from .criterion import TrackingCriterion
from .study import execute
from .study_design import describe_point, format_value, parse_target, run_key
from .study_file import _integer, _mapping, _number, read_base, read_document

TOP_KEYS = ("name", "base", "method", "duration", "dt", "set", "threshold", "scenarios",
            "parameters", "objectives", "aggregate", "sampler", "trials", "batch", "start")
OBJECTIVES = ("score", "rms_error", "max_abs_v")
AGGREGATES = ("mean", "max")
SAMPLERS = ("tpe", "cmaes")
PARAMETER_KEYS = ("low", "high", "log", "mode", "integer", "choices")
JOURNAL = "journal.log"
#: The divergence ceiling of max_abs_v (commands are finite numbers below it).
MAX_V_CEILING = 1e300


@dataclass(frozen=True)
class SearchParameter:
    """One dimension of the search space."""

    target: object           # a study Target
    low: float | None = None
    high: float | None = None
    log: bool = False
    mode: str = "set"
    integer: bool = False
    choices: tuple | None = None

    @property
    def name(self) -> str:
        """The Optuna parameter name: the target, with ``(scale)`` when it scales."""
        return self.target.text if self.mode == "set" else f"{self.target.text} (scale)"

    def distribution(self):
        import optuna
        if self.choices is not None:
            return optuna.distributions.CategoricalDistribution(list(self.choices))
        if self.integer:
            return optuna.distributions.IntDistribution(int(self.low), int(self.high),
                                                        log=self.log)
        return optuna.distributions.FloatDistribution(self.low, self.high, log=self.log)

    def describe(self) -> str:
        if self.choices is not None:
            return f"{self.name} in {{{', '.join(map(format_value, self.choices))}}}"
        scale = "log" if self.log else "linear"
        kind = "integer" if self.integer else "real"
        return f"{self.name} in [{self.low:g}, {self.high:g}] ({kind}, {scale} scale)"

    def apply(self, params: dict, value) -> None:
        if self.mode == "set":
            self.target.assign(params, value)
            return
        current = self.target.current(params)
        self.target.assign(params, [v * value for v in current] if isinstance(current, list)
                           else current * value)


@dataclass
class TuningSpec:
    """A parsed, validated tuning file."""

    name: str
    source: str
    base_label: str
    base: dict
    method: str
    scenarios: list
    scenario_labels: list
    parameters: list
    objectives: list = field(default_factory=lambda: ["score"])
    aggregate: str = "mean"
    sampler: str = "tpe"
    seed: int = 0
    trials: int = 60
    batch: int = 2
    criterion: TrackingCriterion = field(default_factory=TrackingCriterion)
    start: dict | None = None
    startup_trials: int = 10

    def trial_params(self, values: dict) -> list[dict]:
        """Each scenario's validated parameters for the drawn ``values`` (name -> value).

        Raises
        ------
        ConfigError
            A drawn combination the schema refuses (naming the parameter).
        """
        out = []
        for scenario in self.scenarios:
            params = {k: (list(v) if isinstance(v, list) else v) for k, v in scenario.items()}
            for parameter in self.parameters:
                parameter.apply(params, values[parameter.name])
            out.append(validate(params))
        return out

    def make_sampler(self, number: int):
        """The sampler that asks trial ``number`` (seeded from the spec's seed and it)."""
        import optuna
        seed = int(np.random.SeedSequence([self.seed, number]).generate_state(1)[0] >> 1)
        if self.sampler == "cmaes":
            return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
        return optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                          n_startup_trials=self.startup_trials)

    def describe(self) -> list[str]:
        startup = f", {self.startup_trials} random trials first" if self.sampler == "tpe" else ""
        lines = [f"Tuning {self.name!r} ({self.source}): base {self.base_label}, method "
                 f"{self.method}; {self.base['duration']:g} s runs, dt "
                 f"{self.base['dt'] * 1e3:g} ms; {self.trials} trials in batches of "
                 f"{self.batch}, sampler {self.sampler} (seed {self.seed}{startup}).",
                 f"Objective(s): {', '.join(self.objectives)} ({self.aggregate} over "
                 f"{len(self.scenarios)} scenario(s)); criterion: {self.criterion.describe()}.",
                 "Scenarios: " + "; ".join(self.scenario_labels) + ".",
                 "Search space:"]
        lines += [f"  {p.describe()}" for p in self.parameters]
        if self.start is not None:
            lines.append("Trial 0: " + (", ".join(f"{k} = {format_value(v)}"
                                                  for k, v in self.start.items()) or
                                        "all drawn") + ".")
        return lines


def run_score(outcome: dict, params: dict, objective: str) -> float:
    """The score of one run's ``outcome`` for ``objective`` (the module docstring)."""
    duration = params["duration"]
    late = 0.0 if outcome["finished"] else \
        (duration - (outcome["diverged_at"] or 0.0)) / duration
    if objective == "max_abs_v":
        return float(outcome["max_abs_v"]) if outcome["finished"] else MAX_V_CEILING * (1 + late)
    ceiling = params["divergence_bound"] + sum(abs(a) for a in params["reference.amplitudes"])
    if not outcome["finished"]:
        return ceiling + late
    value = outcome["rms_error_last10s" if objective == "score" else "rms_error"]
    return float(value)


def evaluate_trial(task: tuple) -> dict:
    """Run one trial's scenarios (on a worker): ``(number, [params...], objectives,
    aggregate, threshold)`` -> its values and each scenario's outcome."""
    number, scenario_params, objectives, aggregate, threshold = task
    outcomes, scores = [], []
    for params in scenario_params:
        outcome = execute((run_key(params), params, threshold))
        outcomes.append(outcome)
        scores.append([run_score(outcome, params, name) for name in objectives])
    combine = max if aggregate == "max" else (lambda xs: float(np.mean(xs)))
    values = [combine([s[j] for s in scores]) for j in range(len(objectives))]
    return {"number": number, "values": values, "scores": scores, "outcomes": outcomes}


# --- reading a tuning file ------------------------------------------------------------------

def _search_parameter(text: str, spec) -> SearchParameter:
    field_name = f"parameters.{text}"
    target = parse_target(text, field_name)
    kind = SPEC_BY_NAME[target.name].kind
    _mapping(spec, field_name, PARAMETER_KEYS)
    if "choices" in spec:
        extra = [k for k in spec if k != "choices"]
        if extra:
            raise ConfigError(f"{field_name}.{extra[0]}", "choices takes no other field")
        choices = spec["choices"]
        if not (isinstance(choices, list) and choices):
            raise ConfigError(f"{field_name}.choices", f"must be a non-empty list, got "
                                                       f"{choices!r}")
        return SearchParameter(target, choices=tuple(choices))
    for key in ("low", "high"):
        if key not in spec:
            raise ConfigError(f"{field_name}.{key}", "is required (or give choices)")
    low = _number(spec["low"], f"{field_name}.low")
    high = _number(spec["high"], f"{field_name}.high")
    if not low < high:
        raise ConfigError(f"{field_name}.high", f"must be > low ({low:g}), got {high:g}")
    log = spec.get("log", False)
    integer = spec.get("integer", False)
    for key, value in (("log", log), ("integer", integer)):
        if not isinstance(value, bool):
            raise ConfigError(f"{field_name}.{key}", f"must be true or false, got {value!r}")
    if log and not low > 0:
        raise ConfigError(f"{field_name}.low", f"must be > 0 on a log scale, got {low:g}")
    mode = spec.get("mode", "set")
    if mode not in ("set", "scale"):
        raise ConfigError(f"{field_name}.mode", f"must be set or scale, got {mode!r}")
    whole_array = kind == "double_array" and target.index is None
    if kind not in ("double", "double_array", "integer"):
        raise ConfigError(field_name, f"{target.name} is a {kind}: give choices")
    if whole_array and mode != "scale":
        raise ConfigError(f"{field_name}.mode", f"{target.name} is an array: use mode: scale "
                                                "(or an [index])")
    if (integer or kind == "integer") and (mode == "scale" or not integer):
        raise ConfigError(f"{field_name}.integer", f"{target.name} takes integers: "
                                                   "integer: true, mode: set")
    if integer and not (float(low).is_integer() and float(high).is_integer()):
        raise ConfigError(f"{field_name}.low", "integer bounds must be whole numbers")
    return SearchParameter(target, low, high, log, mode, integer)


def _scenario(j: int, spec, base: dict) -> tuple[dict, str]:
    field_name = f"scenarios[{j}]"
    if not isinstance(spec, dict):
        raise ConfigError(field_name, f"must be a mapping parameter -> value, got {spec!r}")
    params = {k: (list(v) if isinstance(v, list) else v) for k, v in base.items()}
    for text, value in spec.items():
        target = parse_target(str(text), f"{field_name}.{text}")
        try:
            target.assign(params, value)
        except ConfigError as exc:
            raise ConfigError(f"{field_name}.{text}", str(exc).split(": ", 1)[1]) from None
    try:
        params = validate(params)
    except ConfigError as exc:
        raise ConfigError(f"{field_name}.{exc.name}", str(exc).split(": ", 1)[1]) from None
    label = ", ".join(f"{k} = {format_value(v)}" for k, v in spec.items()) or "the base"
    return params, label


def _start(value, parameters: list, base: dict) -> dict | None:
    """Trial 0's values: None, ``nominal`` (the base's) or a mapping name -> value."""
    if value is None:
        return None
    if value == "nominal":
        start = {}
        for p in parameters:
            nominal = 1.0 if p.mode == "scale" else p.target.current(base)
            if p.choices is not None:
                if nominal in p.choices:
                    start[p.name] = nominal
            elif isinstance(nominal, (int, float)) and p.low <= nominal <= p.high:
                start[p.name] = nominal
        return start
    if not isinstance(value, dict):
        raise ConfigError("start", f"must be nominal or a mapping name -> value, got {value!r}")
    names = {p.name: p for p in parameters}
    for name, item in value.items():
        if name not in names:
            raise ConfigError(f"start.{name}", f"is not a parameter of the search (known: "
                                               f"{', '.join(names)})")
        if not names[name].distribution()._contains(
                names[name].distribution().to_internal_repr(item)):
            raise ConfigError(f"start.{name}", f"{item!r} is outside its search space")
    return dict(value)


def load_tuning(path, trials: int | None = None, tau: float | None = None) -> TuningSpec:
    """Read and check a tuning file (the nominal draw of each scenario is validated too).

    ``trials`` replaces the file's budget; ``tau`` the delay of every scenario (a
    constant delay, as ``simulate --tau``), e.g. to run one file at several delays.

    Raises
    ------
    ConfigError
        Naming the field of the tuning file (``parameters.pid.p.low``) or the parameter.
    """
    path = Path(path)
    document = read_document(path, "tuning", "name, base, method, parameters, ...")
    _mapping(document, "", TOP_KEYS, required=("base", "method", "parameters"))
    method = document["method"]
    if method not in METHODS:
        raise ConfigError("method", f"unknown method {method!r}; known: {sorted(METHODS)}")
    _, label, base = read_base(document, path)
    base["method"] = method
    base = validate(base)
    threshold = _number(document.get("threshold", 0.05), "threshold", positive=True)
    scenario_specs = document.get("scenarios") or [{}]
    if not isinstance(scenario_specs, list):
        raise ConfigError("scenarios", f"must be a list of mappings, got {scenario_specs!r}")
    if tau is not None:
        tau = _number(tau, "--tau")
        scenario_specs = [{**{k: v for k, v in s.items() if k != "tau"}, "tau": tau}
                          if isinstance(s, dict) else s for s in scenario_specs]
    scenarios, labels = zip(*(_scenario(j, s, base) for j, s in enumerate(scenario_specs)))
    table = document["parameters"]
    if not isinstance(table, dict) or not table:
        raise ConfigError("parameters", "must map parameter names to {low, high, ...} or "
                                        "{choices}")
    parameters = [_search_parameter(str(text), spec) for text, spec in table.items()]
    names = [p.name for p in parameters]
    if len(set(names)) != len(names):
        raise ConfigError("parameters", "a parameter is given twice")
    objectives = document.get("objectives", ["score"])
    if not (isinstance(objectives, list) and objectives):
        raise ConfigError("objectives", f"must be a non-empty list of {OBJECTIVES}")
    for j, name in enumerate(objectives):
        if name not in OBJECTIVES or name in objectives[:j]:
            raise ConfigError(f"objectives[{j}]", f"must be one of {OBJECTIVES}, once each; "
                                                  f"got {name!r}")
    aggregate = document.get("aggregate", "mean")
    if aggregate not in AGGREGATES:
        raise ConfigError("aggregate", f"must be one of {AGGREGATES}, got {aggregate!r}")
    sampler = _mapping(document.get("sampler", {}), "sampler", ("name", "seed",
                                                                "startup_trials"))
    startup = _integer(sampler.get("startup_trials", 10), "sampler.startup_trials", 0)
    sampler_name = sampler.get("name", "tpe")
    if sampler_name not in SAMPLERS:
        raise ConfigError("sampler.name", f"must be one of {SAMPLERS}, got {sampler_name!r}")
    if sampler_name == "cmaes" and len(objectives) > 1:
        raise ConfigError("sampler.name", "cmaes optimizes one objective; use tpe for several")
    seed = _integer(sampler.get("seed", 0), "sampler.seed", 0)
    budget = _integer(document.get("trials", 60), "trials", 1)
    if trials is not None:
        budget = _integer(trials, "--trials", 1)
    batch = _integer(document.get("batch", 2), "batch", 1)
    name = document.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise ConfigError("name", f"must be a non-empty string, got {name!r}")
    start = _start(document.get("start"), parameters, scenarios[0])
    spec = TuningSpec(name=name, source=str(path), base_label=label, base=base, method=method,
                      scenarios=list(scenarios), scenario_labels=list(labels),
                      parameters=parameters, objectives=list(objectives), aggregate=aggregate,
                      sampler=sampler_name, seed=seed, trials=budget, batch=batch,
                      criterion=TrackingCriterion(threshold), start=start,
                      startup_trials=startup)
    for j, params in enumerate(spec.scenarios):      # each scenario built once, now
        try:
            Loop(params)
        except (ConfigError, ValueError) as exc:
            raise ConfigError(f"scenarios[{j}]", f"cannot be built: {exc}") from None
    return spec


def describe_trial(spec: TuningSpec, values: dict) -> str:
    """One line naming a trial's drawn values."""
    return describe_point(spec.method, {k: values[k] for k in sorted(values)}, None)


def finite_or_none(value):
    """``value`` as a float, or None if it is not a finite number."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None
