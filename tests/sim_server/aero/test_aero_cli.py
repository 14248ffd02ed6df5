"""``aero build`` / ``aero plot`` commands (small grids so they run in about a second)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_server.aero import AeroTable, load_geometry, mesh_geometry, write_stl
from sim_server.aero.cli import COEFF_NAMES, add_commands, main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_add_commands_registers_build_and_plot() -> None:
    parser = argparse.ArgumentParser(prog="vleo-hil")
    add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["aero", "build", "--resolution-deg", "30", "--altitude-km", "300"])
    assert args.resolution_deg == 30.0 and args.altitude_km == 300.0 and callable(args.func)
    args = parser.parse_args(["aero", "plot", "--out", "x"])
    assert args.out == Path("x") and callable(args.func)
    with pytest.raises(SystemExit):
        parser.parse_args(["aero", "build", "--geometry", "a.toml", "--mesh", "b.stl"])


def test_build_then_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t.npz"
    assert main(["build", "--resolution-deg", "30", "--panel-size-m", "0.06",
                 "--altitude-km", "300", "--speed-mps", "7700", "--out", str(out)]) == 0
    t = AeroTable.load(out)
    assert t.data.shape == (13, 7, 6)
    assert t.meta["flow"]["speed_mps"] == 7700.0
    assert float(t.meta["flow"]["altitude_km"]) == 300.0
    assert "build_time_s" in t.meta
    plots = tmp_path / "plots"
    assert main(["plot", "--table", str(out), "--out", str(plots)]) == 0
    for name in COEFF_NAMES:
        png = plots / f"{name}.png"
        assert png.read_bytes()[:8] == PNG_MAGIC
    assert "wrote" in capsys.readouterr().out


def test_build_from_stl_mesh(tmp_path: Path) -> None:
    stl = write_stl(tmp_path / "p.stl", mesh_geometry(load_geometry(), 0.1).triangles_B_m())
    out = tmp_path / "m.npz"
    assert main(["build", "--mesh", str(stl), "--resolution-deg", "45", "--panel-size-m",
                 "0.08", "--a-ref-m2", "0.05", "--out", str(out)]) == 0
    t = AeroTable.load(out)
    assert t.A_ref_m2 == 0.05 and t.meta["geometry"]["mesh_file"] == str(stl)
    assert np.all(np.isfinite(t.data))


def test_module_entry_point_help() -> None:
    res = subprocess.run([sys.executable, "-m", "sim_server.aero", "build", "--help"],
                         capture_output=True, text=True, check=True)
    assert "--resolution-deg" in res.stdout and "--mesh" in res.stdout
