"""Zenoh session settings: what the config a process opens its session with says."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from vleo_hil.zenoh_session import ZenohSettings, make_config


def test_connect_timeout_reaches_the_zenoh_config() -> None:
    assert json.loads(make_config(ZenohSettings()).get_json("connect/timeout_ms")) == 10000
    cfg = make_config(ZenohSettings(connect_timeout_s=600.0))
    assert json.loads(cfg.get_json("connect/timeout_ms")) == 600000
    assert json.loads(cfg.get_json("connect/exit_on_failure")) is True


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_a_connect_timeout_that_is_not_a_positive_duration_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="connect_timeout_s"):
        make_config(ZenohSettings(connect_timeout_s=bad))


@pytest.mark.parametrize("bad", ["0", "-5", "nan", "soon"])
def test_the_cli_refuses_a_bad_connect_timeout_before_opening_anything(bad: str) -> None:
    r = subprocess.run([sys.executable, "-m", "testbed.cli", "fsw", "--lockstep",
                        "--zenoh-connect-timeout", bad], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert "--zenoh-connect-timeout" in r.stderr
