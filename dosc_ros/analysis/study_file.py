"""Reading a study file: its fields checked, its runs validated, as a :class:`Study`.

A study file (YAML) names a base configuration, the methods, and the axes::

    name: example1-uncertainty
    base: {example: 1}            # or {config: params.yaml}, relative to the study file
    methods: [paper]
    duration: 30                  # optional, like dt, threshold (0.05) and worst (3)
    set: {deadzone.m: 1.0}        # optional: fixed values for every run
    grid:                         # optional: every combination of the axes is run
      tau: [0.02, 0.06, 0.1]      # a list sets the values ('tau': a constant delay)
      k: {scale: [0.5, 1, 2]}     # scale: the nominal value times each; offset: plus each
      plant_coefficients[K_m]: {linspace: [5, 15, 3]}
    random:                       # optional: draws, the same for every grid point and method
      samples: 20
      seed: 1
      include_nominal: true       # optional: also the unperturbed run (draw -1)
      parameters:
        plant_coefficients: {distribution: uniform, low: -0.2, high: 0.2, mode: relative}
        x0[0]: {distribution: normal, mean: 0, std: 0.05, mode: absolute}


The targets, axes and draws are those of :mod:`dosc_ros.analysis.study_design`; a bad field
raises a ``ConfigError`` naming it (``grid.tau[2]``, ``random.parameters.x0[0].std``). The
field readers (:func:`read_document`, :func:`read_base`, ``_number``...) serve the tuning
files too (:mod:`dosc_ros.analysis.tuning`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from ..core.config import example_config_path, load_suite_params
from ..core.methods import METHODS
from ..core.parameters import SPEC_BY_NAME, ConfigError
from ..core.simulator import Loop
from .criterion import TrackingCriterion
from .study_design import (AXIS_MODES, DISTRIBUTIONS, MAX_STUDY_RUNS, PERTURBATION_MODES, Axis,
                           Perturbation, Study, parse_target)

TOP_KEYS = ("name", "base", "methods", "duration", "dt", "threshold", "worst", "set", "grid",
            "random")


def _number(value, field_name: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(field_name, f"must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(field_name, f"must be > 0, got {value!r}")
    return float(value)


def _integer(value, field_name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(field_name, f"must be an integer >= {minimum}, got {value!r}")
    return value


def _mapping(value, field_name: str, keys: tuple, required: tuple = ()) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(field_name, f"must be a mapping, got {value!r}")
    for key in value:
        if key not in keys:
            raise ConfigError(f"{field_name}.{key}" if field_name else str(key),
                              f"unknown field (known: {', '.join(keys)})")
    for key in required:
        if key not in value:
            raise ConfigError(f"{field_name}.{key}" if field_name else key, "is required")
    return value


def _axis(text: str, spec) -> Axis:
    field_name = f"grid.{text}"
    target = parse_target(text, field_name)
    kind = SPEC_BY_NAME[target.name].kind
    if isinstance(spec, list):
        mode, values = "set", spec
    else:
        _mapping(spec, field_name, AXIS_MODES)
        given = [m for m in AXIS_MODES if m in spec]
        if len(given) != 1:
            raise ConfigError(field_name, f"give exactly one of {', '.join(AXIS_MODES)}, "
                                          f"got {given or 'none'}")
        mode, values = given[0], spec[given[0]]
        if mode == "linspace":
            if not (isinstance(values, list) and len(values) == 3):
                raise ConfigError(f"{field_name}.linspace", f"must be [start, stop, count], "
                                                            f"got {values!r}")
            start = _number(values[0], f"{field_name}.linspace[0]")
            stop = _number(values[1], f"{field_name}.linspace[1]")
            count = _integer(values[2], f"{field_name}.linspace[2]", 1)
            if count > MAX_STUDY_RUNS:
                raise ConfigError(f"{field_name}.linspace[2]", _too_many(count, "points"))
            mode, values = "set", [float(v) for v in np.linspace(start, stop, count)]
        elif mode == "values":
            mode = "set"
    if not isinstance(values, list) or not values:
        raise ConfigError(field_name, f"must be a non-empty list of values, got {values!r}")
    whole_array = kind == "double_array" and target.index is None
    clean = []
    for j, value in enumerate(values):
        where = f"{field_name}[{j}]"
        if mode != "set":
            if kind not in ("double", "double_array"):
                raise ConfigError(field_name, f"{mode} needs a number parameter; "
                                              f"{target.name} is a {kind}")
            clean.append(_number(value, where))
        elif kind == "double" or (kind == "double_array" and not whole_array):
            clean.append(_number(value, where))
        elif whole_array:
            if not isinstance(value, list):
                raise ConfigError(where, f"{target.name} is an array: each value must be a list "
                                         f"(or use scale/offset, or an [index]), got {value!r}")
            clean.append([_number(v, f"{where}[{i}]") for i, v in enumerate(value)])
        else:
            clean.append(value)
        if clean[-1] in clean[:-1]:
            raise ConfigError(where, f"{value!r} is given twice")
    return Axis(target, mode, tuple(clean))


def _perturbation(text: str, spec) -> Perturbation:
    field_name = f"random.parameters.{text}"
    target = parse_target(text, field_name)
    kind = SPEC_BY_NAME[target.name].kind
    if kind not in ("double", "double_array"):
        raise ConfigError(field_name, f"only number parameters can be perturbed; "
                                      f"{target.name} is a {kind}")
    _mapping(spec, field_name, ("distribution", "mode", "low", "high", "mean", "std"),
             required=("distribution", "mode"))
    distribution = spec["distribution"]
    if distribution not in DISTRIBUTIONS:
        raise ConfigError(f"{field_name}.distribution", f"unknown distribution "
                                                        f"{distribution!r}; known: "
                                                        f"{list(DISTRIBUTIONS)}")
    names = DISTRIBUTIONS[distribution]
    extra = [k for k in spec if k not in ("distribution", "mode") + names]
    if extra:
        raise ConfigError(f"{field_name}.{extra[0]}", f"is not an argument of {distribution} "
                                                      f"(it takes {', '.join(names)})")
    for name in names:
        if name not in spec:
            raise ConfigError(f"{field_name}.{name}", f"is required for {distribution}")
    a = _number(spec[names[0]], f"{field_name}.{names[0]}")
    b = _number(spec[names[1]], f"{field_name}.{names[1]}")
    if distribution == "uniform" and not a < b:
        raise ConfigError(f"{field_name}.high", f"must be > low ({a:g}), got {b:g}")
    if distribution == "normal" and not b > 0:
        raise ConfigError(f"{field_name}.std", f"must be > 0, got {b:g}")
    if spec["mode"] not in PERTURBATION_MODES:
        raise ConfigError(f"{field_name}.mode", f"must be relative (nominal * (1 + delta)) or "
                                                f"absolute (nominal + delta), got "
                                                f"{spec['mode']!r}")
    return Perturbation(target, distribution, (a, b), spec["mode"])


def read_document(path: Path, kind: str, fields: str) -> dict:
    """The YAML mapping of a study or tuning file; ConfigError named ``kind`` if unreadable."""
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(kind, f"cannot read {path}: {exc.strerror or exc}") from None
    except (yaml.YAMLError, ValueError) as exc:
        text = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        raise ConfigError(kind, f"{path} is not valid YAML: {text}") from None
    if not isinstance(document, dict):
        raise ConfigError(kind, f"{path}: expected a mapping ({fields})")
    return document


def read_base(document: dict, path: Path) -> tuple[str, str, dict]:
    """The base of a study or tuning file: ``base`` (an example or a params file relative to
    the file), ``duration``, ``dt`` and ``set``, as ``(config path, label, parameters)``.

    Raises
    ------
    ConfigError
        Naming the field (``base.example``, ``set.k``).
    """
    base_spec = _mapping(document["base"], "base", ("example", "config"))
    if len(base_spec) != 1:
        raise ConfigError("base", "give exactly one of example (1 or 2) or config (a params "
                                  "file)")
    if "example" in base_spec:
        if base_spec["example"] not in (1, 2) or isinstance(base_spec["example"], bool):
            raise ConfigError("base.example", f"must be 1 or 2, got {base_spec['example']!r}")
        config = example_config_path(base_spec["example"])
        label = f"Example {base_spec['example']}"
    else:
        if not isinstance(base_spec["config"], str):
            raise ConfigError("base.config", f"must be a file name, got {base_spec['config']!r}")
        config = (path.parent / base_spec["config"]).resolve()
        if not config.is_file():
            raise ConfigError("base.config", f"cannot read {config}: no such file")
        label = str(base_spec["config"])
    overrides = {}
    for key in ("duration", "dt"):
        if key in document:
            overrides[key] = _number(document[key], key, positive=True)
    fixed = document.get("set") or {}
    _mapping(fixed, "set", tuple(fixed))
    for name, value in fixed.items():
        if name not in SPEC_BY_NAME:
            raise ConfigError(f"set.{name}", "unknown parameter")
        overrides[name] = value
    try:
        base = load_suite_params(config, overrides)
    except ConfigError as exc:
        prefix = "set." if exc.name in fixed else ""
        raise ConfigError(f"{prefix}{exc.name}", str(exc).split(": ", 1)[1]) from None
    return str(config), label, base


def load_study(path) -> Study:
    """Read and check a study file; every run's parameters are validated too.

    Raises
    ------
    ConfigError
        Naming the field of the study file (``grid.tau[2]``,
        ``random.parameters.x0[0].std``) or the parameter that is wrong.
    """

    path = Path(path)
    document = read_document(path, "study", "name, base, methods, grid, random, ...")
    _mapping(document, "", TOP_KEYS, required=("base", "methods"))
    methods = document["methods"]
    if not (isinstance(methods, list) and methods):
        raise ConfigError("methods", f"must be a non-empty list of method names, got "
                                     f"{methods!r}")
    for j, method in enumerate(methods):
        if method not in METHODS:
            raise ConfigError(f"methods[{j}]", f"unknown method {method!r}; known: "
                                               f"{sorted(METHODS)}")
        if method in methods[:j]:
            raise ConfigError(f"methods[{j}]", f"{method!r} is given twice")
    config, label, base = read_base(document, path)
    threshold = _number(document.get("threshold", 0.05), "threshold", positive=True)
    worst = _integer(document.get("worst", 3), "worst", 0)
    grid = document.get("grid") or {}
    _mapping(grid, "grid", tuple(grid))
    axes = [_axis(str(text), spec) for text, spec in grid.items()]
    for j, axis in enumerate(axes):
        if axis.target in [other.target for other in axes[:j]]:
            raise ConfigError(f"grid.{axis.target.text}", "the same parameter is two axes")
    random = document.get("random")
    perturbations, samples, seed, include_nominal = [], 0, 0, False
    if random is not None:
        _mapping(random, "random", ("samples", "seed", "parameters", "include_nominal"),
                 required=("samples", "seed", "parameters"))
        samples = _integer(random["samples"], "random.samples", 1)
        if samples > MAX_STUDY_RUNS:
            raise ConfigError("random.samples", _too_many(samples, "draws"))
        include_nominal = random.get("include_nominal", False)
        if not isinstance(include_nominal, bool):
            raise ConfigError("random.include_nominal", f"must be true or false, got "
                                                        f"{include_nominal!r}")
        seed = _integer(random["seed"], "random.seed", 0)
        table = random["parameters"]
        if not isinstance(table, dict) or not table:
            raise ConfigError("random.parameters", "must map parameter names to "
                                                   "{distribution, mode, ...}")
        perturbations = [_perturbation(str(text), spec) for text, spec in table.items()]
    name = document.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise ConfigError("name", f"must be a non-empty string, got {name!r}")
    if not _plain_name(name):
        # The default folder is results/study/<name>: "../x" would write outside it.
        raise ConfigError("name", f"must be one plain file name (no /, \\, '..' or '.'; it "
                                  f"names the study's folder), got {name!r}")
    total = len(methods) * math.prod(len(axis.values) for axis in axes) * \
        max(1, samples + (1 if samples and include_nominal else 0))
    if total > MAX_STUDY_RUNS:
        raise ConfigError("study", _too_many(total, "runs (methods x grid points x draws)"))
    study = Study(name=name, source=str(path), base_config=str(config), base_label=label,
                  base=base, methods=list(methods), axes=axes, perturbations=perturbations,
                  samples=samples, seed=seed, include_nominal=include_nominal,
                  criterion=TrackingCriterion(threshold), worst=worst)
    check_buildable(study.runs())   # every run validated, and built once per kind, now
    return study


def _too_many(count: int, what: str) -> str:
    return (f"{count} {what}, more than the limit of {MAX_STUDY_RUNS} runs a study may have "
            "(each run's parameters are held in memory, about 7 KB a run)")


def _plain_name(name: str) -> bool:
    """One path component of its own: no separator, not ``.`` or ``..``, no NUL."""
    return (name not in (".", "..") and "/" not in name and "\\" not in name
            and "\0" not in name and name == name.strip())


def check_buildable(runs) -> None:
    """Build the loop (plant, actuator, controller) of the first run of each method and plant.

    Some rules are checked only when a controller is built (the predictor's
    identification phase needs a plant registered as open-loop stable): a study
    that breaks one is refused before anything runs, naming the parameter.
    """
    seen = set()
    for run in runs:
        kind = (run.method, run.params["plant"], bool(run.params.get("plant_coefficients")))
        if kind in seen:
            continue
        seen.add(kind)
        try:
            Loop(run.params)
        except ConfigError as exc:
            raise ConfigError(exc.name, f"{str(exc).split(': ', 1)[1]} (in the run "
                                        f"{run.describe()})") from None
        except ValueError as exc:
            raise ConfigError("study", f"the run {run.describe()} cannot be built: "
                                       f"{exc}") from None
