"""A study's design: its targets, grid axes and random perturbations, and the runs they make.

A target is a parameter of :mod:`dosc_ros.core.parameters` (its dotted name),
optionally one entry of an array (``x0[0]``; ``plant_coefficients`` entries
also by name, ``plant_coefficients[a6]``). ``relative`` draws ``delta`` and
sets ``nominal * (1 + delta)``; ``absolute`` sets ``nominal + delta``; an
array without an index gets one draw per entry. Draw ``i`` comes from
``numpy.random.default_rng([seed, i])``, so adding samples keeps the earlier ones.

Each run is a complete validated parameter set with a stable key (:func:`run_key`, a hash
of it): the same parameters give the same key and, bit for bit, the same numbers, on any
worker or in this process. :mod:`dosc_ros.analysis.study_file` reads a study file into a
:class:`Study`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ..core.parameters import SPEC_BY_NAME, ConfigError, validate
from ..core.plant_registry import declared_coefficients
from .criterion import TrackingCriterion

#: The most runs a study may have: each run's parameter set is held in memory (measured about
#: 7 KB: 0.7 GB at the limit) and each run takes seconds to minutes of a core.
MAX_STUDY_RUNS = 100_000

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
