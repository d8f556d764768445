"""The design notes' shape: the decisions are one file per topic, each entry at most three lines
with a commit or "not committed", and every relative link in README.md and docs/ resolves."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DECISIONS = ROOT / "docs" / "decisions"
COMMIT = re.compile(r"`[0-9a-f]{7,40}`|\(not committed\)")


def _entries(path: Path) -> list[list[str]]:
    entries, current = [], None
    for line in path.read_text().splitlines():
        if line.startswith("- "):
            current = [line]
            entries.append(current)
        elif line.startswith("  ") and current is not None:
            current.append(line)
        else:
            current = None
    return entries


def test_every_decision_entry_is_at_most_three_lines_and_names_its_commit():
    topics = sorted(p for p in DECISIONS.glob("*.md") if p.name != "README.md")
    assert len(topics) >= 7
    for path in topics:
        entries = _entries(path)
        assert entries, f"{path.name}: no entries"
        for entry in entries:
            where = f"{path.name}: {entry[0][:60]!r}"
            assert len(entry) <= 3, f"{where} has {len(entry)} lines"
            assert COMMIT.search(" ".join(entry)), f"{where} names no commit"


def test_the_decisions_index_lists_every_topic():
    index = (DECISIONS / "README.md").read_text()
    for path in DECISIONS.glob("*.md"):
        if path.name != "README.md":
            assert f"({path.name})" in index, f"docs/decisions/README.md does not link {path.name}"


def test_relative_links_in_the_documents_resolve():
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", doc.read_text()):
            if "://" in target:
                continue
            assert (doc.parent / target).exists(), f"{doc.relative_to(ROOT)}: link {target} does not resolve"
