"""Property-based tests (hypothesis) over the configuration validator and the loader.

- Any configuration that breaks a rule is refused with a ConfigError naming the parameter.
  Rules per parameter are taken from the specs themselves (kind, positive, minimum, choices,
  length), so parameters other developers add are covered too; the cross-parameter rules
  (b_l < 0, duration >= dt, the design conditions on h and g, the delay's sign and slope,
  equal reference lengths) have their own generators.
- Any valid configuration is accepted, unchanged.
- No input crashes the loader: arbitrary text and arbitrary YAML documents written to a
  file, and arbitrary values for every parameter, give a ConfigError or a valid result,
  never another exception.
"""

import math

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.parameters import SPEC_BY_NAME, ConfigError, all_specs, validate

BASE = load_suite_params(example_config_path(1))          # valid, n = 3
N = BASE["n"]
PROFILE = settings(deadline=None, max_examples=100,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
not_a_number = st.one_of(st.text(max_size=5), st.none(), st.booleans(),
                         st.lists(finite, max_size=2), st.dictionaries(st.text(max_size=2),
                                                                      finite, max_size=1))
anything = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12)


def _want_length(spec):
    return None if spec.length is None else (N if spec.length == "n" else N - 1)


def _valid_entry(spec):
    return st.floats(min_value=1e-3, max_value=1e3) if spec.positive else \
        st.floats(min_value=-1e3, max_value=1e3)


@st.composite
def broken_parameter(draw):
    """``(overrides, name the error must carry)`` breaking one parameter's own rule."""
    spec = draw(st.sampled_from([s for s in all_specs() if s.name != "n"]))
    name = spec.name
    if spec.kind == "double":
        options = [non_finite, not_a_number.filter(lambda v: not isinstance(v, (int, float))
                                                   or isinstance(v, bool))]
        if spec.positive:
            options.append(st.floats(max_value=0.0, allow_nan=False))
        if spec.minimum is not None:
            options.append(st.floats(max_value=spec.minimum, exclude_max=True,
                                     allow_nan=False))
        return {name: draw(st.one_of(*options))}, name
    if spec.kind == "integer":
        options = [st.floats(), st.text(max_size=3), st.booleans(), st.none()]
        if spec.minimum is not None:
            options.append(st.integers(max_value=int(spec.minimum) - 1))
        return {name: draw(st.one_of(*options))}, name
    if spec.kind == "string":
        options = [st.one_of(st.integers(), st.floats(), st.none(), st.booleans(),
                             st.lists(st.text(max_size=2), max_size=2))]
        known = spec.choices
        if known is None and name in ("plant", "method"):
            from dosc_ros.core.common_params import plant_names
            from dosc_ros.core.param_registry import method_names
            known = plant_names() if name == "plant" else method_names()
        if known is not None:
            options.append(st.text(max_size=12).filter(lambda v: v not in known))
        return {name: draw(st.one_of(*options))}, name
    if spec.kind == "bool":
        return {name: draw(st.one_of(st.integers(), st.floats(), st.text(max_size=3),
                                     st.none()))}, name
    if spec.kind == "string_array":
        # Not a list, or a list with an entry that is not a string: refused, naming it.
        return {name: draw(st.one_of(
            st.text(max_size=4), finite, st.none(), st.booleans(),
            st.lists(st.one_of(finite, st.none(), st.booleans()), min_size=1,
                     max_size=3)))}, name
    # double_array
    length = _want_length(spec) or len(BASE[name]) or 1
    value = draw(st.lists(_valid_entry(spec), min_size=length, max_size=length))
    how = draw(st.sampled_from(["type", "entry"] + (["sign"] if spec.positive else [])
                               + (["length"] if spec.length else [])))
    if how == "type":
        return {name: draw(st.one_of(st.text(max_size=4), finite, st.none(),
                                     st.booleans()))}, name
    index = draw(st.integers(0, length - 1))
    if how == "entry":
        value[index] = draw(st.one_of(non_finite, st.text(max_size=2), st.none(),
                                      st.booleans(), st.lists(finite, max_size=1)))
        return {name: value}, f"{name}[{index}]"
    if how == "sign":
        value[index] = draw(st.floats(max_value=0.0, allow_nan=False, allow_infinity=False))
        return {name: value}, name
    wrong = draw(st.integers(0, 6).filter(lambda k: k != length))
    return {name: (value * 7)[:wrong]}, name


@st.composite
def broken_cross_rule(draw):
    """``(overrides, name)`` breaking one of the cross-parameter rules."""
    rule = draw(st.sampled_from(["b_l", "duration", "design", "tau_sign", "tau_slope",
                                 "reference"]))
    if rule == "b_l":
        return {"deadzone.b_l": draw(st.floats(min_value=0.0, max_value=1e6))}, "deadzone.b_l"
    if rule == "duration":
        dt = draw(st.floats(min_value=1e-6, max_value=1.0))
        duration = draw(st.floats(min_value=0.0, max_value=dt, exclude_min=True,
                                  exclude_max=True))
        return {"dt": dt, "duration": duration}, "duration"
    if rule == "design":
        g = draw(st.lists(st.floats(min_value=-10, max_value=10), min_size=N - 1,
                          max_size=N - 1))
        bounds = [abs(1 - g[0]) / 2] + [(abs(1 - g[i]) + abs(1 - g[i - 1])) / 2
                                        for i in range(1, N - 1)] + [abs(1 - g[-1]) / 2]
        h = [b + draw(st.floats(min_value=1e-3, max_value=10)) for b in bounds]
        i = draw(st.integers(0, N - 1))
        assume(bounds[i] > 0)
        h[i] = bounds[i] * draw(st.floats(min_value=1e-3, max_value=1.0))   # h_i <= bound
        return {"h": h, "g": g}, "h"
    if rule == "tau_sign":
        offset = draw(st.floats(min_value=0.0, max_value=10.0))
        amplitude = draw(st.floats(min_value=offset, max_value=20.0, exclude_min=True))
        sign = draw(st.sampled_from([1.0, -1.0]))
        return {"tau.offset": offset, "tau.amplitude": sign * amplitude,
                "tau.frequency": 0.0}, "tau.amplitude"
    if rule == "tau_slope":
        amplitude = draw(st.floats(min_value=0.01, max_value=5.0))
        frequency = draw(st.floats(min_value=1.0 / amplitude, max_value=1e3))
        assume(amplitude * frequency >= 1)          # 1 / a rounded may fall a hair short
        return {"tau.offset": amplitude + 1.0, "tau.amplitude": amplitude,
                "tau.frequency": -frequency if draw(st.booleans()) else frequency}, \
            "tau.amplitude"
    lengths = draw(st.lists(st.integers(1, 4), min_size=3, max_size=3).filter(
        lambda ls: len(set(ls)) > 1))
    names = ("reference.amplitudes", "reference.frequencies", "reference.phases")
    return {name: [0.1] * k for name, k in zip(names, lengths)}, "reference.phases"


def _refusal(overrides):
    # What load_suite_params does after reading the file (Example 1's, parsed once).
    with pytest.raises(ConfigError) as caught:
        validate({**BASE, **overrides})
    return caught.value


@PROFILE
@given(broken_parameter())
def test_a_parameter_breaking_its_rule_is_refused_naming_it(case):
    overrides, name = case
    error = _refusal(overrides)
    assert error.name == name, f"{overrides} -> {error}"
    assert str(error).startswith(f"{name}: ")


@PROFILE
@given(broken_cross_rule())
def test_a_broken_cross_rule_is_refused_naming_the_parameter(case):
    overrides, name = case
    error = _refusal(overrides)
    assert error.name == name, f"{overrides} -> {error}"


@PROFILE
@given(st.integers(max_value=1))
def test_an_order_below_two_is_refused(n):
    assert _refusal({"n": n}).name == "n"


@st.composite
def valid_core_config(draw, n):
    """Valid values for the controller, delay, dead-zone and timing parameters at order n."""
    def vec(size, low, high):
        return draw(st.lists(st.floats(min_value=low, max_value=high), min_size=size,
                             max_size=size))
    g = vec(n - 1, -5.0, 5.0)
    bounds = [abs(1 - g[0]) / 2] + [(abs(1 - g[i]) + abs(1 - g[i - 1])) / 2
                                    for i in range(1, n - 1)] + [abs(1 - g[-1]) / 2]
    h = [b + margin for b, margin in zip(bounds, vec(n, 1e-3, 50.0))]
    dt = draw(st.floats(min_value=1e-5, max_value=0.01))
    offset = draw(st.floats(min_value=0.0, max_value=5.0))
    amplitude = draw(st.floats(min_value=-offset, max_value=offset))
    frequency = draw(st.floats(min_value=-10.0, max_value=10.0))
    assume(abs(amplitude * frequency) < 1)
    references = draw(st.integers(1, 3))
    return {
        "n": n, "k": vec(n, 1e-3, 1e3), "h": h, "g": g, "Lambda": vec(n, 1e-6, 10.0),
        "sigma": vec(n, 1e-3, 100.0), "p": vec(n, 1e-3, 100.0), "l": vec(n, 1e-3, 100.0),
        "eps": vec(n - 1, 1e-4, 1.0), "W0": draw(st.floats(-1.0, 1.0)),
        "x0": vec(n, -10.0, 10.0), "dt": dt,
        "duration": dt * draw(st.floats(min_value=1.0, max_value=1e5)),
        "tau.offset": offset, "tau.amplitude": amplitude, "tau.frequency": frequency,
        "deadzone.m": draw(st.floats(1e-3, 1e3)), "deadzone.b_r": draw(st.floats(1e-3, 1e3)),
        "deadzone.b_l": -draw(st.floats(1e-3, 1e3)),
        "reference.amplitudes": vec(references, -5.0, 5.0),
        "reference.frequencies": vec(references, 0.0, 10.0),
        "reference.phases": vec(references, -4.0, 4.0),
        "rbf.width": draw(st.floats(1e-2, 10.0)),
        "sigma_placement": draw(st.sampled_from(SPEC_BY_NAME["sigma_placement"].choices)),
        "omega_init": draw(st.sampled_from(SPEC_BY_NAME["omega_init"].choices)),
    }


@PROFILE
@given(valid_core_config(3))
def test_any_valid_suite_configuration_is_accepted(overrides):
    params = validate({**BASE, **overrides})
    for name, value in overrides.items():
        assert params[name] == value


@PROFILE
@given(st.integers(2, 6).flatmap(valid_core_config))
def test_any_valid_configuration_of_any_order_is_accepted(values):
    # Without a registered plant (those are third-order), any order n >= 2 is valid.
    assert validate(values) == values


# ----------------------------------------------------------------- the loader never crashes

def _load_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("cfg") / "params.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        load_suite_params(path)
    except ConfigError as error:
        # (A YAML key may be any text, the empty string too: the name is that key.)
        assert isinstance(error.name, str) and str(error).startswith(f"{error.name}: ")


node_keys = st.sampled_from(["/**", "/**/plant", "/**/actuator", "/**/controller", "plant",
                             "controller", "/ns/controller", "other", "*"])
param_names = st.one_of(st.sampled_from([s.name for s in all_specs()]), st.text(max_size=8))


def _nest(flat):
    """Dotted names back into YAML nesting (``tau.offset`` -> ``tau: {offset: ..}``)."""
    tree = {}
    for name, value in flat.items():
        *parents, leaf = str(name).split(".")
        node = tree
        for part in parents:
            child = node.setdefault(part, {})
            node = child if isinstance(child, dict) else node
        node[leaf] = value
    return tree


ros_documents = st.dictionaries(
    node_keys,
    st.one_of(st.fixed_dictionaries({"ros__parameters": st.dictionaries(
        param_names, anything, max_size=5).map(_nest)}), anything),
    max_size=4)


@PROFILE
@given(ros_documents)
def test_any_yaml_document_gives_a_config_error_or_a_valid_result(tmp_path_factory, document):
    _load_text(tmp_path_factory, yaml.safe_dump(document))


@PROFILE
@given(st.text(max_size=200))
def test_any_text_gives_a_config_error_or_a_valid_result(tmp_path_factory, text):
    _load_text(tmp_path_factory, text)


YAML_TRAPS = [
    "/**: {ros__parameters: {dt: 2001-13-01}}",        # a date that does not exist
    "/**: {ros__parameters: {dt: !!int abc}}",         # a tag whose constructor fails
    "/**: {ros__parameters: {dt: !!float x}}",
    "/**: {ros__parameters: &a {tau: *a}}",            # a self-referencing mapping
    "/**: {ros__parameters: {k: &a [*a]}}",            # a self-referencing list
    "/**: {ros__parameters: {k: !!python/object:os.system x}}",
    "/**: {ros__parameters: {n: 1e400}}",
    "\x00",
    "[" * 600 + "]" * 600,                               # nesting too deep for the parser
]


@pytest.mark.parametrize("text", YAML_TRAPS)
def test_yaml_traps_give_a_config_error(tmp_path, text):
    path = tmp_path / "trap.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError):
        load_suite_params(path)


def test_a_file_that_is_not_utf8_gives_a_config_error(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("/**: {ros__parameters: {plant: 'caf\u00e9'}}".encode("latin-1"))
    with pytest.raises(ConfigError, match="config: "):
        load_suite_params(path)


@PROFILE
@given(st.sampled_from([s.name for s in all_specs()]), anything)
def test_any_value_for_any_parameter_gives_a_config_error_or_is_valid(name, value):
    try:
        validate({**BASE, name: value})
    except ConfigError as error:
        assert isinstance(error.name, str) and str(error).startswith(f"{error.name}: ")
