"""The fixed-rate loop: drift-free grid on loop time, wake-up ticks, deadline misses; the slot."""

from __future__ import annotations

import asyncio

import pytest

from qbotd.daemon.control_loop import ControlLoop, percentile
from qbotd.daemon.slots import LatestSlot


@pytest.mark.looptime
async def test_periodic_ticks_stay_on_the_grid(looptime: float) -> None:
    starts: list[tuple[float, bool]] = []

    async def tick(now: float, periodic: bool) -> None:
        starts.append((now, periodic))
        await asyncio.sleep(0.003)  # some work every tick: must not accumulate as drift

    loop = ControlLoop(50.0, tick)
    task = asyncio.create_task(loop.run())
    await asyncio.sleep(10.0)
    task.cancel()
    periodic = [t for t, p in starts if p]
    t0 = periodic[0]
    assert len(periodic) == pytest.approx(500, abs=1)
    for k, t in enumerate(periodic):
        assert t - t0 == pytest.approx(k * 0.02, abs=1e-5)
    assert loop.stats.deadline_misses == 0
    assert loop.stats.measured_rate_hz() == pytest.approx(50.0, rel=1e-3)


@pytest.mark.looptime
async def test_wake_runs_an_extra_tick_at_once_without_moving_the_grid() -> None:
    starts: list[tuple[float, bool]] = []

    async def tick(now: float, periodic: bool) -> None:
        starts.append((now, periodic))

    loop = ControlLoop(50.0, tick)
    task = asyncio.create_task(loop.run())
    await asyncio.sleep(0.105)
    woke_at = asyncio.get_running_loop().time()
    loop.wake()
    await asyncio.sleep(0.1)
    task.cancel()
    wakes = [t for t, p in starts if not p]
    assert wakes == [pytest.approx(woke_at, abs=1e-6)]
    periodic = [t for t, p in starts if p]
    assert [round(t - periodic[0], 6) for t in periodic[:10]] == [round(0.02 * k, 6) for k in range(10)]


@pytest.mark.looptime
async def test_overrun_and_blocked_loop_count_deadline_misses() -> None:
    calls = 0

    async def tick(now: float, periodic: bool) -> None:
        nonlocal calls
        calls += 1
        if calls == 5:
            await asyncio.sleep(0.03)  # overruns its 20 ms slot
        if calls == 10:
            await asyncio.sleep(0.07)  # blocks 3+ slots

    loop = ControlLoop(50.0, tick)
    task = asyncio.create_task(loop.run())
    await asyncio.sleep(1.0)
    task.cancel()
    stats = loop.stats
    # Tick 5 overran its slot (1 miss; the next slot then runs 10 ms late, on the same grid).
    # Tick 10 overran (1) and the loop was busy through two whole slots (2 skipped = 2 misses).
    assert stats.skipped_slots == 2
    assert stats.deadline_misses == 4
    assert stats.periodic_ticks + stats.skipped_slots == pytest.approx(50, abs=1)


@pytest.mark.looptime
async def test_stall_holds_the_next_tick() -> None:
    starts: list[float] = []

    async def tick(now: float, periodic: bool) -> None:
        starts.append(now)

    loop = ControlLoop(50.0, tick)
    task = asyncio.create_task(loop.run())
    await asyncio.sleep(0.1)
    loop.stall(0.5)
    await asyncio.sleep(1.0)
    task.cancel()
    gaps = [b - a for a, b in zip(starts, starts[1:])]
    assert max(gaps) == pytest.approx(0.5, abs=0.03)


def test_rate_must_be_positive() -> None:
    with pytest.raises(ValueError, match="control rate"):
        ControlLoop(0.0, lambda now, periodic: asyncio.sleep(0))


def test_percentile_nearest_rank() -> None:
    assert percentile([5.0, 1.0, 3.0, 2.0, 4.0], 50) == 3.0
    assert percentile([float(i) for i in range(1, 101)], 99) == 99.0
    assert percentile([], 99) != percentile([], 99)  # NaN


async def test_latest_slot_keeps_the_newest_and_counts_drops() -> None:
    slot: LatestSlot[int] = LatestSlot()
    slot.put(1)
    slot.put(2)
    slot.put(3)
    assert await slot.get() == 3
    assert slot.dropped == 2 and slot.put_count == 3
    assert not slot.fresh
    waiter = asyncio.create_task(slot.get())
    await asyncio.sleep(0)
    assert not waiter.done()
    slot.put(4)
    assert await waiter == 4
    assert slot.dropped == 2
    with pytest.raises(LookupError):
        slot.take()
