"""The Makefile's set-up: torch from PyTorch's CPU-only index, with a fallback (issue #15.1)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _dry_run(*args: str) -> str:
    done = subprocess.run(
        ["make", "-n", "-B", "-C", str(ROOT), *args, ".venv/.installed"],
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout


def test_torch_comes_from_the_cpu_index_with_a_fallback():
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(
        r"^TORCH_INDEX\s*\?=\s*https://download\.pytorch\.org/whl/cpu$", makefile, re.M
    )
    lines = [line for line in _dry_run().splitlines() if "torch==" in line]
    assert len(lines) == 1
    cpu, _, fallback = lines[0].partition("||")
    assert "--index-url https://download.pytorch.org/whl/cpu" in cpu and "torch==2.13.0" in cpu
    assert "torch==2.13.0" in fallback and "--index-url" not in fallback
    # torch is installed before the project (whose rl extra would otherwise pull it in).
    out = _dry_run()
    assert out.index("torch==") < out.index("install --quiet -e")


def test_the_cpu_index_can_be_turned_off():
    lines = [line for line in _dry_run("TORCH_INDEX=").splitlines() if "torch==" in line]
    assert len(lines) == 1 and "--index-url" not in lines[0] and "||" not in lines[0]
