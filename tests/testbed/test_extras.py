"""testbed.extras against the extras pyproject.toml declares, and the base install's
dependency list (the on-board one)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from testbed import extras

ROOT = Path(__file__).resolve().parents[2]
#: distribution name -> the import names it provides, where they differ
_IMPORT_NAMES = {"dask[distributed]": ("dask", "distributed")}


def _project() -> dict[str, object]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        return tomllib.load(f)["project"]  # type: ignore[no-any-return]


def _names(reqs: list[str]) -> set[str]:
    out: set[str] = set()
    for r in reqs:
        dist = re.split(r"[<>=!~; ]", r, maxsplit=1)[0]
        out.update(_IMPORT_NAMES.get(dist, (dist.lower().replace("-", "_"),)))
    return out


def test_base_dependencies_are_the_on_board_ones() -> None:
    deps = _project()["dependencies"]
    assert isinstance(deps, list)
    assert _names(deps) == {"numpy", "python_can", "eclipse_zenoh", "pymavlink", "pyserial"}


def test_extra_modules_match_the_declared_extras() -> None:
    declared = _project()["optional-dependencies"]
    assert isinstance(declared, dict)
    for extra, modules in extras.EXTRA_MODULES.items():
        own = {n for n in _names(declared[extra]) if not n.startswith("vleo_hil[")}
        assert set(modules) == own, extra
    dev = " ".join(declared["dev"])
    assert all(e in dev for e in ("sim", "ground", "campaign"))  # dev is everything


def test_check_names_the_extra_to_install() -> None:
    assert extras.check("up", "sim", "ground") is None  # this venv has .[dev]
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(extras.EXTRA_MODULES, "sim", ("scipy", "no_such_module_vleo"))
        msg = extras.check("up", "sim", "ground")
    assert msg is not None and "'sim' (missing no_such_module_vleo)" in msg
    assert "pip install 'vleo-hil[sim,ground]'" in msg
    assert extras.is_extra_module("scipy.stats") and not extras.is_extra_module("numpy")
