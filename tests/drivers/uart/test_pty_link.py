"""PtyLink on real pseudo-terminals, read by pyserial as the FSW would read /dev/ttyS1."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import serial

from drivers.codecs import twinkle
from drivers.codecs.slip import SlipDeframer
from drivers.uart.pty_link import PtyLink
from vleo_hil.messages import StarTrackerSample


class LockstepClock:
    """A simulation clock that moves only when told to (as in lockstep runs)."""

    def __init__(self) -> None:
        self.t_ns = 0

    def now_ns(self) -> int:
        return self.t_ns


def read_all(port: serial.Serial, expect: int, timeout_s: float = 2.0) -> bytes:
    """Read from the pty until ``expect`` bytes came or the (wall) timeout passed."""
    out = bytearray()
    deadline = time.monotonic() + timeout_s
    while len(out) < expect and time.monotonic() < deadline:
        chunk = port.read(expect - len(out))
        out += chunk
        if not chunk:
            time.sleep(0.001)
    # anything beyond `expect` that is already there would be a pacing error
    time.sleep(0.02)
    out += port.read(4096)
    return bytes(out)


@pytest.fixture
def link() -> Iterator[tuple[PtyLink, LockstepClock, serial.Serial]]:
    clock = LockstepClock()
    lk = PtyLink(9600, clock)
    port = serial.Serial(lk.slave_path, 9600, timeout=0.05)
    yield lk, clock, port
    port.close()
    lk.close()


def test_bytes_are_released_at_the_baud_rate(
    link: tuple[PtyLink, LockstepClock, serial.Serial],
) -> None:
    lk, clock, port = link
    data = bytes(range(256)) * 2  # 8-bit clean, including 0x00, 0x0A, 0x0D, 0x11, 0x13, 0xC0
    lk.write(data)
    byte_ns = 10 * 10**9 / 9600  # 10 bits per byte at 9600 bit/s: 1.0417 ms
    assert lk.line_free_ns == pytest.approx(len(data) * byte_ns, abs=1)
    assert lk.pump() == 0
    clock.t_ns = int(100 * byte_ns) - 1  # just before the 100th byte is complete
    assert lk.pump() == 99
    clock.t_ns = int(100 * byte_ns) + 1
    assert lk.pump() == 1
    assert read_all(port, 100) == data[:100]
    clock.t_ns = int(len(data) * byte_ns) + 1
    lk.pump()
    assert read_all(port, len(data) - 100) == data[100:]
    assert lk.next_due_ns() is None and lk.bytes_tx == len(data)


def test_back_to_back_writes_queue_behind_each_other(
    link: tuple[PtyLink, LockstepClock, serial.Serial],
) -> None:
    lk, clock, _ = link
    lk.write(b"a" * 10)
    clock.t_ns = 1_000_000  # 1 ms later: the first write still occupies the line
    lk.write(b"b" * 10)
    byte_ns = 10 * 10**9 / 9600
    assert lk.line_free_ns == pytest.approx(20 * byte_ns, abs=2)
    due = lk.next_due_ns()
    assert due == pytest.approx(byte_ns, abs=1)
    # an idle line starts a new write at the current time
    clock.t_ns = 10**9
    lk.pump()
    lk.write(b"c")
    assert lk.line_free_ns == pytest.approx(10**9 + byte_ns, abs=1)


def test_fsw_to_emulator_direction(link: tuple[PtyLink, LockstepClock, serial.Serial]) -> None:
    lk, _, port = link
    req = twinkle.frame(twinkle.encode_request(0, 5))
    port.write(req)
    port.flush()
    got = b""
    deadline = time.monotonic() + 2.0
    while len(got) < len(req) and time.monotonic() < deadline:
        got += lk.read()
        time.sleep(0.001)
    assert got == req


def test_slip_frames_through_the_pty_with_garbage(
    link: tuple[PtyLink, LockstepClock, serial.Serial],
) -> None:
    lk, clock, port = link
    sol = StarTrackerSample(t_ns=7, tracker_id=0, q_ECI2S=(1.0, 0.0, 0.0, 0.0), valid=True,
                            star_count=9)
    frames = [twinkle.encode_solution(sol, s) for s in range(3)]
    stream = b"\x13\x11 line noise \xdb" + b"".join(twinkle.frame(f) for f in frames)
    lk.write(stream)
    clock.t_ns = 10**10
    lk.pump()
    deframer = SlipDeframer()
    got = deframer.feed(read_all(port, len(stream)))
    assert got == frames
    assert [twinkle.decode_solution(f)[1] for f in got] == [0, 1, 2]


def test_queue_limit_and_bad_config() -> None:
    clock = LockstepClock()
    with PtyLink(115200, clock, max_queue=10) as lk:
        lk.write(b"x" * 10)
        with pytest.raises(BufferError):
            lk.write(b"y")
    with pytest.raises(ValueError, match="baud"):
        PtyLink(0, clock)


def test_byte_rate_equals_baud_over_ten_in_simulated_time() -> None:
    # one simulated second at 115200 bit/s, 8N1: exactly 11520 bytes leave the line
    clock = LockstepClock()
    with PtyLink(115200, clock) as lk, serial.Serial(lk.slave_path, 115200, timeout=0) as port:
        lk.write(bytes(20000))
        released = 0
        got = 0
        for ms in range(1, 1001):
            clock.t_ns = ms * 1_000_000
            released += lk.pump()
            got += len(port.read(4096))
        assert released == 11520
        got += len(read_all(port, 11520 - got))
        assert got == 11520
        # byte 11521 ends at ceil(11521 * 10 / 115200 s) = 1.000086806 s
        assert lk.next_due_ns() == 1_000_086_806


def test_unread_slave_overruns_instead_of_growing() -> None:
    clock = LockstepClock()
    with PtyLink(10**6, clock, max_queue=100_000) as lk:
        for _ in range(3):
            lk.write(bytes(90_000))
            clock.t_ns += 10**9
            lk.pump()
        assert lk.backlog <= 100_000
        assert lk.overrun_bytes > 0
        assert lk.bytes_tx + lk.backlog + lk.overrun_bytes == 270_000
