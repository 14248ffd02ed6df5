"""Command history from the FSW's two acks: IN_PROGRESS, then the outcome with reason."""

from __future__ import annotations

from ground.archive import Archive
from ground.station import GroundStation
from icd import dialect


def _station() -> GroundStation:
    return GroundStation(Archive("sqlite://:memory:"), ("127.0.0.1", 0), ("127.0.0.1", 9),
                         None)


def _fsw_frames(*msgs: object) -> list[bytes]:
    ml = dialect.load()
    mav = ml.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for mm in msgs:
        out.append(bytes(mm(mav).pack(mav)))  # type: ignore[operator]
        mav.seq = (mav.seq + 1) & 0xFF
    return out


def test_set_mode_that_did_not_stick_is_failed_with_reason_and_mode() -> None:
    st = _station()
    try:
        cid = st.send_command("SET_MODE", {"base_mode": 1, "mode": 3}, confirmed=True)
        (entry,) = [c for c in st.commands if c["id"] == cid]
        assert entry["status"] == "sent"
        frames = _fsw_frames(
            lambda mav: mav.command_ack_encode(176, 5, 100, 0, 255, 190),
            lambda mav: mav.statustext_encode(4, b"CMD 176 -> ACQUIRE: pointing error above limit"),
            lambda mav: mav.command_ack_encode(176, 4, 100, 2, 255, 190))
        st.ingest(frames[0])
        assert entry["status"] == "acked" and entry["result"] == "IN_PROGRESS"
        for f in frames[1:]:
            st.ingest(f)
        assert entry["status"] == "failed" and entry["result"] == "FAILED"
        assert entry["mode"] == "ACQUIRE"
        assert entry["reason"] == "-> ACQUIRE: pointing error above limit"
        st.archive.flush()
        row = st.archive.commands()[0]
        assert row[4] == "failed" and row[5] == 4
        assert row[6] == "FAILED: -> ACQUIRE: pointing error above limit"
        assert st.stats.commands_acked == 1 and st.stats.commands_failed == 1
        # the reason STATUSTEXT is joined to the command, not logged as a plain statustext
        assert not [e for e in st.events if e["kind"] == "statustext"]
    finally:
        st.close()


def test_executed_command() -> None:
    st = _station()
    try:
        cid = st.send_command("PING", {})
        for f in _fsw_frames(lambda mav: mav.command_ack_encode(42153, 5, 100, 0, 255, 190),
                             lambda mav: mav.command_ack_encode(42153, 0, 100, -1, 255, 190)):
            st.ingest(f)
        (entry,) = [c for c in st.commands if c["id"] == cid]
        assert entry["status"] == "executed" and entry["result"] == "ACCEPTED"
        assert "mode" not in entry and st.stats.commands_executed == 1
    finally:
        st.close()
