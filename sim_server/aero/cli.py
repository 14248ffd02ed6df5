"""Command line: ``aero build`` (regenerate the table) and ``aero plot`` (six maps).

The integrator wires :func:`add_commands` into the ``vleo-hil`` CLI; the same commands
run stand-alone as ``python -m sim_server.aero build ...``. Each sub-command sets
``func`` on the parsed namespace: ``args.func(args)`` runs it and returns an exit code.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from sim_server.aero.layouts import DEFAULT_LAYOUT, LAYOUTS
from vleo_hil.clock import WallTimer

COEFF_NAMES = ("C_Fx", "C_Fy", "C_Fz", "C_taux", "C_tauy", "C_tauz")


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``aero build`` and ``aero plot`` on a parent CLI's sub-parsers."""
    aero = subparsers.add_parser("aero", help="free-molecular aerodynamics tables")
    sub = aero.add_subparsers(dest="aero_command", required=True)

    b = sub.add_parser("build", help="compute the (alpha, beta) coefficient table")
    b.add_argument("--resolution-deg", type=float, default=5.0,
                   help="grid step in alpha and beta [deg], must divide 180 (default 5)")
    b.add_argument("--altitude-km", type=float, default=250.0,
                   help="altitude of the NRLMSISE-00 flow state [km] (default 250)")
    b.add_argument("--speed-mps", type=float, default=7750.0,
                   help="relative speed [m/s] (default 7750)")
    src = b.add_mutually_exclusive_group()
    src.add_argument("--layout", choices=sorted(LAYOUTS), default=None,
                     help="a packaged wing layout (default: symmetric); the table is "
                          "written to that layout's packaged file unless --out is given")
    src.add_argument("--geometry", type=Path, default=None,
                     help="platform TOML file (default: the packaged 6U platform)")
    src.add_argument("--mesh", type=Path, default=None,
                     help="STL or OBJ surface mesh instead of a geometry file")
    b.add_argument("--mesh-scale-m", type=float, default=1.0,
                   help="metres per mesh unit (e.g. 0.001 for mm) (default 1)")
    b.add_argument("--a-ref-m2", type=float, default=None,
                   help="reference area [m²] for --mesh (default 0.03)")
    b.add_argument("--l-ref-m", type=float, default=None,
                   help="reference length [m] for --mesh (default 0.2)")
    b.add_argument("--panel-size-m", type=float, default=None,
                   help="largest panel edge [m] (default: from the geometry file, or 0.01)")
    b.add_argument("--alpha-w", type=float, default=0.9,
                   help="energy accommodation coefficient (default 0.9)")
    b.add_argument("--wall-temperature-k", type=float, default=300.0,
                   help="wall temperature [K] (default 300)")
    b.add_argument("--no-shadow", action="store_true", help="disable self-shadowing")
    b.add_argument("--out", type=Path, default=None,
                   help="output .npz (default: the packaged table of the layout)")
    b.set_defaults(func=cmd_build)

    p = sub.add_parser("plot", help="draw the six coefficient maps as PNG")
    p.add_argument("--table", type=Path, default=None,
                   help="table .npz (default: the packaged table of --layout)")
    p.add_argument("--layout", choices=sorted(LAYOUTS), default=DEFAULT_LAYOUT,
                   help="packaged wing layout whose table to plot (default: symmetric)")
    p.add_argument("--out", type=Path, default=Path("aero_plots"),
                   help="output directory (default ./aero_plots)")
    p.set_defaults(func=cmd_plot)


def cmd_build(args: argparse.Namespace) -> int:
    """Build the table with a progress bar and save it."""
    from tqdm import tqdm

    from sim_server.aero.geometry import load_geometry, mesh_geometry
    from sim_server.aero.meshio import read_mesh
    from sim_server.aero.panels import Panels
    from sim_server.aero.sentman import FlowState
    from sim_server.aero.table import angle_grid, build_table, default_table_path

    inputs: dict[str, object] = {}
    if args.mesh is not None:
        tri = read_mesh(args.mesh, args.mesh_scale_m)
        panel = 0.01 if args.panel_size_m is None else args.panel_size_m
        panels = Panels.from_triangles(
            tri, max_edge_m=panel,
            A_ref_m2=0.03 if args.a_ref_m2 is None else args.a_ref_m2,
            L_ref_m=0.2 if args.l_ref_m is None else args.l_ref_m,
        )
        inputs["geometry"] = {"mesh_file": str(args.mesh), "scale_m": args.mesh_scale_m,
                              "panel_size_m": panel}
    else:
        if args.a_ref_m2 is not None or args.l_ref_m is not None:
            print("aero build: --a-ref-m2/--l-ref-m apply to --mesh only; the geometry "
                  "file sets the reference values", file=sys.stderr)
            return 2
        layout_name = args.layout or DEFAULT_LAYOUT
        geom = load_geometry(args.geometry, layout=layout_name)
        panels = mesh_geometry(geom, args.panel_size_m)
        inputs["geometry"] = {
            "file": (str(args.geometry) if args.geometry
                     else f"{LAYOUTS[layout_name].geometry_file} (packaged)"),
            "layout": None if args.geometry else layout_name,
            "panel_size_m": args.panel_size_m or geom.panel_size_m,
            "cog_B_m": geom.cog_B_m.tolist(),
            "toml": geom.source_text,
        }
    flow = FlowState.from_msis(altitude_km=args.altitude_km, speed_mps=args.speed_mps,
                               alpha_W=args.alpha_w, T_W_K=args.wall_temperature_k)
    alpha_deg, beta_deg = angle_grid(args.resolution_deg)
    print(f"aero build: {panels.n_panels} panels, {len(alpha_deg)} x {len(beta_deg)} angles, "
          f"T = {flow.temperature_K:.1f} K, rho = {flow.rho_kgm3:.4g} kg/m3")
    timer = WallTimer()
    with tqdm(total=len(alpha_deg) * len(beta_deg), unit="pt", desc="aero table") as bar:
        table = build_table(panels, flow, args.resolution_deg, shadow=not args.no_shadow,
                            progress=bar.update, inputs=inputs)
    table.meta["build_time_s"] = round(timer.elapsed_s(), 3)
    out = table.save(args.out if args.out is not None
                     else default_table_path(args.layout or DEFAULT_LAYOUT))
    print(f"aero build: wrote {out} in {table.meta['build_time_s']} s")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """Write one PNG per coefficient map over (alpha, beta)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim_server.aero.table import AeroTable

    table = AeroTable.load(args.table, layout=args.layout)
    out_dir: Path = args.out
    out_dir.mkdir(parents=True, exist_ok=True)
    A, B = np.meshgrid(table.alpha_deg, table.beta_deg, indexing="ij")
    written = []
    for k, name in enumerate(COEFF_NAMES):
        fig, ax = plt.subplots(figsize=(8, 4.2), dpi=110)
        mesh = ax.pcolormesh(A, B, table.data[:, :, k], shading="gouraud", cmap="RdBu_r")
        fig.colorbar(mesh, ax=ax, label=name)
        ax.set_xlabel("alpha [deg]")
        ax.set_ylabel("beta [deg]")
        ax.set_xticks(np.arange(-180, 181, 45))
        ax.set_yticks(np.arange(-90, 91, 30))
        ax.set_title(f"{name}(alpha, beta)  (A_ref = {table.A_ref_m2} m², "
                     f"L = {table.L_ref_m} m)")
        path = out_dir / f"{name}.png"
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    print("aero plot: wrote " + ", ".join(str(p) for p in written))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m sim_server.aero {build,plot} ...``."""
    parser = argparse.ArgumentParser(prog="python -m sim_server.aero")
    sub = parser.add_subparsers(dest="command", required=True)
    add_commands(sub)
    args = parser.parse_args(["aero", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))
