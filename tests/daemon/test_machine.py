"""The mode machine: AsyncTimeout states on loop time, queued requests with causes, #704 workaround."""

from __future__ import annotations

import asyncio

import pytest
from transitions.extensions.asyncio import AsyncMachine

from qbotd.config.robot import RobotConfig
from qbotd.core.robot import DriverLimits
from qbotd.daemon.machine import FAULT, PREVIOUS, ModeEnv, ModeMachine, ModeSpec, default_modes, safe_trigger

CONFIG = RobotConfig()


def make_machine(*, camera: bool = True, extra: list[ModeSpec] | None = None) -> tuple[ModeMachine, list[tuple[str, str, str]]]:
    loop = asyncio.get_running_loop()
    machine = ModeMachine(
        [*default_modes(), *(extra or [])],
        lambda previous, cause: ModeEnv(CONFIG, DriverLimits(), previous, cause),
        loop.time,
        camera=camera,
        config=CONFIG,
    )
    changes: list[tuple[str, str, str]] = []
    machine.listeners.append(lambda mode, previous, cause: changes.append((mode, previous, cause)))
    return machine, changes


async def settle() -> None:
    for _ in range(20):
        await asyncio.sleep(0)


@pytest.mark.looptime
async def test_detection_times_out_into_recalibration_and_returns(looptime: float) -> None:
    machine, changes = make_machine()
    runner = asyncio.create_task(machine.run())
    await machine.apply("detection", "startup passed")
    t0 = float(looptime)
    while machine.mode != "recalibration":
        await asyncio.sleep(0.5)
    assert float(looptime) - t0 == pytest.approx(CONFIG.modes.detection_timeout_s, abs=0.6)
    assert changes[-1] == ("recalibration", "detection", "timeout: no target found")
    machine.request(PREVIOUS, "event: recalibrated")
    await settle()
    assert machine.mode == "detection"
    assert machine.cause == "event: recalibrated"
    runner.cancel()
    with pytest.raises(asyncio.CancelledError):
        await runner


@pytest.mark.looptime
async def test_recalibration_returns_to_the_mode_before_it() -> None:
    machine, changes = make_machine()
    runner = asyncio.create_task(machine.run())
    await machine.apply("manual", "operator")
    await machine.apply("recalibration", "operator")
    await machine.apply(PREVIOUS, "event: recalibrated")
    assert machine.mode == "manual"
    assert [c[0] for c in changes] == ["manual", "recalibration", "manual"]
    runner.cancel()


@pytest.mark.looptime
async def test_leaving_detection_cancels_its_timeout() -> None:
    machine, changes = make_machine()
    runner = asyncio.create_task(machine.run())
    await machine.apply("detection", "start")
    await asyncio.sleep(30)
    await machine.apply("follow", "event: target seen")
    await asyncio.sleep(100)
    assert machine.mode == "follow"
    assert [c[0] for c in changes] == ["detection", "follow"]
    runner.cancel()


async def test_stale_behavior_request_is_dropped() -> None:
    machine, changes = make_machine()
    runner = asyncio.create_task(machine.run())
    await machine.apply("follow", "event")
    # A safety stop queued first, then follow's own "target lost" from the same tick: the stop wins.
    machine.request("stopped", "safety: bumper_center")
    machine.request("detection", "event: target lost", source="follow")
    await settle()
    assert machine.mode == "stopped"
    assert changes[-1] == ("stopped", "follow", "safety: bumper_center")
    runner.cancel()


async def test_fault_records_its_reason_and_aliases_resolve() -> None:
    machine, _ = make_machine()
    await machine.apply(FAULT, "fault: camera no frame for 0.5 s")
    assert machine.mode == FAULT and machine.fault_reason == "fault: camera no frame for 0.5 s"
    assert machine.resolve("detect") == "detection"
    assert machine.resolve("stop") == "stopped"
    assert machine.resolve("recalibrate") == "recalibration"
    with pytest.raises(KeyError, match="unknown mode 'dance'"):
        machine.resolve("dance")


async def test_without_camera_only_operator_modes_exist() -> None:
    machine, _ = make_machine(camera=False)
    assert sorted(machine.specs) == ["manual", "stopped"]
    with pytest.raises(KeyError, match="unavailable: no camera"):
        machine.resolve("follow")


async def test_extension_modes_plug_in_as_data() -> None:
    from qbotd.behaviors.modes import StoppedBehavior

    encircle = ModeSpec("encircle", lambda env: StoppedBehavior(), aliases=("ring",))
    machine, changes = make_machine(extra=[encircle])
    assert machine.resolve("ring") == "encircle"
    await machine.apply("encircle", "operator")
    assert changes[-1] == ("encircle", "startup", "operator")
    with pytest.raises(ValueError, match="unique"):
        make_machine(extra=[ModeSpec("follow", lambda env: StoppedBehavior())])


# -- transitions #704: a cancelled trigger is swallowed ----------------------------------------


def blocking_machine() -> tuple[object, asyncio.Event]:
    entered = asyncio.Event()

    class Model:
        async def block(self, *args: object) -> None:
            entered.set()
            await asyncio.Event().wait()  # a callback that never finishes

    model = Model()
    AsyncMachine(model=model, states=["a", "b"], initial="a", queued=True, after_state_change="block")
    return model, entered


async def test_transitions_0_9_3_still_swallows_cancellation() -> None:
    """Canary for upstream #704: when this fails, the library is fixed and the workaround can go."""
    model, entered = blocking_machine()
    done_normally = asyncio.Event()

    async def worker() -> None:
        await model.to_b()  # type: ignore[attr-defined]
        done_normally.set()
        await asyncio.sleep(3600)

    task = asyncio.create_task(worker())
    await entered.wait()
    task.cancel()
    await settle()
    assert done_normally.is_set(), "the trigger returned normally although its task was cancelled"
    assert not task.done()
    task.cancel()


async def test_safe_trigger_lets_a_cancelled_task_end() -> None:
    model, entered = blocking_machine()

    async def worker() -> None:
        await safe_trigger(model.to_b)  # type: ignore[attr-defined]
        await asyncio.sleep(3600)  # never reached: the cancellation is re-raised

    task = asyncio.create_task(worker())
    await entered.wait()
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await asyncio.wait_for(task, 2.0)
    assert task.cancelled()


async def test_safe_trigger_inside_a_taskgroup_lets_shutdown_finish() -> None:
    model, entered = blocking_machine()

    async def worker() -> None:
        await safe_trigger(model.to_b)  # type: ignore[attr-defined]
        await asyncio.sleep(3600)

    async def failing() -> None:
        await entered.wait()
        raise RuntimeError("boom")

    with pytest.raises(ExceptionGroup) as info:
        async with asyncio.timeout(5):
            async with asyncio.TaskGroup() as group:
                group.create_task(worker())
                group.create_task(failing())
    assert info.group_contains(RuntimeError)
