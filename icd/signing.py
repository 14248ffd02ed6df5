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

Replay across boots: the verifier's floor is persisted
(:class:`ReplayFloor`, a small JSON file next to the key, mode 0600) per key
id, the first four bytes of SHA-256 of the key as hex (:func:`key_id`). At
boot every frame whose timestamp is not newer than the floor of the previous
boots is a replay, whatever its stream; every accepted frame moves the floor
(written before the command is acted on). Rotating the key
(:func:`rotate_key`) gives a new key id with its own floor: frames signed with
the old key then fail the signature check, and the old key's floor is kept
in case it comes back.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import json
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


def key_id(key: bytes) -> str:
    """Public name of a key: the first 4 bytes of SHA-256(key), hex (not the key)."""
    return hashlib.sha256(key).digest()[:4].hex()


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, mode 0600 (temporary file + rename)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def rotate_key(path: Path) -> str:
    """Replace the key at ``path`` by a new random one (hex, mode 0600); return its id.

    The ground and every FSW using the file must be restarted; commands signed with
    the old key fail the signature check from then on.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    key = secrets.token_bytes(32)
    _write_private(path, key.hex() + "\n")
    return key_id(key)


def floor_path(key_file: Path) -> Path:
    """Default replay-floor file of a key file: ``<key file>.floor`` beside it."""
    key_file = Path(key_file)
    return key_file.with_name(key_file.name + ".floor")


class ReplayFloor:
    """Newest accepted signing timestamp per key id, persisted across boots and runs.

    File format: JSON object ``{key id: timestamp (10 µs units)}``, mode 0600,
    written atomically on every :meth:`raise_to`. A malformed file is an error
    (:class:`SigningKeyError`), never a silent floor of zero.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._floors: dict[str, int] = {}
        try:
            text = self.path.read_text(encoding="ascii")
        except FileNotFoundError:
            return
        except (OSError, UnicodeDecodeError) as exc:
            raise SigningKeyError(f"replay floor {self.path}: {exc}") from None
        try:
            obj = json.loads(text)
        except (ValueError, RecursionError):
            obj = None
        if not isinstance(obj, dict) or not all(
                isinstance(k, str) and len(k) == 8 and isinstance(v, int)
                and not isinstance(v, bool) and 0 <= v < 1 << 48 for k, v in obj.items()):
            raise SigningKeyError(
                f"replay floor {self.path}: not a JSON object of key id -> timestamp; "
                "delete it only if no captured command may be replayed")
        self._floors = dict(obj)

    def get(self, kid: str) -> int:
        """Floor of key ``kid`` (0 if never used)."""
        return self._floors.get(kid, 0)

    def raise_to(self, kid: str, ts: int) -> bool:
        """Move the floor of ``kid`` up to ``ts`` and write the file; False if the
        write failed (full disk: the floor in memory still holds for this boot)."""
        if ts <= self._floors.get(kid, 0):
            return True
        self._floors[kid] = ts
        try:
            _write_private(self.path, json.dumps(self._floors, sort_keys=True) + "\n")
        except OSError:
            return False
        return True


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

    def __init__(self, key: bytes, floor: ReplayFloor | None = None) -> None:
        if len(key) != 32:
            raise SigningKeyError(f"signing key must be 32 bytes, got {len(key)}")
        self._key = key
        self.key_id = key_id(key)
        self._floor_store = floor
        # timestamps not newer than this came before this boot: replays on any stream
        self.boot_floor = floor.get(self.key_id) if floor is not None else 0
        self._streams: dict[tuple[int, int, int], int] = {}
        self.newest = self.boot_floor
        self.floor_write_errors = 0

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
        if ts <= self.boot_floor:
            return Verdict.REPLAY
        stream = (link_id, frame[5], frame[6])
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return Verdict.REPLAY
        elif ts + NEW_STREAM_WINDOW < self.newest:
            return Verdict.REPLAY
        self._streams[stream] = ts
        self.newest = max(self.newest, ts)
        if self._floor_store is not None and not self._floor_store.raise_to(
                self.key_id, self.newest):
            self.floor_write_errors += 1
        return Verdict.OK
