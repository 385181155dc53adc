"""Robustness studies: grids and random perturbations of any parameter, run on the engine.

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

A target is a parameter of :mod:`dosc_ros.core.parameters` (its dotted name),
optionally one entry of an array (``x0[0]``; ``plant_coefficients`` entries
also by name, ``plant_coefficients[a6]``). ``relative`` draws ``delta`` and
sets ``nominal * (1 + delta)``; ``absolute`` sets ``nominal + delta``; an
array without an index gets one draw per entry. Draw ``i`` comes from
``numpy.random.default_rng([seed, i])``, so adding samples keeps the earlier ones.

Each run is a complete validated parameter set with a stable key (a hash of
it), executed by :func:`execute` on a worker: the same parameters give the
same key and, bit for bit, the same numbers, on any worker or in this process.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..core.builders import make_plant_from_params
from ..core.config import example_config_path, load_suite_params
from ..core.methods import METHODS
from ..core.parameters import SPEC_BY_NAME, ConfigError, validate
from ..core.plant_registry import declared_coefficients
from ..core.open_loop import open_loop_escape_time
from ..core.simulator import Loop, simulate, summarise
from .criterion import TrackingCriterion

#: The figures each run reports (besides its key, method, coordinates and perturbed values).
SUMMARY_FIELDS = ("verdict", "finished", "diverged_at", "rms_error", "rms_error_last10s",
                  "max_abs_error_last10s", "max_abs_v", "steps", "escape_time", "diagnosis",
                  "wall_s")

#: The most runs a study may have: each run's parameter set is held in memory (measured about
#: 7 KB: 0.7 GB at the limit) and each run takes seconds to minutes of a core.
MAX_STUDY_RUNS = 100_000

TOP_KEYS = ("name", "base", "methods", "duration", "dt", "threshold", "worst", "set", "grid",
            "random")
AXIS_MODES = ("values", "scale", "offset", "linspace")
DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std")}
PERTURBATION_MODES = ("relative", "absolute")
_TARGET = re.compile(r"^([A-Za-z_][A-Za-z0-9_.]*)(?:\[([A-Za-z0-9_]+)\])?$")


@dataclass(frozen=True)
class Target:
    """A parameter, or one entry of an array parameter.

    Attributes
    ----------
    text : str
        As the study file wrote it (``x0[0]``, ``tau``).
    name : str
        The schema name (``tau`` becomes ``tau.offset``).
    index : int or str or None
        The entry: an int, a plant coefficient's name, or None (the whole value).
    """

    text: str
    name: str
    index: int | str | None = None

    def position(self, params: dict) -> int | None:
        """The entry's integer position in ``params`` (None: the whole value)."""
        if self.index is None or isinstance(self.index, int):
            return self.index
        names = list(declared_coefficients(params.get("plant")))
        if self.index not in names:
            raise ConfigError(self.text, f"plant {params.get('plant')!r} has no coefficient "
                                         f"{self.index!r}; it has {names}")
        return names.index(self.index)

    def current(self, params: dict):
        """The value this target has in ``params`` (a plant's nominal coefficients if unset)."""
        value = params[self.name]
        if self.name == "plant_coefficients" and not value:
            value = list(declared_coefficients(params.get("plant")).values())
        position = self.position(params)
        if position is None:
            return list(value) if isinstance(value, list) else value
        if position >= len(value):
            raise ConfigError(self.text, f"index {position} is out of range: {self.name} has "
                                         f"{len(value)} entries")
        return value[position]

    def assign(self, params: dict, value) -> None:
        """Set this target in ``params`` (in place)."""
        if self.text == "tau":
            params["tau.amplitude"] = 0.0
        position = self.position(params)
        if position is None:
            params[self.name] = value
            return
        array = list(self.current_array(params))
        if position >= len(array):
            raise ConfigError(self.text, f"index {position} is out of range: {self.name} has "
                                         f"{len(array)} entries")
        array[position] = value
        params[self.name] = array

    def current_array(self, params: dict) -> list:
        whole = Target(self.text, self.name, None)
        return whole.current(params)

    def columns(self, params: dict) -> dict:
        """``{column name: value}`` of this target in ``params`` (arrays: one per entry)."""
        value = self.current(params)
        if not isinstance(value, list):
            return {self.text: value}
        names = list(range(len(value)))
        if self.name == "plant_coefficients":
            names = list(declared_coefficients(params.get("plant"))) or names
        return {f"{self.name}[{j}]": v for j, v in zip(names, value)}


def parse_target(text, field_name: str) -> Target:
    """A :class:`Target` from ``tau``, ``deadzone.b_r``, ``x0[1]``, ``plant_coefficients[a6]``."""
    if not isinstance(text, str):
        raise ConfigError(field_name, f"a parameter name must be a string, got {text!r}")
    if text == "tau":
        return Target("tau", "tau.offset", None)
    match = _TARGET.match(text)
    if not match:
        raise ConfigError(field_name, f"{text!r} is not a parameter name (NAME or NAME[INDEX])")
    name, index = match.group(1), match.group(2)
    spec = SPEC_BY_NAME.get(name)
    if spec is None:
        raise ConfigError(field_name, f"unknown parameter {name!r} (known: "
                                      f"{', '.join(sorted(SPEC_BY_NAME))}, and tau)")
    if name == "method":
        raise ConfigError(field_name, "the methods are given by 'methods', not as an axis")
    if index is not None:
        if spec.kind != "double_array":
            raise ConfigError(field_name, f"{name} is a {spec.kind}, not an array: no [index]")
        if index.isdigit():
            index = int(index)
        elif name != "plant_coefficients":
            raise ConfigError(field_name, f"the index of {name} must be an integer, got "
                                          f"{index!r}")
    return Target(text, name, index)


@dataclass(frozen=True)
class Axis:
    """One grid axis: a target and the values it takes (set, or scaling/offsetting it)."""

    target: Target
    mode: str
    values: tuple

    @property
    def label(self) -> str:
        """The axis's column name: the target, with the mode when not set directly."""
        return self.target.text if self.mode == "set" else f"{self.target.text} ({self.mode})"

    def apply(self, params: dict, value) -> None:
        if self.mode == "set":
            self.target.assign(params, list(value) if isinstance(value, list) else value)
            return
        current = self.target.current(params)
        if self.mode == "scale":
            new = [v * value for v in current] if isinstance(current, list) else current * value
        else:
            new = [v + value for v in current] if isinstance(current, list) else current + value
        self.target.assign(params, new)


@dataclass(frozen=True)
class Perturbation:
    """A random perturbation of one target."""

    target: Target
    distribution: str
    arguments: tuple
    mode: str

    def draw(self, rng: np.random.Generator, size: int) -> np.ndarray:
        a, b = self.arguments
        if self.distribution == "uniform":
            return rng.uniform(a, b, size)
        return rng.normal(a, b, size)

    def apply(self, params: dict, rng: np.random.Generator) -> None:
        current = self.target.current(params)
        values = current if isinstance(current, list) else [current]
        deltas = self.draw(rng, len(values))
        if self.mode == "relative":
            new = [float(v * (1.0 + d)) for v, d in zip(values, deltas)]
        else:
            new = [float(v + d) for v, d in zip(values, deltas)]
        self.target.assign(params, new if isinstance(current, list) else new[0])


@dataclass
class Study:
    """A parsed, validated study file.

    Attributes
    ----------
    name, source : str
        The study's name and the file it came from.
    base_config : str
        The params file every run starts from.
    base : dict
        Its validated parameters with ``duration``, ``dt`` and ``set`` applied.
    methods : list of str
    axes : list of Axis
    perturbations : list of Perturbation
    samples, seed : int
        Random draws per grid point and method (0: none), and their seed.
    include_nominal : bool
        Also run the unperturbed configuration at each grid point (draw -1).
    criterion : TrackingCriterion
    worst : int
        Worst cases listed per method.
    """

    name: str
    source: str
    base_config: str
    base_label: str
    base: dict
    methods: list
    axes: list = field(default_factory=list)
    perturbations: list = field(default_factory=list)
    samples: int = 0
    seed: int = 0
    include_nominal: bool = False
    criterion: TrackingCriterion = field(default_factory=TrackingCriterion)
    worst: int = 3

    def runs(self) -> list["StudyRun"]:
        """Every run: methods x grid points x draws, each a full validated parameter set."""
        points = list(itertools.product(*(axis.values for axis in self.axes)))
        draws = list(range(self.samples)) if self.samples else [None]
        if self.samples and self.include_nominal:
            draws.insert(0, None)
        runs, keys = [], set()
        for method in self.methods:
            for point in points:
                for sample in draws:
                    run = self._run(method, point, sample)
                    if run.key in keys:
                        raise ConfigError("grid", f"two runs have the same parameters "
                                                  f"({run.describe()}): a value is repeated")
                    keys.add(run.key)
                    runs.append(run)
        return runs

    def _run(self, method: str, point: tuple, sample: int | None) -> "StudyRun":
        params = {name: (list(v) if isinstance(v, list) else v) for name, v in self.base.items()}
        params["method"] = method
        coordinates = {}
        for axis, value in zip(self.axes, point):
            coordinates[axis.label] = value
            with _field_prefix("grid", axis.target):
                axis.apply(params, value)
        if sample is not None:
            rng = np.random.default_rng([self.seed, sample])
            for perturbation in self.perturbations:
                with _field_prefix("random.parameters", perturbation.target):
                    perturbation.apply(params, rng)
        where = describe_point(method, coordinates, sample)
        try:
            params = validate(params)
        except ConfigError as exc:
            raise ConfigError(exc.name, f"{str(exc).split(': ', 1)[1]} (in the run {where}; "
                                        "narrow the axis or the perturbation)") from None
        perturbed = {}
        for axis in self.axes:
            if axis.mode != "set":      # the value a scale or offset gave
                perturbed.update(axis.target.columns(params))
        for perturbation in self.perturbations:     # the nominal run: the nominal values
            perturbed.update(perturbation.target.columns(params))
        return StudyRun(run_key(params), method, coordinates, sample, perturbed, params)

    def describe(self) -> list[str]:
        """The study's design, one line per element."""
        lines = [f"Study {self.name!r} ({self.source}): base {self.base_label}, methods "
                 f"{', '.join(self.methods)}; {self.base['duration']:g} s runs, dt "
                 f"{self.base['dt'] * 1e3:g} ms.",
                 f"Criterion: {self.criterion.describe()}."]
        for axis in self.axes:
            lines.append(f"Grid axis {axis.label}: {', '.join(map(format_value, axis.values))}.")
        if self.samples:
            nominal = ", and the nominal run (draw -1)" if self.include_nominal else ""
            lines.append(f"Random: {self.samples} draws (seed {self.seed}){nominal}, the same "
                         "at every grid point and for every method:")
            for p in self.perturbations:
                a, b = DISTRIBUTIONS[p.distribution]
                lines.append(f"  {p.target.text}: {p.mode} {p.distribution}({a} "
                             f"{p.arguments[0]:g}, {b} {p.arguments[1]:g})")
        return lines


@contextmanager
def _field_prefix(section: str, target: Target):
    """Re-raise a target's ConfigError under the study file's field (``grid.x0[7]``)."""
    try:
        yield
    except ConfigError as exc:
        if exc.name != target.text:
            raise
        raise ConfigError(f"{section}.{target.text}", str(exc).split(": ", 1)[1]) from None


@dataclass(frozen=True)
class StudyRun:
    """One run of a study: its key, where it sits in the study, its parameters."""

    key: str
    method: str
    coordinates: dict
    sample: int | None
    perturbed: dict
    params: dict

    def describe(self) -> str:
        return describe_point(self.method, self.coordinates, self.sample)

    def row(self) -> dict:
        """The run's identifying columns (before its outcome)."""
        return {"key": self.key, "method": self.method,
                "sample": -1 if self.sample is None else self.sample,
                **self.coordinates, **self.perturbed}


def format_value(value) -> str:
    """A grid value as printed: ``0.02``, ``example2``, ``[1, 2]``."""
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return "[" + ", ".join(map(format_value, value)) + "]"
    return str(value)


def describe_point(method: str, coordinates: dict, sample: int | None) -> str:
    parts = [f"method {method}"] + [f"{k} = {format_value(v)}" for k, v in coordinates.items()]
    if sample is not None:
        parts.append(f"sample {sample}")
    return ", ".join(parts)


def run_key(params: dict) -> str:
    """A stable key of a run: the hash of its complete parameter set (exact floats)."""
    text = json.dumps(params, sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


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


# --- reading a study file -------------------------------------------------------------------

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


# --- running a study, resumably -------------------------------------------------------------

JOURNAL = "runs.jsonl"


_NUMBER, _NULL_NUMBER = (int, float), (int, float, type(None))
#: The fields of a journal line (:func:`execute`) and the JSON types each may hold: a line
#: with another field or type (bool is not a number here) is not taken.
JOURNAL_SCHEMA = {
    "key": (str,), "tau": _NUMBER, "tau_constant": (bool,), "verdict": (str,),
    "finished": (bool,), "diverged_at": _NULL_NUMBER, "rms_error": _NULL_NUMBER,
    "rms_error_last10s": _NULL_NUMBER, "max_abs_error_last10s": _NULL_NUMBER,
    "max_abs_v": _NULL_NUMBER, "steps": (int,), "escape_time": _NULL_NUMBER,
    "diagnosis": (str, type(None)), "wall_s": _NULL_NUMBER,
}
JOURNAL_REQUIRED = ("key", "tau", "verdict")


def journal_entry_error(entry) -> str | None:
    """Why a decoded journal line is not a run's outcome (:data:`JOURNAL_SCHEMA`), or None."""
    if not isinstance(entry, dict):
        return f"not an object: {type(entry).__name__}"
    for name in JOURNAL_REQUIRED:
        if name not in entry:
            return f"no {name!r}"
    for name, value in entry.items():
        allowed = JOURNAL_SCHEMA.get(name)
        if allowed is None:
            return f"unknown field {name!r}"
        if not isinstance(value, allowed) or (isinstance(value, bool)
                                              and bool not in allowed):
            return f"{name!r} is a {type(value).__name__}"
    return None


def read_journal(path) -> dict:
    """``{key: outcome}`` of the runs a journal holds (:func:`read_journal_counted`)."""
    return read_journal_counted(path)[0]


def read_journal_counted(path) -> tuple[dict, int]:
    """``({key: outcome}, bad)``: the runs a journal holds and the number of lines skipped,
    those that are not JSON (a torn last line) or not an outcome of :data:`JOURNAL_SCHEMA`
    (valid JSON of another shape or type, which would break the results table)."""
    done, bad = {}, 0
    path = Path(path)
    if not path.is_file():
        return done, bad
    with open(path, encoding="utf-8", errors="replace") as stream:
        for line in stream:
            if not line.strip():
                continue
            try:
                outcome = json.loads(line)
            except ValueError:
                bad += 1
                continue
            if journal_entry_error(outcome) is not None:
                bad += 1
                continue
            done[outcome["key"]] = outcome
    return done, bad


def run_study(study: Study, out_dir, engine, label: str | None = None) -> tuple[list, dict]:
    """Run every run of ``study`` not already in ``out_dir``'s journal; return all rows.

    Each outcome is appended to ``out_dir/runs.jsonl`` (flushed and synced) as
    it comes, so a study interrupted and restarted skips the runs it has: a
    run is identified by its key, the hash of its parameters.

    Returns
    -------
    rows : list of dict
        One row per run of the study (study order): its identifying columns
        (:meth:`StudyRun.row`) and its figures (:data:`SUMMARY_FIELDS`).
    counts : dict
        ``runs``, ``reused`` (found in the journal), ``ran``, ``foreign`` (journal
        entries of no run of this study, ignored), ``bad`` (lines skipped: not JSON, or
        not of :data:`JOURNAL_SCHEMA`; the runs they were are run again).
    """

    runs = study.runs()
    journal = Path(out_dir) / JOURNAL
    done, bad = read_journal_counted(journal)
    keys = {run.key for run in runs}
    foreign = sum(1 for key in done if key not in keys)
    todo = [run for run in runs if run.key not in done]
    reused = len(runs) - len(todo)
    if journal.is_symlink():      # appending would write through it into another file
        raise ConfigError("--out", f"{journal} is a symlink, not a journal of dosc-ros; "
                                   "remove it (its target is left alone) or choose another "
                                   "folder")
    fd = os.open(journal, os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "a+", encoding="utf-8") as stream:
        stream.seek(0, os.SEEK_END)
        if stream.tell() > 0:
            stream.seek(stream.tell() - 1)
            if stream.read(1) != "\n":
                stream.write("\n")     # a line torn by an interruption ends here

        def record(_index, outcome):
            stream.write(json.dumps(outcome) + "\n")
            stream.flush()
            os.fsync(stream.fileno())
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
