"""Which optional parts of the distribution are installed (the extras of pyproject.toml).

The base install is the on-board one (flight software, drivers, interface control); the
simulator, the ground's extras and the campaign tools need the packages of their extra.
A command that needs an extra checks here first and says which one to install, instead of
failing on an ImportError deep inside.
"""

from __future__ import annotations

import importlib.util

#: the import names each extra brings (tests/testbed/test_extras.py checks them against
#: the extras declared in pyproject.toml)
EXTRA_MODULES: dict[str, tuple[str, ...]] = {
    "sim": ("scipy", "numba", "pymsis", "jplephem", "de421", "tqdm", "tomli_w"),
    "ground": ("pyarrow",),
    "campaign": ("dask", "distributed", "matplotlib"),
}


def missing(extra: str) -> list[str]:
    """The modules of ``extra`` that cannot be imported here."""
    return [m for m in EXTRA_MODULES[extra] if importlib.util.find_spec(m) is None]


def is_extra_module(name: str) -> bool:
    """Whether ``name`` (an ImportError's module) belongs to one of the extras."""
    top = name.split(".")[0]
    return any(top in mods for mods in EXTRA_MODULES.values())


def check(command: str, *extras: str) -> str | None:
    """None when every extra is installed, else a message naming what to install."""
    absent = {e: missing(e) for e in extras}
    absent = {e: m for e, m in absent.items() if m}
    if not absent:
        return None
    what = ", ".join(f"'{e}' (missing {', '.join(m)})" for e, m in absent.items())
    return (f"vleo-hil {command} needs the extra {what}: "
            f"pip install 'vleo-hil[{','.join(extras)}]' (or '.[{','.join(extras)}]' "
            "in a checkout); the base install is the flight software only")
