"""Telemetry dictionary consistency against the message schema."""

from __future__ import annotations

import dataclasses
import re

import pytest

from icd import teledict as td
from vleo_hil import messages as m


def test_names_unique_and_well_formed() -> None:
    names = [c.name for c in td.CHANNELS]
    assert len(set(names)) == len(names)
    for n in names:
        assert re.fullmatch(r"[a-z0-9]+\.[A-Za-z0-9_]+", n), n


def test_limits_nested() -> None:
    for c in td.CHANNELS:
        for lim in (c.yellow, c.red):
            if lim is not None:
                assert lim[0] <= lim[1], c.name
        if c.yellow and c.red:
            assert c.red[0] <= c.yellow[0] and c.yellow[1] <= c.red[1], c.name


def test_sources_name_real_message_fields() -> None:
    for c in td.CHANNELS:
        if c.source in ("TelemetryPoint", "link"):
            continue
        cls_name, _, fld = c.source.partition(".")
        fld = fld.split("[")[0]
        cls = m.REGISTRY[cls_name]
        assert fld in {f.name for f in dataclasses.fields(cls)}, c.source


def test_levels() -> None:
    ch = td.channel("abep.voltage_cmd_V")
    assert ch.level(1500.0) == 0
    assert ch.level(3050.0) == 1
    assert ch.level(3200.0) == 2
    assert ch.level(float("nan")) == 2
    with pytest.raises(td.DictionaryError, match="unknown telemetry channel"):
        td.channel("nope")


def test_command_check() -> None:
    c = td.command("SET_VOLTAGE")
    assert c.check((1500.0,)) == {"voltage_V": 1500.0}
    with pytest.raises(td.DictionaryError, match=r"voltage_V: 3500.0 V outside \[1000.0, 3000.0\]"):
        c.check((3500.0,))
    with pytest.raises(td.DictionaryError, match="not an integer"):
        td.command("SET_MODE").check((1, 2.5))
    with pytest.raises(td.DictionaryError, match="non-finite"):
        c.check((float("inf"),))
    hazardous = {x.name for x in td.COMMANDS if x.hazardous}
    assert {"SET_MODE", "THRUSTER_ENABLE", "SET_VOLTAGE"} <= hazardous


def test_as_json_covers_everything() -> None:
    j = td.as_json()
    assert len(j["channels"]) == len(td.CHANNELS)
    assert [c["name"] for c in j["commands"]] == [c.name for c in td.COMMANDS]
