"""The console's engineering page back end: fault injection into a running testbed.

The page sends the same requests as ``vleo-hil fault inject | clear | list``
(:class:`icd.fault_injection.FaultClient`) on the testbed's Zenoh to the simulator's
fault injector; faults start at the first tick after they
arrive and expire in simulated time. Every request and its answer are recorded as
``fault`` events in the archive, so the run's record says who injected what and when.

This is a testbed facility: a ground segment flying a real spacecraft runs without it
(no ``zenoh_endpoint``), and the page then says so.
"""

from __future__ import annotations

import threading
from typing import Any

from ground.station import GroundStation
from icd.fault_injection import FaultClient, FaultError, describe_kinds


class FaultDeskError(RuntimeError):
    """The request could not be sent (no testbed configured)."""


class FaultDesk:
    """Fault requests from the console to the simulator over Zenoh.

    :param endpoint: the testbed's Zenoh endpoint (``vleo-hil up`` passes its router);
        None: fault injection is off.
    :param timeout_s: wall seconds to wait for the simulator's answer.
    """

    def __init__(self, endpoint: str | None, station: GroundStation | None = None,
                 timeout_s: float = 5.0) -> None:
        self.endpoint = endpoint
        self.station = station
        self.timeout_s = timeout_s
        self._lock = threading.Lock()
        self._session: Any = None
        self._client: FaultClient | None = None

    @property
    def enabled(self) -> bool:
        return self.endpoint is not None

    def kinds(self) -> list[dict[str, str]]:
        """The vocabulary (kind, layer, target, parameters) for the page's form."""
        return [{"kind": k, "layer": layer, "target": t, "params": p}
                for k, layer, t, p in describe_kinds()]

    def _connect(self) -> FaultClient:
        if self._client is None:
            from vleo_hil.zenoh_session import ZenohSettings, open_session

            assert self.endpoint is not None
            self._session = open_session(ZenohSettings("client", (self.endpoint,)))
            self._client = FaultClient(self._session)
        return self._client

    def request(self, req: dict[str, Any]) -> dict[str, Any]:
        """Send ``req`` (``op`` inject / clear / list) and return the simulator's answer,
        or ``{"ok": False, "error": ...}`` for a refused, invalid or unanswered request."""
        if not self.enabled:
            raise FaultDeskError("fault injection is off: the ground was started without "
                                 "the testbed's Zenoh endpoint (vleo-hil up passes it)")
        with self._lock:
            try:
                ans = self._connect().request(req, self.timeout_s)
            except FaultError as exc:
                ans = {"ok": False, "error": str(exc)}
            if ans is None:
                ans = {"ok": False, "error": f"no answer from the simulator on {self.endpoint} "
                                             f"within {self.timeout_s:g} s"}
        self._record(req, ans)
        return ans

    def _record(self, req: dict[str, Any], ans: dict[str, Any]) -> None:
        if self.station is None or req.get("op") == "list":
            return
        what = (f"{req.get('kind')} on {req.get('target')}" if req.get("op") == "inject"
                else f"clear {req.get('fault_id') or 'all'}")
        if ans.get("ok"):
            text = f"fault {what}: applied at t = {ans.get('t_ns', 0) / 1e9:.1f} s"
            if req.get("op") == "inject":
                text += f" (id {ans['fault']['fault_id']})"
            self.station.event("fault", 4, text)
        else:
            self.station.event("fault", 3, f"fault {what}: refused: {ans.get('error')}")

    def close(self) -> None:
        with self._lock:
            if self._client is not None:
                self._client.close()
                self._session.close()
                self._client = self._session = None
