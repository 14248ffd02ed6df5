"""Replay recorded CAN frames through the flight software, in one process, no simulator.

    python replay_fsw_frames.py FRAMES.asc ZENOH_PORT

``FRAMES.asc`` is the FSW side of a real run's CAN log (``vleo-hil up --can-log``: the
frames the FSW received, time-stamped in simulation seconds; tests/data/
fsw_can0_rx_1s.asc holds the first second of the default harness). The packaged harness
is used with its CAN bus moved onto a python-can ``virtual`` bus (the frames are sent to
it from here) and its UARTs onto Zenoh (nothing is sent there). Each recorded tick's
frames go onto the bus, the FSW's own lockstep barrier (``DeviceIO.wait_rx``) waits
until its links have them, and the FSW's executive runs that tick's cycle: drivers,
CSP reassembly, codecs, ``gnc_step``, actuator commands. It prints one JSON line.

It is run by tests/integration/test_base_install.py with the interpreter of a fresh venv
holding the base install only (no simulator or ground dependencies).
"""

from __future__ import annotations

import dataclasses
import json
import sys

import can

import fsw
from fsw.app import FlightSoftware, FswOptions
from vleo_hil.harness import load_harness
from vleo_hil.zenoh_session import ZenohSettings

NS_PER_S = 1_000_000_000
CHANNEL = "vleo-replay-can0"


def main(frames_path: str, zenoh_port: int) -> int:
    harness = load_harness()
    buses = {n: (dataclasses.replace(b, interface="virtual", channel=CHANNEL) if b.type == "can"
                 else dataclasses.replace(b, interface="zenoh") if b.type == "uart" else b)
             for n, b in harness.buses.items()}
    harness = harness.with_overrides(buses=buses)
    can_buses = [n for n, b in buses.items() if b.type == "can"]
    assert can_buses == ["can0"], can_buses  # the recording is of can0
    settings = ZenohSettings().with_endpoint(f"tcp/127.0.0.1:{zenoh_port}", listen=True)
    app = FlightSoftware(harness, settings, FswOptions(lockstep=False, ground=False))
    ticks: dict[int, list[can.Message]] = {}
    tick_ns = round(NS_PER_S / harness.fsw_rate_Hz)
    with can.ASCReader(frames_path) as reader:
        for msg in reader:
            if msg.is_rx:
                k = round(msg.timestamp * NS_PER_S / tick_ns)
                ticks.setdefault(k, []).append(msg)
    sent = 0
    src = can.Bus(interface="virtual", channel=CHANNEL, receive_own_messages=False)
    try:
        for k in range(max(ticks) + 1):
            t_ns = k * tick_ns
            for msg in ticks.get(k, []):
                src.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                     is_extended_id=msg.is_extended_id))
                sent += 1
            app.io.wait_rx({"can0": sent}, t_ns, 10.0)  # the FSW's lockstep barrier
            app.executive.cycle(t_ns)
            app.cycles += 1
        summary = app.summary(max(ticks) * tick_ns)
    finally:
        src.shutdown()
        app.close()
    print(json.dumps({"fsw_file": fsw.__file__, "frames_replayed": sent,
                      "cycles": summary.cycles, "mode": summary.mode,
                      "accepted": summary.accepted, "rejected": summary.rejected,
                      "frames_rx": summary.frames_rx, "commands_sent": summary.commands_sent,
                      "command_digest": summary.command_digest,
                      "machine": summary.machine, "python": summary.python,
                      "modules": sorted({m.split(".")[0] for m in sys.modules}
                                        - set(sys.stdlib_module_names))}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], int(sys.argv[2])))
