"""UartLink: the same contract over a real pty (pyserial on the FSW side) and over Zenoh.

The simulator side paces device-to-FSW bytes at the baud rate against simulation
time; the FSW side reads them and deframes them per device kind (SLIP for the
Twinkle, OEM7 for the OEM719). Counts are bytes, and the FSW must end every tick
holding exactly the bytes the simulator released for it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers.codecs import oem719, twinkle
from drivers.errors import RejectCounters
from drivers.links import LinkError
from drivers.uart.link import UART_PORT, UartLink
from drivers.uart.pacing import LinePacer
from vleo_hil.harness import BusSpec, DeviceSpec, uart_device_path
from vleo_hil.messages import GpsSample, StarTrackerSample
from vleo_hil.zenoh_session import ZenohSettings, close_shared, free_tcp_port, loopback_endpoint

BAUD = 115200
BYTE_NS = 10 * 1_000_000_000 / BAUD  # 86.8 µs


def test_line_pacer_releases_bytes_at_their_line_time() -> None:
    p = LinePacer(BAUD)
    p.write(b"x" * 100, now_ns=0)
    assert p.release(0) == b""
    # byte k (1-based) is out at ceil(k * 10 / baud) s; check the closed form at each edge
    for k in (1, 17, 99, 100):
        t = -(-k * 10 * 1_000_000_000 // BAUD)
        p.release(t - 1)
        assert p.bytes_released == k - 1
        p.release(t)
        assert p.bytes_released == k
    # a write while the line is busy starts when it is free, not at the write time
    p2 = LinePacer(9600)
    p2.write(b"a" * 10, 0)
    p2.write(b"b" * 10, 1)
    assert p2.line_free_ns == pytest.approx(20 * 10 / 9600 * 1e9, abs=2)
    assert p2.release(10**9) == b"a" * 10 + b"b" * 10
    p3 = LinePacer(9600)
    p3.write(b"zz", 0)
    assert p3.flush() == b"zz" and p3.queued == 0
    with pytest.raises(ValueError, match="baud"):
        LinePacer(0)
    with pytest.raises(BufferError, match="max_queue"):
        LinePacer(9600, max_queue=4).write(b"12345", 0)


def spec(interface: str, tmp: Path) -> BusSpec:
    return BusSpec("uart_t", "uart", interface, "uart_t", 0, str(tmp / "ttyT") if interface
                   == "pty" else "", BAUD)


@pytest.fixture(params=["pty", "zenoh"])
def pair(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[UartLink, UartLink]]:
    ep = loopback_endpoint(free_tcp_port())
    settings = ZenohSettings().with_endpoint(ep, listen=True)
    s = spec(request.param, tmp_path)
    dev = UartLink(s, "device", RejectCounters(), ep, settings)
    fsw = UartLink(s, "fsw", RejectCounters(), ep, settings, open_timeout_s=5.0)
    yield dev, fsw
    fsw.close()
    dev.close()
    if request.param == "zenoh":
        close_shared()


def tracker() -> DeviceSpec:
    return DeviceSpec("st", "twinkle", "uart_t", 2.0, None, 500_000_000)


def test_star_tracker_request_and_reply_through_the_line(pair: tuple[UartLink, UartLink]) -> None:
    dev, fsw = pair
    d_port, f_port = dev.port(tracker()), fsw.port(tracker())
    req = twinkle.encode_request(1, 5)
    f_port.send(req, UART_PORT)
    dev.wait_rx(fsw.tx_count, 0, 5.0)
    assert fsw.tx_count == len(twinkle.frame(req)) and dev.rx_count == fsw.tx_count
    assert [p.payload for p in d_port.receive()] == [req]
    sol = twinkle.encode_solution(StarTrackerSample(
        t_ns=100_000_000, tracker_id=1, q_ECI2S=(0.5, 0.5, 0.5, 0.5), valid=True,
        star_count=9), 5)
    n = len(twinkle.frame(sol))
    dev.advance(100_000_000)
    d_port.send(sol, UART_PORT)
    # released byte by byte as simulated time passes, never ahead of the line
    half = 100_000_000 + int(n // 2 * BYTE_NS) + 1
    dev.advance(half)
    assert dev.tx_count == n // 2
    fsw.wait_rx(dev.tx_count, half, 5.0)
    assert fsw.rx_count == n // 2 and f_port.receive() == []  # half a frame: nothing yet
    dev.advance(200_000_000)
    assert dev.tx_count == n
    fsw.wait_rx(dev.tx_count, 200_000_000, 5.0)
    got = f_port.receive()
    assert [p.payload for p in got] == [sol]
    assert twinkle.decode_solution(got[0].payload)[0].star_count == 9


def test_gps_log_stream_and_line_noise(pair: tuple[UartLink, UartLink]) -> None:
    dev, fsw = pair
    gps = DeviceSpec("gps", "oem719", "uart_t", 1.0, None, 1_000_000_000)
    d_port, f_port = dev.port(gps), fsw.port(gps)
    frames = [oem719.encode_bestxyz(GpsSample(
        t_ns=0, r_ECEF_m=(6.6e6, float(k), 0.0), v_ECEF_mps=(0.0, 7.6e3, 0.0), gps_week=1684,
        gps_ms=k * 1000, valid=True, sigma_r_m=1.5)) for k in range(3)]
    for k, f in enumerate(frames):
        dev.advance(k * 1_000_000_000)
        d_port.send(f, 0)
    dev.advance(3_000_000_000, flush=True)
    fsw.wait_rx(dev.tx_count, 0, 5.0)
    assert [p.payload for p in f_port.receive()] == frames
    # garbage on the line: the deframer counts it and finds the next good log
    dev.inject(b"\xaa\x44\x12\x1c" + b"\x00" * 40 + b"noise")
    d_port.send(frames[0], 0)
    dev.advance(4_000_000_000)
    fsw.wait_rx(dev.tx_count, 0, 5.0)
    import time

    time.sleep(0.05)
    fsw.pump(0)
    assert [p.payload for p in f_port.receive()] == [frames[0]]
    assert fsw.rejects.total >= 1


def test_one_device_per_line_and_missing_pty_is_a_clear_error(tmp_path: Path) -> None:
    ep = loopback_endpoint(free_tcp_port())
    s = spec("pty", tmp_path)
    dev = UartLink(s, "device", RejectCounters(), ep)
    try:
        dev.port(tracker())
        with pytest.raises(LinkError, match="already carries st"):
            dev.port(DeviceSpec("st2", "twinkle", "uart_t", 2.0, None, 500_000_000))
    finally:
        dev.close()
    assert not (tmp_path / "ttyT").exists()  # the symlink went with the link
    with pytest.raises(LinkError, match=r"cannot open .*ttyT after 0 s"):
        UartLink(s, "fsw", RejectCounters(), ep, open_timeout_s=0.2)
    with pytest.raises(LinkError, match="no UART framing for kind 'gsw600'"):
        UartLink(s, "device", RejectCounters(), ep).port(
            DeviceSpec("w", "gsw600", "uart_t", 10.0, None, 100_000_000))


def test_default_pty_path_is_per_run() -> None:
    a = uart_device_path(BusSpec("uart1", "uart", "pty"), "tcp/127.0.0.1:7447")
    b = uart_device_path(BusSpec("uart1", "uart", "pty"), "tcp/127.0.0.1:7448")
    assert a != b and a.endswith("-uart1")
    assert uart_device_path(BusSpec("u", "uart", "serial", device_path="/dev/ttyS1"), "x") == (
        "/dev/ttyS1")


def test_fsw_side_survives_a_closed_pty_without_a_traceback(tmp_path: Path) -> None:
    """The simulator's pty gone (end of a run), the FSW keeps writing requests and
    reading: the link marks itself hung up, no exception (write gives EIO here; flush's
    tcdrain raising termios.error when the master closes mid-drain is caught the same way,
    a race this test does not force)."""
    ep = loopback_endpoint(free_tcp_port())
    s = spec("pty", tmp_path)
    dev = UartLink(s, "device", RejectCounters(), ep, None)
    fsw = UartLink(s, "fsw", RejectCounters(), ep, None, open_timeout_s=5.0)
    f_port = fsw.port(tracker())
    dev.port(tracker())
    f_port.send(twinkle.encode_request(1, 1), UART_PORT)
    assert not fsw.hung_up and fsw.tx_count > 0
    dev.close(linger_s=0.0)
    for seq in range(2, 6):  # the other end is gone: every write and read is harmless
        f_port.send(twinkle.encode_request(1, seq), UART_PORT)
        assert fsw.pump(0) == 0
    assert fsw.hung_up
    fsw.close()  # and so is closing
