"""Test-suite hygiene and the floors of the house (docs/architecture.md, "Floors").

Each top-level package sits on a floor and imports only packages on floors below it:
the core ``vleo_hil`` (clock, lockstep, messages, harness, Zenoh session, GNC maths) at
the bottom, then ``icd`` (what the programs say to each other), then ``drivers``, then
the three programs ``fsw``, ``sim_server`` and ``ground`` side by side (none imports
another), and ``testbed`` (CLI, supervisor, reconciliation, fault commands and campaign,
scenarios) on top. On top of that, no two modules import each other, directly or round
a longer circle.

The scan is static (AST): every ``import`` and ``from ... import`` at any depth (inside
functions too: a lazy import is still a dependency), relative imports resolved, and the
string given to ``importlib.import_module`` or ``__import__``. Imports under ``if
TYPE_CHECKING:`` count for the floors (a type from an upper floor is still a dependency
on it) but not for circles (they never run; they are how an annotation refers back).
"""

from __future__ import annotations

import ast
import functools
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: top-level package -> its floor; a package imports only packages on lower floors
FLOORS: dict[str, int] = {
    "vleo_hil": 0,
    "icd": 1,
    "drivers": 2,
    "fsw": 3, "sim_server": 3, "ground": 3,
    "testbed": 4,
}

#: import circles still present, each with why it is allowed for now. The test fails on
#: any other circle and on an entry here that no longer is one (remove it then).
KNOWN_CIRCLES: dict[frozenset[str], str] = {}


def test_no_test_module_at_the_tests_root() -> None:
    """pytest puts a test module's folder on sys.path; for tests/ itself, tests/drivers,
    tests/fsw ... would then shadow the packages of the same names (namespace packages)."""
    assert sorted(p.name for p in (ROOT / "tests").glob("test_*.py")) == []


def test_test_module_names_are_unique() -> None:
    names = Counter(p.name for p in (ROOT / "tests").rglob("test_*.py"))
    assert [n for n, c in names.items() if c > 1] == []


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and (
                (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
                or (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING")):
            for stmt in node.body:
                lines.update(n.lineno for n in ast.walk(stmt) if hasattr(n, "lineno"))
    return lines


def imported_modules(source: str, package: str,
                     known: frozenset[str] = frozenset()) -> list[tuple[int, str, bool]]:
    """Every module a module of ``package`` imports, as (line, dotted name, only under
    TYPE_CHECKING). ``from a import b`` gives ``a.b`` when that is one of the ``known``
    modules (a submodule), else ``a`` (a name defined in ``a``)."""
    tree = ast.parse(source)
    tc = _type_checking_lines(tree)
    out: list[tuple[int, str, bool]] = []
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join([*parts[: len(parts) - node.level + 1],
                                 *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                     for a in node.names]
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name)
                       and node.func.id in ("import_module", "__import__")))):
            names = [node.args[0].value]
        line = getattr(node, "lineno", 0)
        out += [(line, n, line in tc) for n in dict.fromkeys(names)]
    return sorted(out)


def production_modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the floors' packages."""
    mods: dict[str, Path] = {}
    for package in FLOORS:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = path
    return mods


@functools.cache
def import_graph() -> dict[str, list[tuple[int, str, bool]]]:
    """Module -> the production modules it imports (line, module, TYPE_CHECKING only);
    an import of a name is resolved to the longest module prefix that exists. Built once
    per session (the mavgen module alone is 26k lines)."""
    mods = production_modules()
    known = frozenset(mods)
    graph: dict[str, list[tuple[int, str, bool]]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = []
        for line, target, tc in imported_modules(path.read_text(encoding="utf-8"), package,
                                                 known):
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                edges.append((line, target, tc))
        graph[name] = edges
    return graph


def floor_violations(graph: dict[str, list[tuple[int, str, bool]]]) -> list[str]:
    bad = []
    for name, edges in graph.items():
        src = name.split(".")[0]
        for line, target, _tc in edges:
            dst = target.split(".")[0]
            if dst != src and FLOORS[dst] >= FLOORS[src]:
                how = "across to" if FLOORS[dst] == FLOORS[src] else "up to"
                bad.append(f"{name}:{line}: imports {target} ({src}, floor {FLOORS[src]}, "
                           f"{how} {dst}, floor {FLOORS[dst]})")
    return bad


def import_circles(graph: dict[str, list[tuple[int, str, bool]]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative),
    over the imports that run (TYPE_CHECKING-only ones left out), each sorted."""
    succ = {n: sorted({t for _l, t, tc in e if not tc}) for n, e in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []
    for root in sorted(succ):
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            node, i = work.pop()
            if i == 0:
                index[node] = low[node] = len(index)
                stack.append(node)
                on_stack.add(node)
            for j in range(i, len(succ[node])):
                nxt = succ[node][j]
                if nxt not in index:
                    work += [(node, j + 1), (nxt, 0)]
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                if low[node] == index[node]:
                    comp = []
                    while True:
                        m = stack.pop()
                        on_stack.discard(m)
                        comp.append(m)
                        if m == node:
                            break
                    if len(comp) > 1:
                        circles.append(sorted(comp))
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
    return sorted(circles)


def test_every_package_is_on_a_floor() -> None:
    """A new top-level package must be given its floor (else the scan would skip it)."""
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")}
    assert packages <= set(FLOORS), packages - set(FLOORS)
    for package in FLOORS:
        assert len(list((ROOT / package).rglob("*.py"))) >= 3, package  # it did look


def test_each_floor_imports_only_the_floors_below() -> None:
    assert floor_violations(import_graph()) == []


def test_no_import_circles_but_the_listed_ones() -> None:
    circles = {frozenset(c) for c in import_circles(import_graph())}
    assert sorted(sorted(c) for c in circles - set(KNOWN_CIRCLES)) == []
    stale = [sorted(c) for c in KNOWN_CIRCLES if c not in circles]
    assert stale == [], "no longer a circle: remove it from KNOWN_CIRCLES"


def test_the_scan_sees_every_form_of_import() -> None:
    """The checker itself, so the tests above cannot pass by not looking."""
    src = ("import ground.station\nfrom sim_server import faults\n"
           "def f():\n    from ground.app import run_ground\n"
           "    import importlib\n    importlib.import_module('sim_server.server')\n"
           "from . import link\nfrom ..gnc import gnc_step\n"
           "if TYPE_CHECKING:\n    from testbed.cli import main\n")
    known = frozenset({"sim_server.faults", "fsw.comms.link"})
    assert imported_modules(src, "fsw.comms", known) == [
        (1, "ground.station", False), (2, "sim_server.faults", False),
        (4, "ground.app", False), (5, "importlib", False), (6, "sim_server.server", False),
        (7, "fsw.comms.link", False), (8, "fsw.gnc", False), (10, "testbed.cli", True)]


def test_the_checks_catch_a_floor_breach_and_a_circle() -> None:
    graph = {
        "fsw.a": [(3, "ground.x", False)],        # across
        "vleo_hil.b": [(4, "testbed.cli", True)],  # up, even if only for a type
        "ground.x": [(1, "icd.y", False)],         # down: fine
        "icd.y": [(2, "icd.z", False)],
        "icd.z": [(5, "icd.w", False), (6, "testbed.cli", True)],
        "icd.w": [(7, "icd.y", False)],            # y -> z -> w -> y
        "testbed.cli": [(8, "icd.z", False)],      # z -> cli only for a type: no circle
    }
    assert floor_violations(graph) == [
        "fsw.a:3: imports ground.x (fsw, floor 3, across to ground, floor 3)",
        "vleo_hil.b:4: imports testbed.cli (vleo_hil, floor 0, up to testbed, floor 4)",
        "icd.z:6: imports testbed.cli (icd, floor 1, up to testbed, floor 4)"]
    assert import_circles(graph) == [["icd.w", "icd.y", "icd.z"]]


#: each program's entry modules -> the packages a fresh interpreter must not have loaded
#: after importing them (the run-time side of the static scan above)
PROGRAMS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "fsw": (("fsw.app",), ("sim_server", "ground", "testbed")),
    "sim_server": (("sim_server.server",), ("fsw", "ground", "testbed")),
    "ground": (("ground.app", "ground.engineering", "ground.station"),
               ("fsw", "sim_server", "testbed")),
}


def test_each_program_loads_none_of_the_others() -> None:
    for program, (entries, others) in PROGRAMS.items():
        code = ("import sys\n" + "".join(f"import {m}\n" for m in entries)
                + f"print(sorted(m for m in sys.modules if m.split('.')[0] in {others!r}))")
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             cwd=ROOT, timeout=120, check=False)
        assert res.returncode == 0, res.stderr[-2000:]
        assert res.stdout.strip() == "[]", f"{program} loaded {res.stdout.strip()}"
