"""The repository stands on its own: no path outside the clone, no internal tracker numbers.

CI and the docs must work from a fresh clone, so no tracked text file may point at a
directory beside it (``../shared/...``) or at this machine's layout (``/work/...``); the
model is docs/model.md, the guest tool tools/run-in-guest.sh. Docs and comments say what
the code does and why, not which internal ticket or work session changed it.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SKIP_DIRS = {".git", ".venv", ".mypy_cache", ".ruff_cache", ".pytest_cache", ".hypothesis",
             "__pycache__", "node_modules", "vleo_hil.egg-info", "build", "dist", "runs"}
SUFFIXES = {".py", ".md", ".toml", ".sh", ".cfg", ".txt", ".js", ".html", ".css"}

OUTSIDE = re.compile(r"\.\./shared\b|/work/(?:shared|main|wt)\b")
#: "issue 6", "session 3", "PR #14"; not a quantity such as "a session 2 s later"
TRACKER = re.compile(
    r"\b(?:issues?|sessions?|tickets?)\s+#?\d+\b(?!\s*(?:s|ms|min|h|%)\b)|\bPR\s*#\d+", re.I)


def _text_files() -> list[Path]:
    out = [ROOT / ".ci" / "run"]
    this = Path(__file__).resolve()
    for top, dirs, files in os.walk(ROOT):
        dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS)  # prune, do not descend
        for name in sorted(files):
            path = Path(top) / name
            if path.suffix in SUFFIXES and path != this:
                out.append(path)
    return out


def _hits(pattern: re.Pattern[str]) -> list[str]:
    hits = []
    for path in _text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for i, line in enumerate(text.splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    return hits


def test_scan_sees_the_repository() -> None:
    names = {str(p.relative_to(ROOT)) for p in _text_files()}
    assert {".ci/run", "README.md", "docs/model.md", "tools/run-in-guest.sh",
            "fsw/gnc/step.py"} <= names


def test_no_path_outside_the_clone() -> None:
    assert _hits(OUTSIDE) == []


def test_no_internal_tracker_numbers() -> None:
    assert _hits(TRACKER) == []


def test_patterns_catch_what_they_are_for() -> None:
    for bad in ("see issue 6 item 1", "(Issue 9)", "session 3 rerun", "PR #14",
                "GUEST=../shared/tools/run-in-guest.sh", "from /work/shared/data/x"):
        assert OUTSIDE.search(bad) or TRACKER.search(bad), bad
    for good in ("the issue is that", "a Zenoh session 2 s later", "docs/model.md (57)",
                 "tools/run-in-guest.sh"):
        assert not (OUTSIDE.search(good) or TRACKER.search(good)), good
