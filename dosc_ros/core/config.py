"""Reading the suite's ROS 2 parameter YAML files (``config/*.yaml``).

A file holds ``ros__parameters`` blocks keyed by node: ``/**`` (every node),
``/**/plant``, ``/**/actuator``, ``/**/controller`` (or the bare node names).
Nested keys are flattened to dotted names, as ROS 2 does.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import yaml

from ..safe_files import open_new_file
from .parameters import SPEC_BY_NAME, ConfigError, defaults, node_parameters, validate

NODES = ("plant", "actuator", "controller")
#: rclpy's own node parameters and their defaults: every ``ros2 param dump`` holds them.
#: At these values they are left out on reading; another value is refused, naming it.
RCLPY_OWN_PARAMETERS = {"use_sim_time": False, "start_type_description_service": True}


class ParamsLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading numbers as ROS 2's own parameter parser does.

    YAML 1.1 (PyYAML) reads ``1e-3`` (an exponent without a dot) as the string
    ``'1e-3'``; ROS 2's ``rcl_yaml_param_parser`` gives every unquoted scalar
    that ``strtod`` reads whole a double, so a node started with the same file
    reads 0.001. This loader resolves those scalars to floats too (quoted
    ones stay strings, as in ROS 2).
    """


ParamsLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def load_yaml(stream):
    """One YAML document read with :class:`ParamsLoader` (files and ``param set`` values)."""
    return yaml.load(stream, Loader=ParamsLoader)  # noqa: S506 - a SafeLoader subclass


def config_dir() -> Path:
    """The package's ``config/`` folder (source tree, or the installed share dir)."""
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("dosc_ros")) / "config"
    except Exception:  # noqa: BLE001 - fall back to the source layout's path
        return here


def example_config_path(example: int) -> Path:
    """``config/example{1,2}.yaml``."""
    if example not in (1, 2):
        raise ConfigError("example", f"must be 1 or 2, got {example!r}")
    return config_dir() / f"example{example}.yaml"


def _flatten(prefix: str, tree: dict, out: dict, path=None, _open=()) -> None:
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            # A YAML alias can make a mapping contain itself: refuse instead of recursing.
            if id(value) in _open or value is tree:
                raise ConfigError(name, f"{path}: the mapping contains itself (a YAML alias "
                                        "cycle)")
            _flatten(name, value, out, path, _open + (id(tree),))
        else:
            out[name] = value


def _node_of(key: str) -> str | None:
    key = key.strip("/")
    if key in ("**", "*"):
        return "*"
    for node in NODES:
        if key in (node, f"**/{node}") or key.endswith(f"/{node}"):
            return node
    return None


def _one_line(exc: Exception) -> str:
    """The message of ``exc`` on one line (PyYAML's span several: problem, then position)."""
    return "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())


def read_params_file(path) -> dict[str, dict]:
    """Parse a params file into ``{"*": {...}, "plant": {...}, ...}`` (flat names).

    Raises
    ------
    ConfigError
        If the file is unreadable, not YAML, or not in the ``ros__parameters`` form.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as stream:
            document = load_yaml(stream)
    except OSError as exc:
        raise ConfigError("config", f"cannot read {path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError("config", f"{path} is not valid YAML: {_one_line(exc)}") from None
    except (ValueError, RecursionError) as exc:
        # A scalar YAML cannot build (a date that does not exist, "!!int abc"), text that is
        # not UTF-8, or nesting too deep to parse.
        raise ConfigError("config", f"{path} is not a valid YAML parameter file: "
                                    f"{type(exc).__name__}: {_one_line(exc)}") from None
    if not isinstance(document, dict):
        raise ConfigError("config", f"{path}: expected a mapping of node names to "
                                    "ros__parameters blocks")
    blocks: dict[str, dict] = {}
    for key, block in document.items():
        node = _node_of(str(key))
        if node is None:
            raise ConfigError("config", f"{path}: unknown node key {key!r}; use /**, "
                                        f"or one of {list(NODES)}")
        if not isinstance(block, dict) or not isinstance(block.get("ros__parameters"), dict):
            raise ConfigError("config", f"{path}: block {key!r} has no ros__parameters mapping")
        beside = [str(other) for other in block if other != "ros__parameters"]
        if beside:
            raise ConfigError("config", f"{path}: block {key!r} has {beside[0]!r} beside "
                                        "ros__parameters (a parameter belongs inside it)")
        flat: dict = {}
        _flatten("", block["ros__parameters"], flat, path)
        for name, default in RCLPY_OWN_PARAMETERS.items():
            if name in flat and flat.pop(name) != default:
                raise ConfigError(name, f"{path}: rclpy's own parameter, not the suite's: "
                                        f"only its default {default!r} is accepted in a config "
                                        "(set it on a node with --ros-args -p)")
        blocks.setdefault(node, {}).update(flat)
    return blocks


def load_suite_params(path=None, overrides: dict | None = None) -> dict:
    """All parameters of the suite as one validated flat dict.

    Defaults, then the file's blocks (``/**`` first, then each node's), then
    ``overrides``. Names a node does not declare are refused; a controller block may hold
    the parameters of any method (``--method`` switches methods on the same file).
    """
    params = defaults()
    if path is not None:
        blocks = read_params_file(path)
        for node in ("*",) + NODES:
            block = blocks.get(node, {})
            if node != "*":
                declared = {s.name for s in node_parameters(node)}
                for name in block:
                    if name not in declared and name in params:
                        raise ConfigError(name, f"is not a parameter of the {node} node")
            params.update(block)
    if overrides:
        params.update(overrides)
    return validate(params)


def node_params(params: dict, node: str) -> dict:
    """The subset of ``params`` that ``node`` declares (a controller: the common
    parameters and those of the method ``params`` names)."""
    specs = node_parameters(node, params.get("method", SPEC_BY_NAME["method"].default))
    return {s.name: params[s.name] for s in specs if s.name in params}


#: Parameters each host may set for itself (where a node streams its record, how the
#: actuator releases, who starts the loop, its timeouts, the run id checked on its own):
#: not compared across a suite. Every other parameter a node declares must agree.
HOST_LOCAL_PARAMETERS = ("record_dir", "release_ahead", "autostart", "publish_clock",
                         "run_id", "silence_timeout", "retry_period", "watchdog_timeout",
                         "missed_tolerance", "linger_after_run",
                         "managed")   # who drives the node's lifecycle


def agreeing_params(params: dict, node: str) -> dict:
    """The parameters of ``node`` that must agree across the suite, in a canonical form
    (doubles as floats, arrays as lists of floats), so that equal values compare equal
    however they were given."""
    out = {}
    for name, value in node_params(params, node).items():
        if name in HOST_LOCAL_PARAMETERS:
            continue
        kind = SPEC_BY_NAME[name].kind
        if kind == "double_array":
            value = [float(v) for v in value]
        elif kind == "double":
            value = float(value)
        out[name] = value
    return out


def params_fingerprint(params: dict, node: str) -> str:
    """A short hash of :func:`agreeing_params` (what a node publishes in its status)."""
    text = json.dumps(agreeing_params(params, node), sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def params_document(params: dict) -> dict:
    """A params-file document (one ``/**`` block, nested keys) holding ``params``.

    ``load_suite_params`` of the file :func:`write_params_file` writes gives
    ``params`` back exactly (floats are written in full precision).
    """
    tree: dict = {}
    for name in sorted(params):
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = params[name]
    return {"/**": {"ros__parameters": tree}}


def write_params_file(path, params: dict, comment: str = "") -> Path:
    """Write ``params`` as a ROS 2 params file (``--config`` / ``--params-file``)."""
    path = Path(path)
    header = "".join(f"# {line}\n" for line in comment.splitlines())
    text = header + yaml.safe_dump(params_document(params), sort_keys=True,
                                   default_flow_style=None, width=100)
    tmp = path.with_name(path.name + ".tmp")
    with open_new_file(tmp) as stream:     # never through a symlink planted at the name
        stream.write(text)
    os.replace(tmp, path)
    return path
