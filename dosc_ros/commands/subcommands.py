"""Sub-commands from modules: the registry behind `dosc-ros <command>` and `bench <suite>`."""

from __future__ import annotations

import importlib


def add_module_subcommands(sub, modules: dict, handler: str) -> None:
    """Add one sub-parser per module of ``modules`` (name -> module path).

    Each module gives its help (docstring), ``add_arguments(parser)`` and
    ``main(args)``, stored on the parsed arguments as ``handler``. A module
    that does not exist is not offered.
    """
    for name, module_name in modules.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        command = sub.add_parser(name, help=module.__doc__.splitlines()[0],
                                 description=module.__doc__)
        module.add_arguments(command)
        command.set_defaults(**{handler: module.main})
