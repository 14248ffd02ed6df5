"""Registry of the CAN (CSP/rparam) devices: dispatch a packet payload to its codec.

Used where the kind of packet is not known in advance: a bus loop serving
several request types, and the decoding of a recorded CAN log. Dispatch is on
the CSP destination port (must be the rparam port 7), the rparam action and the
table id; the decoders then check everything else.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from drivers.codecs import fss, gst600, gsw600, m315, mpu3300, ppu
from drivers.codecs.rparam import (
    GS_CSP_PORT_RPARAM,
    HEADER,
    RPARAM_GET,
    RPARAM_REPLY,
    RPARAM_SET,
    Table,
    expect_port,
)
from drivers.csp.header import CspPacket
from drivers.errors import DecodeError, RejectCounters
from vleo_hil.messages import Message


@dataclass(frozen=True, slots=True)
class Decoded:
    """A decoded rparam packet.

    ``kind`` is ``"command"`` (SET), ``"telemetry"`` (REPLY) or ``"request"``
    (GET: ``names`` lists the rows asked for; ``message`` and ``seq`` are None).
    """

    device: str
    kind: str
    table_id: int
    message: Message | None = None
    seq: int | None = None
    names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class DeviceCodec:
    """The rparam tables of one device kind and their decoders."""

    name: str
    #: (action, table id) -> decode(data, **kw) -> (message, seq)
    decoders: dict[tuple[int, int], Callable[..., tuple[Any, int]]]
    #: tables a GET may address
    tables: dict[int, Table]
    #: keyword the decoders take for the instance number (wheel_id, sensor_id), if any
    instance_kw: str | None = None
    port: int = GS_CSP_PORT_RPARAM
    kinds: dict[int, str] = field(
        default_factory=lambda: {RPARAM_SET: "command", RPARAM_REPLY: "telemetry"}
    )


DEVICES: dict[str, DeviceCodec] = {
    "gsw600": DeviceCodec(
        "gsw600",
        {(RPARAM_SET, 1): gsw600.decode_command, (RPARAM_REPLY, 2): gsw600.decode_sample},
        {1: gsw600.COMMAND, 2: gsw600.TELEMETRY}, instance_kw="wheel_id"),
    "gst600": DeviceCodec(
        "gst600",
        {(RPARAM_SET, 1): gst600.decode_command, (RPARAM_REPLY, 2): gst600.decode_status},
        {1: gst600.COMMAND, 2: gst600.STATUS}),
    "fss": DeviceCodec(
        "fss", {(RPARAM_REPLY, 2): fss.decode_sample}, {2: fss.TELEMETRY},
        instance_kw="sensor_id"),
    "m315": DeviceCodec("m315", {(RPARAM_REPLY, 2): m315.decode_sample}, {2: m315.TELEMETRY}),
    "ppu": DeviceCodec(
        "ppu",
        {(RPARAM_SET, 1): ppu.decode_command, (RPARAM_REPLY, 2): ppu.decode_telemetry},
        {1: ppu.COMMAND, 2: ppu.TELEMETRY}),
    "mpu3300": DeviceCodec(
        "mpu3300", {(RPARAM_REPLY, 2): mpu3300.decode_sample}, {2: mpu3300.TELEMETRY}),
}


def decode_packet(device: str, dport: int, payload: bytes, instance: int = 0) -> Decoded:
    """Decode one CSP payload sent to or from a ``device`` node.

    :param device: a key of :data:`DEVICES`.
    :param dport: the packet's CSP destination port (or source port for replies
        travelling back; both are the rparam port here).
    :param payload: the CSP payload (CRC already stripped).
    :param instance: wheel or sensor number, for the devices that have several.
    :raises DecodeError: on anything wrong, including an unknown port or table.
    """
    spec = DEVICES.get(device)
    if spec is None:
        raise ValueError(f"decode_packet: unknown device {device!r}; known: {sorted(DEVICES)}")
    expect_port(dport, spec.port)
    if len(payload) < HEADER.size:
        raise DecodeError("length", f"{device}: {len(payload)} bytes, rparam header needs 10")
    action, table_id = payload[0], payload[1]
    if action == RPARAM_GET:
        table = spec.tables.get(table_id)
        if table is None:
            raise DecodeError("command", f"{device}: GET of unknown table {table_id}")
        return Decoded(device, "request", table_id, names=table.decode_get(payload))
    fn = spec.decoders.get((action, table_id))
    if fn is None:
        raise DecodeError(
            "command", f"{device}: no table {table_id} for action {action:#04x}"
        )
    kw = {spec.instance_kw: instance} if spec.instance_kw else {}
    msg, seq = fn(payload, **kw)
    return Decoded(device, spec.kinds[action], table_id, message=msg, seq=seq)


def decode_log_packets(
    packets: Iterable[tuple[int, CspPacket]],
    nodes: dict[int, tuple[str, int]],
    counters: RejectCounters | None = None,
) -> Iterator[tuple[int, int, int, Decoded]]:
    """Turn CSP packets (e.g. from :func:`drivers.csp.canlog.read_log`) into device messages.

    :param nodes: CSP address -> (device name, instance) of every device node.
        A packet to a device node is a command/request, one from it a reply.
    :returns: ``(t_ns, src, dst, decoded)`` per decodable packet; packets
        between unknown nodes are skipped, bad ones counted under the device name.
    """
    rc = counters if counters is not None else RejectCounters()
    for t_ns, pkt in packets:
        node = nodes.get(pkt.dst) or nodes.get(pkt.src)
        if node is None:
            continue
        device, instance = node
        port = pkt.dport if pkt.dst in nodes else pkt.sport
        out = rc.guard(device, decode_packet, device, port, pkt.payload, instance)
        if out is not None:
            yield t_ns, pkt.src, pkt.dst, out
