"""Harness keys of the device layer: UART buses, device/bus compatibility, mountings."""

from __future__ import annotations

import re

import pytest

from vleo_hil.harness import HarnessError, default_harness_path, load_harness, parse_harness

DEFAULT = default_harness_path().read_text()


def expect(text: str, pattern: str, needle: str) -> None:
    with pytest.raises(HarnessError) as ei:
        parse_harness(text, "h.toml")
    msg = str(ei.value)
    line = next(no for no, ln in enumerate(text.splitlines(), 1) if needle in ln)
    assert re.search(pattern, msg), msg
    assert msg.startswith(f"h.toml:{line}:"), msg


def test_default_harness_has_every_device_of_the_issue_table() -> None:
    h = load_harness()
    kinds = [d.kind for d in h.devices.values()]
    assert {k: kinds.count(k) for k in set(kinds)} == {
        "gsw600": 4, "gst600": 1, "fss": 2, "m315": 1, "ppu": 1, "mpu3300": 1, "twinkle": 2,
        "oem719": 1}
    for d in h.devices.values():
        want = "uart" if d.kind in ("twinkle", "oem719") else "can"
        assert h.buses[d.bus].type == want, d.name
    uarts = [b for b in h.buses.values() if b.type == "uart"]
    assert len(uarts) == 3 and all(b.baud == 115200 and b.interface == "pty" for b in uarts)
    assert h.devices["sun_sensor_1"].q_B2S == pytest.approx((0.7071067811865476,
                                                             0.7071067811865476, 0.0, 0.0))


def test_uart_errors_name_the_line() -> None:
    bad = DEFAULT.replace('bus = "uart2"', 'bus = "uart1"')
    lines = bad.splitlines()
    start = lines.index("[devices.star_tracker_2]")
    line = next(i for i in range(start, len(lines)) if lines[i] == 'bus = "uart1"') + 1
    with pytest.raises(HarnessError, match=rf"^h\.toml:{line}: devices\.star_tracker_2\.bus: "
                                           r"UART uart1 already carries star_tracker_1"):
        parse_harness(bad, "h.toml")
    bad = DEFAULT.replace('[buses.uart1]\ntype = "uart"\ninterface = "pty"',
                          '[buses.uart1]\ntype = "uart"\ninterface = "rs485"')
    expect(bad, r"buses\.uart1\.interface: unknown UART interface 'rs485'", "rs485")


def test_kind_must_fit_the_bus_type() -> None:
    bad = DEFAULT.replace('kind = "gsw600"\nbus = "can0"\naddress = 21',
                          'kind = "gsw600"\nbus = "uart1"')
    with pytest.raises(HarnessError, match=r"devices\.wheel_1\.bus: a gsw600 cannot sit on "
                                           r"uart bus uart1 \(needs can or zenoh\)"):
        parse_harness(bad, "h.toml")


def test_mounting_is_checked() -> None:
    for q, why in (("[1.0, 0.0, 0.0]", "expected 4 numbers"), ("[1.0, 1.0, 0.0, 0.0]",
                   "not a unit quaternion"), ('[1.0, 0.0, "x", 0.0]', "expected 4 numbers")):
        bad = DEFAULT.replace("q_B2S = [0.707106781, 0.707106781, 0.0, 0.0]", f"q_B2S = {q}")
        expect(bad, rf"devices\.sun_sensor_1\.q_B2S: {why}", f"q_B2S = {q}")
    bad = DEFAULT.replace('kind = "ppu"\nbus = "can0"',
                          'kind = "ppu"\nq_B2S = [1.0, 0.0, 0.0, 0.0]\nbus = "can0"')
    with pytest.raises(HarnessError, match=r"devices\.ppu\.q_B2S: a ppu has no sensor frame"):
        parse_harness(bad, "h.toml")
