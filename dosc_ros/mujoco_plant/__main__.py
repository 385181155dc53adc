"""``python -m dosc_ros.mujoco_plant MODEL.xml [JOINT]``: what describe() reads from a MJCF.

Prints the strict-feedback description and the params-file lines a configuration for the
model needs (``mujoco.*``, ``n``, ``joint_state.*``, ``predictor.b``); exit 2 with one line
for a model it cannot serve.
"""

from __future__ import annotations

import sys

from ..core.parameters import ConfigError
from .model import describe, load_model


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or len(argv) > 2:
        print(__doc__.strip().splitlines()[0])
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    path, joint = argv[0], argv[1] if len(argv) > 1 else ""
    try:
        desc = describe(load_model(path), joint)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for key, value in desc.as_dict().items():
        print(f"# {key}: {value}")
    print(f"mujoco:\n  model: {path}\n  joint: {desc.joint}\nn: {desc.n}")
    print(f"joint_state:\n  joint: {desc.joint}\n  fields: [{', '.join(desc.fields)}]")
    print(f"  scales: [{', '.join(repr(s) for s in desc.scales)}]")
    print(f"predictor:\n  b: {desc.b!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
