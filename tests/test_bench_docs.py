"""The benchmark's pages say what the code does: no placeholder left, the options documented."""

from __future__ import annotations

import re
from pathlib import Path

from mrta.cli import build_parser

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_no_placeholder_is_left_in_the_docs():
    for page in sorted(DOCS.glob("*.md")):
        text = page.read_text(encoding="utf-8")
        assert not re.search(r"\b[A-Z]+_PLACEHOLDER\b", text), page.name


def test_every_benchmark_option_is_in_the_evaluation_page():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    options = {
        flag
        for action in sub.choices["benchmark"]._actions
        for flag in action.option_strings
        if flag.startswith("--") and flag != "--help"
    }
    text = (DOCS / "evaluation.md").read_text(encoding="utf-8")
    missing = sorted(flag for flag in options if f"`{flag}" not in text)
    assert missing == []
