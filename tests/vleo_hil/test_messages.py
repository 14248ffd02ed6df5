"""Message schema: round trip of every message, validation of bad values."""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import math
from typing import Any, get_args, get_origin, get_type_hints

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vleo_hil import messages as m

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
ints = st.integers(min_value=0, max_value=2**62)


def strategy_for(hint: Any) -> st.SearchStrategy[Any]:
    origin = get_origin(hint)
    if hint is float:
        return finite
    if hint is bool:
        return st.booleans()
    if isinstance(hint, type) and issubclass(hint, enum.IntEnum):
        return st.sampled_from(list(hint))
    if hint is int:
        return ints
    if hint is str:
        return st.text(max_size=20)
    if origin is tuple:
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(strategy_for(args[0]), max_size=6).map(tuple)
        return st.tuples(*(strategy_for(a) for a in args))
    raise AssertionError(f"no strategy for {hint!r}")


def message_strategy(cls: type[m.Message]) -> st.SearchStrategy[m.Message]:
    hints = get_type_hints(cls, globalns=vars(m))
    fields = {f.name: strategy_for(hints[f.name]) for f in dataclasses.fields(cls)}
    return st.builds(cls, **fields)


ALL = sorted(m.message_types(), key=lambda c: c.__name__)


def test_every_message_is_frozen_slotted_and_carries_sample_time() -> None:
    assert len(ALL) >= 15
    for cls in ALL:
        params = cls.__dataclass_params__  # type: ignore[attr-defined]
        assert params.frozen, cls
        assert hasattr(cls, "__slots__"), cls
        assert dataclasses.fields(cls)[0].name == "t_ns", cls


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_round_trip(cls: type[m.Message], data: st.DataObject) -> None:
    msg = data.draw(message_strategy(cls))
    wire = m.encode(msg)
    back = m.decode(wire)
    assert back == msg
    assert type(back) is cls
    # the wire form is plain JSON any tool can read
    assert json.loads(wire)["type"] == cls.__name__


def test_non_finite_and_wrong_shapes_are_refused_with_the_field_name() -> None:
    with pytest.raises(m.MessageError, match=r"GyroSample\.omega_B_radps: non-finite"):
        m.GyroSample(t_ns=0, omega_B_radps=(0.0, math.inf, 0.0), temperature_C=20.0, counter=0)
    with pytest.raises(m.MessageError, match=r"StarTrackerSample\.q_ECI2S: expected 4"):
        m.StarTrackerSample(t_ns=0, tracker_id=1, q_ECI2S=(1.0, 0.0, 0.0),  # type: ignore[arg-type]
                            valid=True, star_count=3)
    with pytest.raises(m.MessageError, match="negative sample time"):
        m.MagnetorquerCommand(t_ns=-1, dipole_B_Am2=(0.0, 0.0, 0.0))
    with pytest.raises(m.MessageError, match="expected a bool"):
        m.PpuCommand(t_ns=0, voltage_setpoint_V=1500.0, enable=1)  # type: ignore[arg-type]
    with pytest.raises(m.MessageError, match=r"WheelCommand\.mode"):
        m.WheelCommand(t_ns=0, wheel_id=1, mode=9, torque_Nm=0.0,  # type: ignore[arg-type]
                       speed_rpm=0.0)


@pytest.mark.parametrize("raw", [
    b"", b"not json", b"[]", b'{"type": "Nope", "t_ns": 0}',
    b'{"type": "MagnetorquerCommand", "t_ns": 0}',
    b'{"type": "MagnetorquerCommand", "t_ns": 0, "dipole_B_Am2": [0, 0, 0], "x": 1}',
    b'{"type": "MagnetorquerCommand", "t_ns": 0, "dipole_B_Am2": [0, NaN, 0]}',
    b"\xff\xfe",
])
def test_decode_rejects_garbage_with_message_error_only(raw: bytes) -> None:
    with pytest.raises(m.MessageError):
        m.decode(raw)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_decode_never_raises_anything_else(raw: bytes) -> None:
    with contextlib.suppress(m.MessageError):
        m.decode(raw)


def _loosen(v: Any) -> Any:
    """The same value in a form the full check normalises: tuples as lists, floats that
    are whole numbers as ints."""
    if isinstance(v, tuple):
        return [_loosen(x) for x in v]
    if type(v) is float and v.is_integer() and abs(v) < 2**53:
        return int(v)
    return v


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_fast_field_checks_agree_with_the_full_check(cls: type[m.Message],
                                                     data: st.DataObject) -> None:
    """The per-class fast checks only skip work: a message holds what the full check of
    each given value returns, whether the value came exact or loose, and encode writes
    the bytes of json.dumps(to_dict())."""
    msg = data.draw(message_strategy(cls))
    hints = get_type_hints(cls, globalns=vars(m))
    kwargs = {f.name: getattr(msg, f.name) for f in dataclasses.fields(cls)}
    loose = cls(**{k: _loosen(v) for k, v in kwargs.items()})
    for f in dataclasses.fields(cls):
        full = m._check_value(cls.__name__, f.name, hints[f.name], kwargs[f.name])
        assert getattr(msg, f.name) == full and getattr(loose, f.name) == full, f.name
        assert type(getattr(loose, f.name)) is type(full), f.name
    assert loose == msg
    assert m.encode(msg) == json.dumps(msg.to_dict(), separators=(",", ":"),
                                       allow_nan=False).encode()
