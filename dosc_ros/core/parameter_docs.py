"""The parameter tables of ``docs/configuration.md``, made from the specs.

One table for the common schema (:data:`~dosc_ros.core.parameters.SCHEMA`) and one per
method parameter group (each method's module declares its own), so the page says what the
validator checks. ``test/test_parameter_docs.py`` checks the page holds exactly these
tables; after adding or changing a parameter, write them into the page with::

    python -m dosc_ros.core.parameter_docs docs/configuration.md
"""

from __future__ import annotations

import sys
from pathlib import Path

from .methods import METHODS
from .common_params import SCHEMA
from .param_registry import parameter_groups
from .param_spec import ParamSpec

BEGIN = ("<!-- parameter tables: generated from the specs by "
         "`python -m dosc_ros.core.parameter_docs docs/configuration.md`; do not edit -->")
END = "<!-- end of the generated parameter tables -->"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _rule(spec: ParamSpec) -> str:
    """The spec's own range, as the validator checks it."""
    parts = []
    if spec.positive:
        parts.append("every entry > 0" if spec.kind == "double_array" else "> 0")
    if spec.minimum is not None:
        parts.append(f">= {spec.minimum:g}")
    if spec.choices:
        parts.append("one of " + ", ".join(f"`{c}`" for c in spec.choices))
    if spec.length:
        parts.append(f"{spec.length} entries")
    return "; ".join(parts)


def _default(spec: ParamSpec) -> str:
    return f"`{spec.default!r}`" if spec.default != "" else "`''`"


def spec_table(specs) -> str:
    """A markdown table of ``specs``: name, type, default, range, nodes, live, description."""
    lines = ["| parameter | type | default | range | nodes | live | description |",
             "|---|---|---|---|---|---|---|"]
    for spec in specs:
        lines.append("| " + " | ".join((
            f"`{spec.name}`", spec.kind, _cell(_default(spec)), _cell(_rule(spec)),
            ", ".join(spec.nodes), "yes" if spec.live else "", _cell(spec.description)))
            + " |")
    return "\n".join(lines)


def parameter_tables() -> str:
    """The generated block of ``docs/configuration.md`` (between :data:`BEGIN` and
    :data:`END`)."""
    parts = [BEGIN, "", "### Common parameters (every run)", "", spec_table(SCHEMA)]
    for group in parameter_groups():
        methods = [m.name for m in METHODS.values() if group in m.parameters]
        parts += ["", f"### `{group.group}`: {group.title}", "",
                  "Declared by a controller running " + ", ".join(f"`{m}`" for m in methods)
                  + ".", "", spec_table(group.specs)]
    return "\n".join(parts + ["", END])


def write_tables(path) -> bool:
    """Replace the generated block of the page at ``path``; True when it changed.

    Raises
    ------
    ValueError
        The page has no (or a broken) generated block.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f"{path}: no generated parameter block ({BEGIN!r} ... {END!r})")
    new = text[:start] + parameter_tables() + text[end + len(END):]
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m dosc_ros.core.parameter_docs docs/configuration.md",
              file=sys.stderr)
        return 2
    try:
        changed = write_tables(args[0])
    except (OSError, ValueError) as exc:
        print(exc, file=sys.stderr)
        return 2
    print(f"{args[0]}: {'updated' if changed else 'up to date'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
