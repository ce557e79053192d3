"""Clocks for streaming loops: wall time for the real arm, a virtual clock for dry runs and tests."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds (monotonic)."""

    def sleep_until(self, t: float) -> None:
        """Return at (or just after) time ``t``."""


class RealClock:
    """``time.monotonic`` paced with ``time.sleep`` (the last 0.5 ms are spun for a steady 500 Hz)."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        while True:
            left = t - time.monotonic()
            if left <= 0:
                return
            if left > 0.0005:
                time.sleep(left - 0.0004)


class VirtualClock:
    """A clock that jumps: ``sleep_until`` advances it instantly (deterministic, no waiting)."""

    def __init__(self, t0: float = 0.0):
        self.t = float(t0)

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, float(t))
