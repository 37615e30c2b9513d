"""Every relative link and image in the Markdown docs points at a file of the repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted(
    [
        *(ROOT / name for name in ("README.md", "CONTRIBUTING.md", "CHANGELOG.md")),
        *(ROOT / "docs").glob("*.md"),
        *(ROOT / "training").glob("*.md"),
    ]
)
#: ``[text](target)`` and ``![alt](target)``, target up to a space, ``)`` or ``#``.
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s#]+)(?:#[^)]*)?\)")


def targets(text: str) -> list[str]:
    """The relative link targets of a Markdown text (code blocks left out)."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return [t for t in LINK.findall(text) if not re.match(r"[a-z]+:", t)]


def test_the_link_pattern_finds_links_and_images():
    text = "see [a](a.md), ![p](img/p.png), [w](https://x.org), [s](b.md#part)\n```\n[c](c.md)\n```"
    assert targets(text) == ["a.md", "img/p.png", "b.md"]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_exist(doc: Path):
    missing = [t for t in targets(doc.read_text(encoding="utf-8")) if not (doc.parent / t).exists()]
    assert not missing, f"{doc.relative_to(ROOT)} links to missing files: {missing}"
