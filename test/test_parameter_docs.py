"""``docs/configuration.md`` holds exactly the parameter tables the specs make (issue 23)."""

from __future__ import annotations

from pathlib import Path

from dosc_ros.core.parameter_docs import BEGIN, END, parameter_tables, write_tables
from dosc_ros.core.parameters import all_specs

DOC = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


def test_the_page_holds_exactly_the_generated_tables():
    text = DOC.read_text(encoding="utf-8")
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    block = text[text.index(BEGIN):text.index(END) + len(END)]
    assert block == parameter_tables(), \
        "stale tables: run python -m dosc_ros.core.parameter_docs docs/configuration.md"


def test_every_parameter_has_one_row():
    tables = parameter_tables()
    for spec in all_specs():
        assert tables.count(f"| `{spec.name}` |") == 1, spec.name


def test_writing_the_tables_keeps_the_prose_around_them(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(f"before\n\n{BEGIN}\nold rows\n{END}\n\nafter\n", encoding="utf-8")
    assert write_tables(page)
    assert page.read_text(encoding="utf-8") == f"before\n\n{parameter_tables()}\n\nafter\n"
    assert not write_tables(page)
