"""Test-suite hygiene and the import boundary of the on-board code.

The flight software and its drivers run on the OBC from the base install: they must not
import the simulator or the ground (what they share with the ground lives in ``icd/``),
and ``icd/`` itself sits below all three programs.
"""

from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: package -> the top-level packages it must never import
FORBIDDEN: dict[str, frozenset[str]] = {
    "fsw": frozenset({"sim_server", "ground"}),
    "drivers": frozenset({"sim_server", "ground", "fsw"}),
    "icd": frozenset({"sim_server", "ground", "fsw", "drivers"}),
}


def test_no_test_module_at_the_tests_root() -> None:
    """pytest puts a test module's folder on sys.path; for tests/ itself, tests/drivers,
    tests/fsw ... would then shadow the packages of the same names (namespace packages)."""
    assert sorted(p.name for p in (ROOT / "tests").glob("test_*.py")) == []


def test_test_module_names_are_unique() -> None:
    names = Counter(p.name for p in (ROOT / "tests").rglob("test_*.py"))
    assert [n for n, c in names.items() if c > 1] == []


def imported_modules(source: str, package: str) -> list[tuple[int, str]]:
    """Every module a module of ``package`` imports (at any depth, also inside functions,
    relative imports resolved, and the string given to importlib.import_module or
    __import__), as (line, dotted name)."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                out.append((node.lineno, ".".join([*base, node.module] if node.module
                                                  else base)))
            else:
                out.append((node.lineno, node.module or ""))
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name)
                       and node.func.id in ("import_module", "__import__")))):
            out.append((node.lineno, node.args[0].value))
    return sorted(out)


def boundary_violations(package: str, forbidden: frozenset[str]) -> list[str]:
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        rel = path.relative_to(ROOT)
        pkg = ".".join(rel.parts[:-1])
        for line, name in imported_modules(path.read_text(encoding="utf-8"), pkg):
            if name.split(".")[0] in forbidden:
                bad.append(f"{rel}:{line}: imports {name}")
    return bad


def test_on_board_code_imports_neither_simulator_nor_ground() -> None:
    for package, forbidden in FORBIDDEN.items():
        assert len(list((ROOT / package).rglob("*.py"))) >= 3, package  # it did look
        assert boundary_violations(package, forbidden) == []


def test_the_scan_sees_every_form_of_import() -> None:
    """The checker itself, so the test above cannot pass by not looking."""
    src = ("import ground.station\nfrom sim_server import faults\n"
           "def f():\n    from ground.app import run_ground\n"
           "    import importlib\n    importlib.import_module('sim_server.server')\n"
           "from . import link\nfrom ..gnc import gnc_step\n")
    assert imported_modules(src, "fsw.comms") == [
        (1, "ground.station"), (2, "sim_server"), (4, "ground.app"), (5, "importlib"),
        (6, "sim_server.server"), (7, "fsw.comms"), (8, "fsw.gnc")]
