"""Store-and-forward buffer for telemetry frames during loss of signal.

Frames are kept as packed MAVLink bytes (their sequence numbers were assigned
when they were made, so the ground's gap accounting sees no gap once the
backlog is down). The store is bounded; frames dropped on overflow are counted
and reported in VLEO_LINK (never silent).
"""

from __future__ import annotations

from collections import deque


class FrameStore:
    """Bounded FIFO of packed frames."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"FrameStore capacity must be >= 1, got {capacity}")
        self._q: deque[bytes] = deque()
        self.capacity = capacity
        self.dropped_overflow = 0
        self.stored_total = 0

    def __len__(self) -> int:
        return len(self._q)

    def put(self, frame: bytes) -> None:
        """Append a frame; the oldest one is dropped (and counted) when full."""
        if len(self._q) >= self.capacity:
            self._q.popleft()
            self.dropped_overflow += 1
        self._q.append(frame)
        self.stored_total += 1

    def take(self, n: int) -> list[bytes]:
        """Remove and return up to ``n`` oldest frames."""
        out: list[bytes] = []
        while self._q and len(out) < n:
            out.append(self._q.popleft())
        return out
