"""GomSpace NanoTorque GST-600 three-axis magnetorquer: rparam tables on CSP port 7.

- command table 1 (SET): dipole set-point per body axis, int16 in 1e-5 A m²,
  limited to the 0.3 A m² saturation of docs/model.md Table 1;
- status table 2 (GET / REPLY): dipole being produced per axis and status bits.
"""

from __future__ import annotations

from drivers.codecs.common import build
from drivers.codecs.rparam import GS_CSP_PORT_RPARAM, RPARAM_REPLY, RPARAM_SET, Param, Table
from vleo_hil.devices import GST600_DIPOLE_MAX_Am2
from vleo_hil.messages import MagnetorquerCommand, MagnetorquerStatus

PORT = GS_CSP_PORT_RPARAM
MAX_DIPOLE_AM2 = GST600_DIPOLE_MAX_Am2  # the datasheet's (vleo_hil/devices.py)
_AX = ("x", "y", "z")


def _dipoles(base: int) -> list[Param]:
    return [
        Param(base + 2 * i, f"dipole_{a}_Am2", "h", scale=1e-5, lo=-MAX_DIPOLE_AM2,
              hi=MAX_DIPOLE_AM2)
        for i, a in enumerate(_AX)
    ]


COMMAND = Table(1, "gst600.command", [Param(0x00, "t_ns", "Q"), Param(0x08, "seq", "H"),
                                       *_dipoles(0x0A)])
STATUS = Table(2, "gst600.status", [Param(0x00, "t_ns", "Q"), Param(0x08, "seq", "H"),
                                     *_dipoles(0x0A), Param(0x10, "status", "B")])


def _dip_values(d: tuple[float, float, float]) -> dict[str, float]:
    return {f"dipole_{a}_Am2": x for a, x in zip(_AX, d, strict=True)}


def _dip_tuple(v: dict[str, float | int]) -> tuple[float, float, float]:
    return (float(v["dipole_x_Am2"]), float(v["dipole_y_Am2"]), float(v["dipole_z_Am2"]))


def encode_command(msg: MagnetorquerCommand, seq: int) -> bytes:
    """SET query of the command table."""
    return COMMAND.encode_values(RPARAM_SET, {"t_ns": msg.t_ns, "seq": seq,
                                              **_dip_values(msg.dipole_B_Am2)})


def decode_command(data: bytes) -> tuple[MagnetorquerCommand, int]:
    """Inverse of :func:`encode_command`; returns ``(command, seq)``."""
    v = COMMAND.decode_values(data, RPARAM_SET)
    return build(MagnetorquerCommand, t_ns=v["t_ns"], dipole_B_Am2=_dip_tuple(v)), int(v["seq"])


def encode_request() -> bytes:
    """GET query for the whole status table."""
    return STATUS.encode_get()


def decode_request(data: bytes) -> tuple[str, ...]:
    """Names of the status rows a GET query asks for."""
    return STATUS.decode_get(data)


def encode_status(msg: MagnetorquerStatus, seq: int) -> bytes:
    """REPLY query of the status table."""
    return STATUS.encode_values(RPARAM_REPLY, {"t_ns": msg.t_ns, "seq": seq,
                                               **_dip_values(msg.dipole_B_Am2),
                                               "status": msg.status})


def decode_status(data: bytes) -> tuple[MagnetorquerStatus, int]:
    """Inverse of :func:`encode_status`; returns ``(status, seq)``."""
    v = STATUS.decode_values(data, RPARAM_REPLY)
    msg = build(MagnetorquerStatus, t_ns=v["t_ns"], dipole_B_Am2=_dip_tuple(v),
                status=v["status"])
    return msg, int(v["seq"])
