"""The fixed-rate control loop: a drift-free schedule on the event loop's clock.

Tick *k* is due at ``t0 + k·T`` (T = 1/rate) — the schedule never accumulates the lateness of
earlier ticks.  Besides the periodic ticks, :meth:`ControlLoop.wake` runs an extra tick at once (a new
perception arrived), so a frame reaches the wheels within milliseconds instead of waiting up to a
period; the periodic grid is unaffected by these extra ticks.

Deadline misses: a periodic tick must have sent its command before the next one is due
(``t0 + (k+1)·T``); a tick that finishes later counts as one miss, and every slot skipped entirely
(the loop was blocked for more than a period) counts as one more — the loop then resumes on the
next future slot of the same grid instead of bursting to catch up.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Awaitable, Callable
from typing import Any

TickFn = Callable[[float, bool], Awaitable[None]]
"""``tick(now_s, periodic)``: compute and send one command."""


def percentile(values: deque[float] | list[float], q: float) -> float:
    """The ``q``-th percentile (0–100, nearest rank) of ``values``; NaN when empty."""
    if not values:
        return math.nan
    ordered = sorted(values)
    rank = max(0, min(len(ordered) - 1, math.ceil(q / 100.0 * len(ordered)) - 1))
    return ordered[rank]


class LoopStats:
    """Counters and recent-sample windows of the control loop (all times in seconds)."""

    def __init__(self, rate_hz: float, window: int = 3000) -> None:
        self.rate_hz = rate_hz
        self.ticks = 0
        self.periodic_ticks = 0
        self.wake_ticks = 0
        self.deadline_misses = 0
        self.skipped_slots = 0
        self.periods_s: deque[float] = deque(maxlen=window)
        self.latencies_s: deque[float] = deque(maxlen=window)
        """Frame received → wheel command that used it sent."""
        self.compute_s: deque[float] = deque(maxlen=window)
        self._last_periodic_s: float | None = None

    def periodic(self, start_s: float) -> None:
        if self._last_periodic_s is not None:
            self.periods_s.append(start_s - self._last_periodic_s)
        self._last_periodic_s = start_s

    def measured_rate_hz(self) -> float:
        if not self.periods_s:
            return 0.0
        mean = sum(self.periods_s) / len(self.periods_s)
        return 1.0 / mean if mean > 0 else 0.0

    def summary(self) -> dict[str, Any]:
        period = 1.0 / self.rate_hz
        jitter = [abs(p - period) for p in self.periods_s]
        ms = 1000.0
        return {
            "rate_hz": self.rate_hz,
            "measured_rate_hz": self.measured_rate_hz(),
            "ticks": self.ticks,
            "periodic_ticks": self.periodic_ticks,
            "perception_ticks": self.wake_ticks,
            "deadline_misses": self.deadline_misses,
            "skipped_slots": self.skipped_slots,
            "jitter_ms_p99": percentile(jitter, 99) * ms,
            "jitter_ms_max": max(jitter, default=math.nan) * ms,
            "latency_ms_p50": percentile(self.latencies_s, 50) * ms,
            "latency_ms_p99": percentile(self.latencies_s, 99) * ms,
            "latency_samples": len(self.latencies_s),
            "compute_ms_p99": percentile(self.compute_s, 99) * ms,
        }


class ControlLoop:
    """Runs ``tick`` at ``rate_hz`` on the running loop's clock, plus on :meth:`wake`."""

    def __init__(self, rate_hz: float, tick: TickFn) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"control rate must be > 0 Hz, got {rate_hz}")
        self.period_s = 1.0 / rate_hz
        self.stats = LoopStats(rate_hz)
        self._tick = tick
        self._waiter: asyncio.Future[bool] | None = None
        self._woken = False
        self._stall_s = 0.0

    def wake(self) -> None:
        """Run a tick as soon as possible (from the loop thread)."""
        self._woken = True
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(False)

    def stall(self, duration_s: float) -> None:
        """Fault injection: the next tick is held for ``duration_s`` (tests the base watchdog)."""
        self._stall_s = max(0.0, duration_s)

    @staticmethod
    def _fire(waiter: asyncio.Future[bool]) -> None:
        if not waiter.done():
            waiter.set_result(True)

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        stats = self.stats
        t0 = loop.time()
        k = 0
        while True:
            due = t0 + k * self.period_s
            fired = False
            if loop.time() < due and not self._woken:
                self._waiter = loop.create_future()
                handle = loop.call_at(due, self._fire, self._waiter)
                try:
                    fired = await self._waiter
                finally:
                    handle.cancel()
                    self._waiter = None
            if self._stall_s > 0.0:
                stall, self._stall_s = self._stall_s, 0.0
                await asyncio.sleep(stall)
            now = loop.time()
            # The timer may fire a clock tick before ``due`` (asyncio's clock resolution).
            periodic = fired or now >= due
            self._woken = False
            if periodic:
                skipped = max(0, int((now - due) // self.period_s))
                if skipped:
                    stats.skipped_slots += skipped
                    stats.deadline_misses += skipped
                    k += skipped
                stats.periodic(now)
                stats.periodic_ticks += 1
                k += 1
            else:
                stats.wake_ticks += 1
            await self._tick(now, periodic)
            done = loop.time()
            stats.ticks += 1
            stats.compute_s.append(done - now)
            if periodic and done > t0 + k * self.period_s:
                stats.deadline_misses += 1
