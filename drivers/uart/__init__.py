"""Serial links for the UART devices: pseudo-terminal pairs with baud-rate pacing."""

from drivers.uart.pty_link import Clock, PtyLink

__all__ = ["Clock", "PtyLink"]
