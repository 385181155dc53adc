"""Sub-commands from modules: the registry behind `dosc-ros <command>` and `bench <suite>`."""

from __future__ import annotations

import importlib


def chosen_subcommand(argv) -> str | None:
    """The sub-command ``argv`` names (its first word that is not an option), if any."""
    return next((word for word in argv if not word.startswith("-")), None)


def add_module_subcommands(sub, modules: dict, handler: str, argv=None) -> None:
    """Add one sub-parser per module of ``modules`` (name -> module path).

    Each module gives its help (docstring), ``add_arguments(parser)`` and
    ``main(args)``, stored on the parsed arguments as ``handler``. A module
    that does not exist is not offered. With ``argv`` (the words this parser will
    parse) only the sub-command it names gets its arguments: the others are only
    listed (the one they are parsed by is that one; the rest cost imports and time).
    A module with ``SUBCOMMAND_WORDS = True`` has sub-commands of its own: its
    ``add_arguments(parser, argv=...)`` is given the words after its name.
    """
    chosen = chosen_subcommand(argv) if argv is not None else None
    for name, module_name in modules.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        command = sub.add_parser(name, help=module.__doc__.splitlines()[0],
                                 description=module.__doc__)
        if argv is None:
            module.add_arguments(command)
        elif name == chosen:
            if getattr(module, "SUBCOMMAND_WORDS", False):   # sub-commands of its own
                module.add_arguments(command, argv=argv[argv.index(name) + 1:])
            else:
                module.add_arguments(command)
        command.set_defaults(**{handler: module.main})
