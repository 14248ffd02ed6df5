"""Free-molecular aerodynamics of the vleo-hil platform (docs/model.md section 4).

- :mod:`.geometry`: platform data file (TOML) loader/validator and panel mesher.
- :mod:`.meshio`: STL (ASCII/binary) and OBJ readers and writers.
- :mod:`.panels`: the :class:`Panels` set (centroids, normals, areas, occluders).
- :mod:`.sentman`: Sentman gas-surface model per panel, multi-species, shadowing,
  :func:`direct_coefficients`, :class:`FlowState` (NRLMSISE-00 via pymsis).
- :mod:`.table`: table builder and the fast interpolator :class:`AeroTable`.
- :mod:`.cli`: ``aero build`` / ``aero plot`` commands.

Conventions: body axes B; u = body-frame velocity of the spacecraft relative to the air,
α = atan2(u_z, u_x), β = asin(u_y/|u|); F = ½ρu²A_f C_F_B, τ = ½ρu²A_f L C_τ_B about the
geometric centre. See docs/aero.md.
"""

from sim_server.aero.geometry import Geometry, GeometryError, load_geometry, mesh_geometry
from sim_server.aero.meshio import (
    MeshFormatError,
    read_mesh,
    read_obj,
    read_stl,
    write_obj,
    write_stl,
)
from sim_server.aero.panels import PanelError, Panels
from sim_server.aero.sentman import (
    FlowError,
    FlowState,
    direct_coefficients,
    visible_mask,
    wind_angles,
    wind_unit_vector,
)
from sim_server.aero.table import AeroTable, TableError, angle_grid, build_table

__all__ = [
    "AeroTable",
    "FlowError",
    "FlowState",
    "Geometry",
    "GeometryError",
    "MeshFormatError",
    "PanelError",
    "Panels",
    "TableError",
    "angle_grid",
    "build_table",
    "direct_coefficients",
    "load_geometry",
    "mesh_geometry",
    "read_mesh",
    "read_obj",
    "read_stl",
    "visible_mask",
    "wind_angles",
    "wind_unit_vector",
    "write_obj",
    "write_stl",
]
