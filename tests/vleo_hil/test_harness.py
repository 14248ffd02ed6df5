"""Harness loader: the packaged default loads; every bad file names line, key and problem."""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import pytest

from vleo_hil.harness import (
    DEFAULT_WING_LAYOUT,
    WING_LAYOUTS,
    HarnessError,
    default_harness_path,
    load_harness,
    parse_harness,
)

DEFAULT = default_harness_path().read_text()


def test_default_harness_loads_and_is_consistent() -> None:
    h = load_harness()
    assert h.step_ns == 100_000_000
    assert h.epoch_utc.isoformat() == "2012-04-18T00:00:00+00:00"
    assert {d.kind for d in h.devices.values()} >= {"mpu3300", "twinkle", "gsw600", "oem719"}
    assert len(h.devices_of("gsw600")) == 4
    for d in h.devices.values():
        assert d.bus in h.buses
        assert d.period_ns % h.step_ns == 0


def line_of(text: str, needle: str) -> int:
    for no, line in enumerate(text.splitlines(), 1):
        if needle in line:
            return no
    raise AssertionError(needle)


def expect(text: str, pattern: str, line: int | None) -> None:
    with pytest.raises(HarnessError) as ei:
        parse_harness(text, "h.toml")
    msg = str(ei.value)
    assert re.search(pattern, msg), msg
    if line is not None:
        assert msg.startswith(f"h.toml:{line}:"), msg


def test_unknown_bus_names_the_line_of_the_key() -> None:
    bad = DEFAULT.replace('bus = "can0"\naddress = 23', 'bus = "can1"\naddress = 23')
    expect(bad, r"devices\.wheel_3\.bus: unknown bus 'can1' \(buses: can0, zenoh\)",
           line_of(bad, '"can1"'))


def test_duplicate_address() -> None:
    bad = DEFAULT.replace("address = 24", "address = 23")
    expect(bad, r"devices\.wheel_4\.address: address 23 on can0 is already used by wheel_3",
           line_of(bad, "address = 23") + 6)


def test_rate_not_a_multiple_of_the_step() -> None:
    bad = DEFAULT.replace("rate_Hz = 2.0", "rate_Hz = 3.0")
    expect(bad, r"star_tracker_1\.rate_Hz: period 0\.333333 s is not a multiple",
           line_of(bad, "rate_Hz = 3.0"))


def test_unknown_key_and_kind() -> None:
    bad = DEFAULT.replace('kind = "mpu3300"', 'kind = "mpu3300"\nspeed = 3')
    expect(bad, r"devices\.gyro\.speed: unknown key", line_of(bad, "speed = 3"))
    bad = DEFAULT.replace('kind = "mpu3300"', 'kind = "mpu9250"')
    expect(bad, r"unknown device kind 'mpu9250'", line_of(bad, "mpu9250"))


def test_can_interfaces_are_python_cans_own() -> None:
    """Every interface python-can lists is accepted (the lab adapters of a real OBC),
    with its channel and bitrate; anything else is an error naming the file and line."""
    import can

    from vleo_hil.harness import parse_harness

    for iface in sorted(can.interfaces.VALID_INTERFACES):
        text = DEFAULT.replace('interface = "zenoh"', f'interface = "{iface}"')
        bus = parse_harness(text).buses["can0"]
        assert (bus.interface, bus.channel, bus.bitrate_bps) == (iface, "can0", 1_000_000)
    example = Path(str(resources.files("vleo_hil") / "data" / "harness_obc_example.toml"))
    h = load_harness(example)
    assert (h.buses["can0"].interface, h.buses["can0"].bitrate_bps) == ("socketcan", 1_000_000)
    assert {h.buses[b].interface for b in ("uart1", "uart2", "uart3")} == {"serial"}


def test_mavlink_hosts_default_to_loopback_and_are_checked() -> None:
    h = parse_harness(DEFAULT)
    assert (h.ground_host, h.fsw_host) == ("127.0.0.1", "127.0.0.1")
    two = DEFAULT.replace("[ground]\n", '[ground]\nhost = "10.203.0.1"\nfsw_host = "10.203.0.2"\n')
    h = parse_harness(two)
    assert (h.ground_host, h.fsw_host) == ("10.203.0.1", "10.203.0.2")
    bad = DEFAULT.replace("[ground]\n", '[ground]\nhost = "sim.local"\n')
    expect(bad, r"ground\.host: not an IPv4 address: 'sim.local'", line_of(bad, "sim.local"))


def test_wrong_types_and_values() -> None:
    bad = DEFAULT.replace("step_s = 0.1", 'step_s = "fast"')
    expect(bad, r"run\.step_s: expected int/float, got 'fast'", line_of(bad, "step_s"))
    bad = DEFAULT.replace('interface = "zenoh"', 'interface = "slcann"')
    expect(bad, r"unknown CAN interface 'slcann' \(one of .*slcan, socketcan",
           line_of(bad, "slcann"))
    bad = DEFAULT.replace('epoch_utc = "2012-04-18T00:00:00Z"', 'epoch_utc = "yesterday"')
    expect(bad, r"run\.epoch_utc: not an ISO 8601", line_of(bad, "yesterday"))
    bad = DEFAULT.replace("csp_address = 1", "csp_address = 40")
    expect(bad, r"fsw\.csp_address: CSP address 0\.\.31, got 40", line_of(bad, "csp_address"))
    bad = DEFAULT.replace("address = 10", "address = 1")
    expect(bad, r"devices\.gyro\.address: address 1 is the flight computer's", None)


def test_missing_sections_and_syntax_errors() -> None:
    expect("[run]\nstep_s = 0.1\n", r"h\.toml: buses: missing required table", None)
    expect(DEFAULT.replace("[buses.can0]", "[buses.can0"), r"invalid TOML: .*line \d+", None)
    expect(DEFAULT.replace('kind = "gsw600"\nbus = "can0"\naddress = 21', 'kind = "gsw600"'),
           r"devices\.wheel_1\.bus: missing required key", None)


def test_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(HarnessError, match="cannot read harness"):
        load_harness(tmp_path / "nope.toml")


def test_moving_a_device_to_another_bus_is_a_config_change() -> None:
    block = '[devices.magnetometer]\nkind = "m315"\nbus = "can0"\naddress = 14'
    assert block in DEFAULT
    moved = DEFAULT.replace(block, '[devices.magnetometer]\nkind = "m315"\nbus = "zenoh"')
    h = parse_harness(moved)
    assert h.devices["magnetometer"].bus == "zenoh"
    assert h.devices["magnetometer"].address is None
    assert parse_harness(DEFAULT).devices["magnetometer"].bus == "can0"


def test_tiny_and_huge_rates_and_steps_are_errors_not_overflows() -> None:
    gyro = '[devices.gyro]\nkind = "mpu3300"\nbus = "can0"\naddress = 10\nrate_Hz = 10.0'
    assert gyro in DEFAULT
    for rate in ("1e-300", "1e300", "0.0"):
        bad = DEFAULT.replace(gyro, gyro.replace("rate_Hz = 10.0", f"rate_Hz = {rate}"))
        expect(bad, r"devices\.gyro\.rate_Hz: must be", None)
    expect(DEFAULT.replace("step_s = 0.1", "step_s = 1e300"), r"run\.step_s: must be in", None)
    expect(DEFAULT.replace("rate_Hz = 10.0           #", "rate_Hz = 1e-300 #"),
           r"fsw\.rate_Hz: must be", None)


def test_non_utf8_file_is_a_harness_error(tmp_path: Path) -> None:
    p = tmp_path / "latin1.toml"
    p.write_bytes(DEFAULT.replace("docs/model.md", "Gr\u00fc\u00dfe").encode("latin-1"))
    with pytest.raises(HarnessError, match=r"latin1\.toml: not a UTF-8 text file"):
        load_harness(p)


def test_wing_layout_by_name() -> None:
    text = default_harness_path().read_text()
    assert load_harness().layout == DEFAULT_WING_LAYOUT == "symmetric"
    h = parse_harness(text.replace('layout = "symmetric"', 'layout = "wings_up"'), "h.toml")
    assert h.layout == "wings_up"
    bad = text.replace('layout = "symmetric"', 'layout = "wings_down"')
    with pytest.raises(HarnessError, match=r"h\.toml:\d+: spacecraft\.layout: unknown layout "
                       r"'wings_down' \(layouts: symmetric, wings_up\)"):
        parse_harness(bad, "h.toml")


def test_every_wing_layout_has_packaged_files() -> None:
    """The names the harness accepts are the layouts the simulator has files for."""
    from sim_server.aero.layouts import LAYOUTS, geometry_path, table_path

    assert tuple(LAYOUTS) == WING_LAYOUTS
    for name in WING_LAYOUTS:
        assert geometry_path(name).is_file() and table_path(name).is_file()


def test_device_index_is_assigned_once_per_kind_in_harness_order() -> None:
    """The harness numbers each kind's devices 1, 2, ... in file order; the drivers, the
    emulators and the FSW's watchdog keys all take this number (none counts again)."""
    from fsw.gnc.common import watchdog_key
    from fsw.gnc.config import GncConfig

    h = load_harness()
    for kind in {d.kind for d in h.devices.values()}:
        assert [d.index for d in h.devices_of(kind)] == list(
            range(1, len(h.devices_of(kind)) + 1)), kind
    assert [d.name for d in h.devices_of("gsw600")] == [f"wheel_{i}" for i in range(1, 5)]
    # moving wheel_1 to the end of the file renumbers it 4: the order is the file's
    text = DEFAULT
    start = text.index("[devices.wheel_1]")
    end = text.index("[devices.wheel_2]")
    moved = text[:start] + text[end:] + "\n" + text[start:end]
    h2 = parse_harness(moved)
    assert h2.devices["wheel_1"].index == 4 and h2.devices["wheel_2"].index == 1
    cfg = GncConfig.from_harness(h2)
    keys = {k for k, _ in cfg.timeouts_ns}
    assert {watchdog_key(d.kind, d.index) for d in h2.devices.values()} - {None} == keys
