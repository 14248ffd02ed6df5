"""Signing: our verifier against pymavlink's own signer (independent implementation)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavcommon

from icd import signing

KEY = bytes(range(32))


def _signed_frame(key: bytes, ts: int, link_id: int = 0) -> bytes:
    mav = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = ts
    mav.signing.link_id = link_id
    return bytes(mav.command_long_encode(1, 1, 176, 0, 1, 3, 0, 0, 0, 0, 0).pack(mav))


def test_signature_matches_pymavlink_signer() -> None:
    f = _signed_frame(KEY, 123456789)
    assert signing.signature_of(KEY, f[:-6]) == f[-6:]
    assert signing.frame_timestamp(f) == (0, 123456789)


def test_pymavlink_receiver_accepts_what_our_verifier_accepts() -> None:
    """Cross-check: pymavlink's receiver with the key parses the same frame as signed."""
    f = _signed_frame(KEY, 5_000_000)
    rx = mavcommon.MAVLink(None)
    rx.signing.secret_key = KEY
    msg = rx.parse_buffer(f)[0]
    assert msg.get_signed()
    assert signing.SignatureVerifier(KEY).check(f) is signing.Verdict.OK


def test_verdicts() -> None:
    v = signing.SignatureVerifier(KEY)
    f1 = _signed_frame(KEY, 10_000_000)
    assert v.check(f1) is signing.Verdict.OK
    assert v.check(f1) is signing.Verdict.REPLAY
    assert v.check(_signed_frame(KEY, 9_999_999)) is signing.Verdict.REPLAY
    assert v.check(_signed_frame(bytes(32), 20_000_000)) is signing.Verdict.BADSIG
    unsigned = mavcommon.MAVLink(None).heartbeat_encode(6, 8, 0, 0, 4).pack(
        mavcommon.MAVLink(None))
    assert v.check(bytes(unsigned)) is signing.Verdict.UNSIGNED
    # a bad-signature frame with a huge timestamp must not poison the replay window
    assert v.check(_signed_frame(bytes(32), 2**47)) is signing.Verdict.BADSIG
    assert v.check(_signed_frame(KEY, 10_000_001)) is signing.Verdict.OK
    # new stream (link id 3) inside / outside the one-minute window
    assert v.check(_signed_frame(KEY, 10_000_001 - 5_000_000, 3)) is signing.Verdict.OK
    assert v.check(_signed_frame(KEY, 10_000_001 - 7_000_000, 4)) is signing.Verdict.REPLAY


def test_key_files(tmp_path: Path) -> None:
    hexf = tmp_path / "hex.key"
    hexf.write_text(KEY.hex() + "\n")
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    assert signing.read_key(hexf) == KEY == signing.read_key(raw)
    bad = tmp_path / "bad.key"
    bad.write_text("abc")
    with pytest.raises(signing.SigningKeyError, match="64 hex digits or 32 raw bytes"):
        signing.read_key(bad)
    with pytest.raises(signing.SigningKeyError, match="No such file"):
        signing.read_key(tmp_path / "missing.key")


def test_ensure_key_creates_0600_and_is_stable(tmp_path: Path) -> None:
    p = tmp_path / "secrets" / "link.key"
    k1 = signing.ensure_key(p)
    assert len(k1) == 32 and (p.stat().st_mode & 0o777) == 0o600
    assert signing.ensure_key(p) == k1
    os.chmod(p, 0o644)
    with pytest.raises(signing.SigningKeyError, match="too open"):
        signing.ensure_key(p)
