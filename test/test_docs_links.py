"""The docs live in the project: every relative link of README.md and docs/*.md resolves
to a file inside the repository, and no tracked file points outside it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from urllib.parse import unquote

import pytest

REPO = Path(__file__).resolve().parents[1]
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
#: Patterns of paths outside the repository (assembled, so this file does not match itself).
OUTSIDE = ["../" + "shared", "shared" + "/docs", "/" + "work/"]


def documents():
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")),
            *sorted((REPO / "docs" / "results").glob("*.md"))]


def relative_links(path: Path):
    text = path.read_text(encoding="utf-8")
    text = re.sub(r"```.*?```", "", text, flags=re.S)   # code blocks hold no links
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue   # http:, https:, mailto:, in-page anchors
        yield target


@pytest.mark.parametrize("doc", documents(), ids=lambda p: p.name)
def test_every_relative_link_resolves_inside_the_repository(doc):
    links = list(relative_links(doc))
    broken = []
    for target in links:
        resolved = (doc.parent / unquote(target.split("#")[0])).resolve()
        if not resolved.is_relative_to(REPO):
            broken.append(f"{target}: outside the repository")
        elif not resolved.exists():
            broken.append(f"{target}: no such file")
    assert not broken, f"{doc.relative_to(REPO)}: " + "; ".join(broken)


def test_the_readme_links_the_detailed_pages():
    targets = set(relative_links(REPO / "README.md"))
    for page in ("docs/claims.md", "docs/predictor_results.md", "docs/ros.md",
                 "docs/faults.md", "docs/algorithm.md"):
        assert page in targets, page


def tracked_files():
    try:
        out = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                             check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: no list of tracked files")
    return [REPO / name for name in out]


def test_nothing_in_the_repository_points_outside_it():
    hits = []
    for path in tracked_files():
        if path.suffix in (".png", ".jpg", ".gz") or not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            if any(pattern in line for pattern in OUTSIDE):
                hits.append(f"{path.relative_to(REPO)}:{number}: {line.strip()[:100]}")
    assert not hits, "\n".join(hits)
