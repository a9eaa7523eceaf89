"""Holding the loop to the wall clock, the way a robot is driven."""

from __future__ import annotations

import time


class Pacer:
    """Paces each control cycle to the wall clock (the way a robot is driven) and counts overruns.

    Deadlines are absolute (start + k * period), so a late cycle does not shift the later ones.
    """

    def __init__(self, period_s: float, clock=time.perf_counter, sleep=time.sleep) -> None:
        self.period_s = period_s
        self._clock = clock
        self._sleep = sleep
        self.cycles = 0
        self.overruns = 0
        self.max_late_s = 0.0
        self._start: float | None = None

    def tick(self) -> None:
        """Call once per finished cycle: sleeps until the cycle's deadline, or records an overrun."""
        now = self._clock()
        if self._start is None:
            self._start = now - self.period_s  # the first cycle started one period ago
        self.cycles += 1
        deadline = self._start + self.cycles * self.period_s
        if now > deadline:
            self.overruns += 1
            self.max_late_s = max(self.max_late_s, now - deadline)
        else:
            self._sleep(deadline - now)

    def stats(self) -> dict:
        """Cycles run, cycles that overran their budget, worst lateness (ms)."""
        return {"cycles": self.cycles, "overruns": self.overruns,
                "max_late_ms": round(1000.0 * self.max_late_s, 3),
                "period_ms": 1000.0 * self.period_s}
