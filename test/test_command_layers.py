"""The package's layers: a run's parameters go from the command down to the nodes and no
module climbs back (nothing below the commands imports them, no import cycle anywhere,
imports inside functions included)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "dosc_ros"
#: What the commands and the benchmarks sit on; none of these imports them.
LOWER = ("dosc_ros.core", "dosc_ros.ros", "dosc_ros.nodes", "dosc_ros.analysis",
         "dosc_ros.mujoco_plant", "dosc_ros.plotting", "dosc_ros.errors", "dosc_ros.safe_files")
UPPER = ("dosc_ros.commands", "dosc_ros.benchmarks", "dosc_ros.cli")


def module_name(path: Path) -> str:
    name = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return name.removesuffix(".__init__")


MODULES = {module_name(path): path for path in PACKAGE.rglob("*.py")}


def imported(name: str) -> set[str]:
    """The package's modules ``name`` imports, anywhere in it."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            target = node.module or ""
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            found.add(target)
            found |= {f"{target}.{alias.name}" for alias in node.names}
    return {module for module in found if module in MODULES and module != name}


GRAPH = {name: imported(name) for name in MODULES}


def test_nothing_below_the_commands_imports_them():
    climbing = {name: sorted(m for m in targets if m.startswith(UPPER))
                for name, targets in GRAPH.items() if name.startswith(LOWER)}
    assert not {name: up for name, up in climbing.items() if up}


def cycles(graph: dict) -> list[list[str]]:
    """The import cycles of ``graph`` (module -> the modules it imports), each as a path."""
    done, path, found = set(), [], []

    def visit(name):
        if name in path:
            found.append(path[path.index(name):] + [name])
            return
        if name in done:
            return
        path.append(name)
        for target in sorted(graph[name]):
            visit(target)
        path.pop()
        done.add(name)

    for name in sorted(graph):
        visit(name)
    return found


def test_no_module_imports_itself_back():
    # A package's __init__ imported on the way to its modules is no cycle of theirs.
    graph = {name: {m for m in targets if not name.startswith(m + ".")}
             for name, targets in GRAPH.items()}
    assert not cycles(graph)


def test_the_checks_see_imports_inside_functions_and_cycles():
    assert "dosc_ros.commands.suite_run" in GRAPH["dosc_ros.commands.run"]   # in run_suite
    assert "dosc_ros.commands.run" in GRAPH["dosc_ros.benchmarks.ros_bench"]
    # run and record as they were (each imported a function of the other).
    assert cycles({"run": {"record"}, "record": {"run", "outputs"}, "outputs": set()}) \
        == [["record", "run", "record"]]
