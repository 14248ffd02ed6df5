"""MAVLink 2 message signing: key files and the on-board verifier.

Frame layout of a signed MAVLink 2 frame (MAVLink signing spec): header,
payload, CRC, then 13 bytes ``link_id (1) | timestamp (6, LE, 10 µs units since
2015-01-01 UTC) | signature (6)`` with
``signature = SHA-256(secret_key ‖ frame[:-6])[:6]``.

:class:`SignatureVerifier` checks the signature *before* it updates the
per-stream timestamp (pymavlink's own check updates it first, so a forged
frame could poison the replay window), and classifies each rejection as
unsigned, bad signature or replay. It has no clock: a new stream is accepted
if its timestamp is no more than one minute behind the newest timestamp seen
from any stream (the spec's rule with the verifier's own "now" being the
newest authenticated timestamp).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import os
import secrets
import struct
from pathlib import Path

SIGNATURE_BLOCK_LEN = 13
IFLAG_SIGNED = 0x01
NEW_STREAM_WINDOW = 6_000_000  # 60 s in 10 µs units


class SigningKeyError(ValueError):
    """A signing key file is missing, unreadable or malformed."""


PASSPHRASE_PREFIX = b"passphrase:"


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase as MAVProxy's ``signing key`` derives it:
    SHA-256 of the ASCII passphrase (one word: MAVProxy takes its first argument)."""
    if not passphrase or not passphrase.isascii() or any(c.isspace() for c in passphrase):
        raise SigningKeyError("signing passphrase: one word of ASCII characters, no spaces")
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def read_key(path: Path) -> bytes:
    """Read a 32-byte key: the file holds 64 hex digits, exactly 32 raw bytes, or
    ``passphrase:WORD`` (key = :func:`key_from_passphrase`, so that a stock MAVProxy
    with ``signing key WORD`` can command)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key {path}: {exc.strerror}") from None
    if data.startswith(PASSPHRASE_PREFIX):
        try:
            word = data[len(PASSPHRASE_PREFIX):].decode("ascii").strip()
        except UnicodeDecodeError:
            raise SigningKeyError(f"signing key {path}: passphrase is not ASCII") from None
        return key_from_passphrase(word)
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == 32:
        return data
    raise SigningKeyError(
        f"signing key {path}: expected 64 hex digits or 32 raw bytes, got {len(data)} bytes"
    )


def ensure_key(path: Path) -> bytes:
    """Read the key at ``path``, creating a random one (hex, mode 0600) if absent."""
    path = Path(path)
    if path.exists():
        mode = path.stat().st_mode & 0o777
        if mode & 0o077:
            raise SigningKeyError(
                f"signing key {path}: permissions {oct(mode)} too open (want 0600)")
        return read_key(path)
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    key = secrets.token_bytes(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    return key


def signature_of(key: bytes, frame_wo_sig: bytes) -> bytes:
    """The 6-byte MAVLink 2 signature of everything up to the signature."""
    return hashlib.sha256(key + frame_wo_sig).digest()[:6]


def frame_timestamp(frame: bytes) -> tuple[int, int]:
    """(link_id, timestamp) of a signed frame."""
    link_id = frame[-SIGNATURE_BLOCK_LEN]
    lo, hi = struct.unpack("<IH", frame[-12:-6])
    return link_id, lo + (hi << 32)


class Verdict(enum.Enum):
    """Result of checking one frame."""

    OK = "ok"
    UNSIGNED = "unsigned"
    BADSIG = "badsig"
    REPLAY = "replay"


class SignatureVerifier:
    """Verifies signed frames and rejects replays, per (link_id, sysid, compid) stream."""

    def __init__(self, key: bytes) -> None:
        if len(key) != 32:
            raise SigningKeyError(f"signing key must be 32 bytes, got {len(key)}")
        self._key = key
        self._streams: dict[tuple[int, int, int], int] = {}
        self.newest = 0

    def check(self, frame: bytes) -> Verdict:
        """Classify one complete MAVLink frame (bytes as received)."""
        if len(frame) < 12 or frame[0] != 0xFD or not (frame[2] & IFLAG_SIGNED):
            return Verdict.UNSIGNED
        if len(frame) < 12 + SIGNATURE_BLOCK_LEN:
            return Verdict.BADSIG
        sig = signature_of(self._key, bytes(frame[:-6]))
        if not hmac.compare_digest(sig, bytes(frame[-6:])):
            return Verdict.BADSIG
        link_id, ts = frame_timestamp(frame)
        stream = (link_id, frame[5], frame[6])
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return Verdict.REPLAY
        elif ts + NEW_STREAM_WINDOW < self.newest:
            return Verdict.REPLAY
        self._streams[stream] = ts
        self.newest = max(self.newest, ts)
        return Verdict.OK
