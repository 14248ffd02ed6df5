"""SpacecraftParams: docs/model.md defaults, TOML loading, errors naming the key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim_server.params import ParamsError, SpacecraftParams


def test_defaults_are_model_section_1() -> None:
    p = SpacecraftParams()
    assert p.mass_kg == 14.0
    assert np.allclose(np.diag(p.inertia), [0.466, 0.432, 0.139])
    C = p.C_RW_array
    assert C.shape == (3, 4)
    assert np.allclose(C[:, 0], [-np.sqrt(3) / 2, 0, 0.5])
    assert np.allclose(np.linalg.norm(C, axis=0), 1.0)
    assert p.wheel_speed_max_rpm == 6000.0 and p.I_RW_kgm2 == 3e-5
    assert p.dipole_max_Am2 == 0.3 and p.eta_c == 0.33 and p.gamma == 0.9


def test_toml_overrides(tmp_path: Path) -> None:
    f = tmp_path / "sc.toml"
    f.write_text("[spacecraft]\nmass_kg = 12.5\ndr_cog_B_m = [0.0, 0.02, 0.0]\n"
                 "dissociation = true\n")
    p = SpacecraftParams.from_toml(f, eta_c=0.2)
    assert p.mass_kg == 12.5 and p.dr_cog_B_m == (0.0, 0.02, 0.0)
    assert p.dissociation is True and p.eta_c == 0.2


@pytest.mark.parametrize("text,key", [
    ("[spacecraft]\nmas_kg = 1.0\n", "mas_kg"),
    ("[spacecraft]\nmass_kg = -1.0\n", "mass_kg"),
    ("[spacecraft]\ndr_cog_B_m = [0.0, 1.0]\n", "dr_cog_B_m"),
    ("[spacecraft]\ndissociation = 1\n", "dissociation"),
    ("[spacecraft]\neta_T = 1.5\n", "eta_T"),
    ("[spacecraft]\nvoltage_nominal_V = 500.0\n", "voltage_nominal_V"),
    ("[spacecraft]\ninertia_B_kgm2 = [[1.0,0,0],[0,1.0,0],[0,0,3.0]]\n", "inertia_B_kgm2"),
])
def test_bad_values_name_the_key(tmp_path: Path, text: str, key: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ParamsError, match=key):
        SpacecraftParams.from_toml(f)


def test_missing_file_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ParamsError, match="not found"):
        SpacecraftParams.from_toml(tmp_path / "nope.toml")
    f = tmp_path / "x.toml"
    f.write_text("[spacecraft\n")
    with pytest.raises(ParamsError, match="invalid TOML"):
        SpacecraftParams.from_toml(f)
