"""Store-and-forward buffer for telemetry frames during loss of signal.

Frames are kept as packed MAVLink bytes (their sequence numbers were assigned
when they were made, so the ground's gap accounting sees no gap once the
backlog is down), each with the link's running frame number so that the
downlink log (:mod:`fsw.comms.downlink_log`) can say what became of it. The
store is bounded; frames dropped on overflow are counted, reported in VLEO_LINK
and returned to the caller (never silent).
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

T = TypeVar("T")


class FrameStore(Generic[T]):
    """Bounded FIFO of stored items (packed frames, or (number, frame) pairs)."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"FrameStore capacity must be >= 1, got {capacity}")
        self._q: deque[T] = deque()
        self.capacity = capacity
        self.dropped_overflow = 0
        self.stored_total = 0

    def __len__(self) -> int:
        return len(self._q)

    def put(self, frame: T) -> T | None:
        """Append a frame; when full the oldest one is dropped, counted and returned."""
        dropped: T | None = None
        if len(self._q) >= self.capacity:
            dropped = self._q.popleft()
            self.dropped_overflow += 1
        self._q.append(frame)
        self.stored_total += 1
        return dropped

    def take(self, n: int) -> list[T]:
        """Remove and return up to ``n`` oldest frames."""
        out: list[T] = []
        while self._q and len(out) < n:
            out.append(self._q.popleft())
        return out

    def drain(self) -> list[T]:
        """Remove and return everything still stored (oldest first)."""
        out = list(self._q)
        self._q.clear()
        return out
