"""The rparam engine: golden bytes worked out by hand, checksums, and every bad-input path."""

from __future__ import annotations

import struct

import pytest

from drivers.codecs.rparam import (
    MAGIC_CHECKSUM,
    RPARAM_GET,
    RPARAM_REPLY,
    RPARAM_SET,
    Param,
    Table,
    expect_port,
    fletcher16,
)
from drivers.errors import DecodeError, EncodeError

T = Table(9, "test", [
    Param(0x00, "count", "H"),
    Param(0x02, "speed", "i", scale=0.01, lo=-100.0, hi=100.0),
    Param(0x06, "temp", "h", scale=0.5, offset=20.0),
    Param(0x08, "gain", "f"),
])


def test_fletcher16_published_vectors() -> None:
    # Published Fletcher-16 results (modulo-255 sums): "abcde" 0xC8F0, "abcdef" 0x2057,
    # "abcdefgh" 0x0627
    assert fletcher16(b"abcde") == 0xC8F0
    assert fletcher16(b"abcdef") == 0x2057
    assert fletcher16(b"abcdefgh") == 0x0627


def test_table_checksum_is_fletcher_of_the_definition() -> None:
    # table id, then per row addr:u16 BE, GomSpace type code, size
    spec = bytes([9]) + bytes.fromhex("0000" "01" "02" "0002" "06" "04" "0006" "05" "02"
                                      "0008" "0c" "04")
    assert T.checksum == fletcher16(spec)


def test_reply_golden_bytes() -> None:
    # count=258 -> 0x0102; speed=-1.5 -> raw -150 -> int32 BE ffffff6a;
    # temp=21.0 -> raw (21-20)/0.5 = 2 -> 0002; gain=1.0 -> float32 BE 3f800000
    body = bytes.fromhex("0000" "0102" "0002" "ffffff6a" "0006" "0002" "0008" "3f800000")
    head = struct.pack(">BBHHHH", 0x55, 9, len(body), T.checksum, 4, 4)
    got = T.encode_values(RPARAM_REPLY, {"count": 258, "speed": -1.5, "temp": 21.0, "gain": 1.0})
    assert got == head + body
    assert T.decode_values(got, RPARAM_REPLY) == {"count": 258, "speed": -1.5, "temp": 21.0,
                                                  "gain": 1.0}


def test_get_full_and_partial() -> None:
    full = T.encode_get()
    assert full == struct.pack(">BBHHHH", 0x00, 9, 0, T.checksum, 0, 0)
    assert T.decode_get(full) == ("count", "speed", "temp", "gain")
    part = T.encode_get(["temp", "count"])
    assert part[10:] == bytes.fromhex("00060000")
    assert T.decode_get(part) == ("temp", "count")


def test_magic_checksum_accepted() -> None:
    raw = bytearray(T.encode_get())
    raw[4:6] = MAGIC_CHECKSUM.to_bytes(2, "big")
    assert T.decode_get(bytes(raw)) == ("count", "speed", "temp", "gain")


def good() -> bytes:
    return T.encode_values(RPARAM_SET, {"count": 1, "speed": 2.0, "temp": 20.0, "gain": 0.5})


def mutate(data: bytes, offset: int, new: bytes) -> bytes:
    b = bytearray(data)
    b[offset : offset + len(new)] = new
    return bytes(b)


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"\x00" * 5, "length"),
        (mutate(good(), 0, b"\x55"), "command"),               # REPLY where SET expected
        (mutate(good(), 1, b"\x08"), "command"),               # other table
        (mutate(good(), 4, b"\x12\x34"), "crc"),               # wrong table checksum
        (mutate(good(), 2, b"\x00\x05"), "length"),            # length field != body
        (good()[:-1], "length"),                               # truncated
        (mutate(good(), 10 + 4, b"\x00\x20"), "command"),      # unknown address 0x0020
        (mutate(good(), 10 + 4, b"\x00\x00"), "command"),      # 'count' twice
        (mutate(good(), 10 + 6, b"\x7f\xff\xff\xff"), "range"),  # speed 2.1e7 > 100
        (mutate(good(), len(good()) - 4, b"\x7f\xc0\x00\x00"), "nonfinite"),  # gain NaN
    ],
)
def test_bad_input(data: bytes, reason: str) -> None:
    with pytest.raises(DecodeError) as ei:
        T.decode_values(data, RPARAM_SET)
    assert ei.value.reason == reason


def test_missing_item() -> None:
    vals = T.encode_values(RPARAM_SET, {"count": 1, "speed": 2.0, "temp": 20.0, "gain": 0.5})
    body = vals[10:-6]  # drop the gain item (addr + 4 bytes)
    head = struct.pack(">BBHHHH", RPARAM_SET, 9, len(body), T.checksum, 3, 3)
    with pytest.raises(DecodeError) as ei:
        T.decode_values(head + body, RPARAM_SET)
    assert ei.value.reason == "length"


def test_get_with_unknown_address_and_odd_length() -> None:
    head = struct.pack(">BBHHHH", RPARAM_GET, 9, 2, T.checksum, 1, 1)
    with pytest.raises(DecodeError, match="unknown address"):
        T.decode_get(head + b"\x00\x03")
    head = struct.pack(">BBHHHH", RPARAM_GET, 9, 3, T.checksum, 1, 1)
    with pytest.raises(DecodeError, match="odd"):
        T.decode_get(head + b"\x00\x00\x00")


@pytest.mark.parametrize("value", [100.01, -100.5, float("nan"), float("inf")])
def test_encode_range(value: float) -> None:
    with pytest.raises(EncodeError):
        T.encode_values(RPARAM_SET, {"count": 1, "speed": value, "temp": 20.0, "gain": 0.5})


def test_encode_requires_every_row() -> None:
    with pytest.raises(EncodeError, match="missing"):
        T.encode_values(RPARAM_SET, {"count": 1})


def test_param_limits_must_fit_type() -> None:
    with pytest.raises(ValueError, match="fit"):
        Param(0, "x", "h", scale=1e-5, lo=-1.0, hi=1.0)


def test_expect_port() -> None:
    expect_port(7)
    with pytest.raises(DecodeError) as ei:
        expect_port(8)
    assert ei.value.reason == "port"
