"""The code's citations of the model resolve inside the repository, in docs/model.md.

Comments cite the model as ``# (42)`` or "docs/model.md section 8" / "docs/model.md (57)"
(docs/CONVENTIONS.md); every such equation number and section must exist in
docs/model.md, so the specification cannot silently lose what the code refers to.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "docs" / "model.md"
CODE_DIRS = ("vleo_hil", "fsw", "sim_server", "drivers", "ground", "benchmarks", "tests")

_EQ = re.compile(r"\((\d{1,2})\)(?:\s*[–-]\s*\((\d{1,2})\))?")
_SECTION = re.compile(r"(?:MODEL|model)\.md,?\s+(?:sections?|§)\s*(\d+)(?:\s*[-–]\s*(\d+))?")


def _defined() -> tuple[set[int], set[int]]:
    text = MODEL.read_text(encoding="utf-8")
    eqs: set[int] = set()
    for m in _EQ.finditer(text):
        first = int(m.group(1))
        eqs.update(range(first, int(m.group(2) or first) + 1))
    sections = {int(m.group(1)) for m in re.finditer(r"^## (\d+)\. ", text, re.M)}
    return eqs, sections


def _citations() -> list[tuple[str, int, str, str, int]]:
    """(file, line, text, kind, number) of every equation or section cited."""
    out = []
    for d in CODE_DIRS:
        for path in sorted((ROOT / d).rglob("*.py")):
            rel = str(path.relative_to(ROOT))
            for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                for m in _SECTION.finditer(line):
                    for g in m.groups():
                        if g:
                            out.append((rel, i, line.strip(), "section", int(g)))
                # equation numbers: in comments, and on any line that names the model
                scopes = []
                if "#" in line:
                    scopes.append(line.split("#", 1)[1])
                if re.search(r"(?:MODEL|model)\.md", line):
                    scopes.append(line)
                for scope in scopes:
                    for m in _EQ.finditer(scope):
                        for g in m.groups():
                            if g:
                                out.append((rel, i, line.strip(), "equation", int(g)))
    return out


def test_model_doc_has_every_section_and_the_cited_equations() -> None:
    eqs, sections = _defined()
    assert sections == set(range(1, 10))
    # the equations the model is built on, one per term of sections 2-8
    assert {1, 3, 4, 5, 19, 23, 33, 38, 39, 40, 41, 42, 43, 44, 50, 51, 56, 57, 58, 59} <= eqs


def test_every_citation_in_the_code_resolves_in_model_doc() -> None:
    eqs, sections = _defined()
    cites = _citations()
    assert len(cites) > 100  # the scan does find the code's citations
    missing = [c for c in cites
               if (c[3] == "section" and c[4] not in sections)
               or (c[3] == "equation" and c[4] not in eqs)]
    assert missing == []
