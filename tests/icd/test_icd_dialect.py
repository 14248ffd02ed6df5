"""Dialect: XML derived from the dictionary, mavgen output, round trip, id allocation."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pymavlink
import pytest

from icd import dialect
from icd import teledict as td


def test_committed_xml_matches_dictionary() -> None:
    assert dialect.XML_PATH.read_text(encoding="utf-8") == dialect.render_xml(), \
        "icd/vleo_hil.xml is stale: run `python -m icd.dialect`"


def test_committed_module_is_what_mavgen_makes(tmp_path: Path) -> None:
    """The checked-in icd/mavlink_vleo_hil.py (what the FSW imports, so no OBC runs
    mavgen) is byte for byte mavgen's output for the committed XML and this pymavlink."""
    generated = dialect.generate(tmp_path / "gen").read_bytes()
    assert dialect.MODULE_PATH.read_bytes() == generated, \
        "icd/mavlink_vleo_hil.py is stale: run `python -m icd.dialect`"
    assert dialect.load().__file__ == str(dialect.MODULE_PATH)


def test_ids_in_block_and_unused_by_pymavlink_dialects() -> None:
    used: set[int] = set()
    for xml in (Path(pymavlink.__file__).parent / "dialects" / "v20").glob("*.xml"):
        used |= {int(x) for x in re.findall(r'<message id="(\d+)"', xml.read_text())}
    ids = [m.msg_id for m in td.CUSTOM_MESSAGES]
    assert len(set(ids)) == len(ids)
    for i in ids:
        assert td.MSG_ID_FIRST <= i <= td.MSG_ID_LAST
        assert i > 255  # MAVLink 2 only
        assert i not in used
    cmd_ids = [c.mav_cmd for c in td.COMMANDS if not c.standard]
    assert all(td.MSG_ID_FIRST <= c <= td.MSG_ID_LAST for c in cmd_ids)


def test_dialect_number_is_its_own() -> None:
    numbers = set()
    for xml in (Path(pymavlink.__file__).parent / "dialects" / "v20").glob("*.xml"):
        numbers |= {int(x) for x in re.findall(r"<dialect>(\d+)</dialect>", xml.read_text())}
    assert 0 in numbers  # common.xml: the pattern does match
    assert dialect.DIALECT_NUMBER not in numbers
    assert f"<dialect>{dialect.DIALECT_NUMBER}</dialect>" in dialect.render_xml()


def test_generation_in_fresh_cache(tmp_path: Path) -> None:
    py = dialect.generate(tmp_path / "gen")
    text = py.read_text()
    assert "MAVLINK_MSG_ID_VLEO_ABEP = 42100" in text
    assert "MAVLINK_MSG_ID_ATTITUDE_QUATERNION = 31" in text  # common.xml included
    assert 'WIRE_PROTOCOL_VERSION = "2.0"' in text


def _sample_value(ftype: str, i: int) -> float | int | bytes:
    if ftype == "char":
        return f"[{i}, 1.5, \"x\"]".encode()  # a text field (VLEO_EVENT's values)
    if ftype in ("float", "double"):
        return 0.5 + i
    if ftype.startswith("uint64"):
        return 2**40 + i
    return i % 200


@pytest.mark.parametrize("cm", td.CUSTOM_MESSAGES, ids=lambda c: c.name)
def test_custom_message_round_trip(cm: td.CustomMessage) -> None:
    ml = dialect.load()
    cls = ml.mavlink_map[cm.msg_id]
    kwargs = {f: _sample_value(t, i) for i, (f, t) in
              enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True))}
    tx = ml.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = cls(**kwargs).pack(tx)
    assert frame[0] == 0xFD  # MAVLink 2 framing
    rx = ml.MAVLink(None)
    out = rx.parse_buffer(frame)
    assert out is not None and len(out) == 1
    msg = out[0]
    assert msg.get_type() == cm.name
    for f, v in kwargs.items():
        got = getattr(msg, f)
        if isinstance(v, float):
            assert math.isclose(got, v, rel_tol=1e-7), f
        elif isinstance(v, bytes):
            assert got == v.decode(), f
        else:
            assert got == v, f


def test_every_channel_field_exists_in_its_message() -> None:
    ml = dialect.load()
    for c in td.CHANNELS:
        if c.mav_msg == "VLEO_TM_POINT":
            continue
        cls = ml.mavlink_map[getattr(ml, f"MAVLINK_MSG_ID_{c.mav_msg}")]
        assert c.mav_field in cls.fieldnames, c.name


def test_custom_mav_cmd_entries() -> None:
    ml = dialect.load()
    assert ml.VLEO_CMD_THRUSTER_ENABLE == 42150
    assert ml.VLEO_CMD_SET_VOLTAGE == 42151
    assert ml.MAV_CMD_DO_SET_MODE == 176
