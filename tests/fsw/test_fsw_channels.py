"""Every telemetry channel the FSW computes is defined once in the telemetry dictionary."""

from __future__ import annotations

from fsw.app import GNC_CHANNELS
from icd import teledict


def test_every_gnc_channel_is_in_the_dictionary() -> None:
    names = [name for name, _ in GNC_CHANNELS]
    assert len(names) == len(set(names))
    assert [n for n in names if n not in teledict.CHANNEL_ID] == []
