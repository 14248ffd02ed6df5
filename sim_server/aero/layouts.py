"""The named wing layouts of the reference platform and their packaged files.

docs/model.md section 1: the default layout is symmetric (one wing on +z_B, one on -z_B, both in
the x_B-z_B plane), so the wings' skin-friction pitch torques cancel in the nominal
attitude; ``wings_up`` (both wings above +z_B) is the paper's appendage warning case.
Each layout has one geometry file and one coefficient table built from it by
``vleo-hil aero build --layout NAME``; this module is the one place that names them.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from vleo_hil.harness import DEFAULT_WING_LAYOUT


@dataclass(frozen=True)
class Layout:
    """One named layout: its geometry file and table file in ``sim_server/aero/data``."""

    name: str
    geometry_file: str
    table_file: str
    description: str


#: keyed by the names of vleo_hil.harness.WING_LAYOUTS (a test checks they agree)
LAYOUTS: dict[str, Layout] = {
    "symmetric": Layout("symmetric", "platform_6u.toml", "aero_table.npz",
                        "one wing on +z_B, one on -z_B (default)"),
    "wings_up": Layout("wings_up", "platform_6u_wings_up.toml", "aero_table_wings_up.npz",
                       "both wings above +z_B (appendage warning case)"),
}
DEFAULT_LAYOUT = DEFAULT_WING_LAYOUT


class LayoutError(ValueError):
    """An unknown layout name (the message lists the known ones)."""


def layout(name: str) -> Layout:
    """The layout called ``name``; :class:`LayoutError` names the valid ones."""
    try:
        return LAYOUTS[name]
    except (KeyError, TypeError):
        raise LayoutError(
            f"unknown layout {name!r} (layouts: {', '.join(LAYOUTS)})") from None


def _data_path(file_name: str) -> Path:
    return Path(str(resources.files("sim_server.aero") / "data" / file_name))


def geometry_path(name: str = DEFAULT_LAYOUT) -> Path:
    """Packaged geometry TOML of a layout."""
    return _data_path(layout(name).geometry_file)


def table_path(name: str = DEFAULT_LAYOUT) -> Path:
    """Packaged coefficient table of a layout."""
    return _data_path(layout(name).table_file)
