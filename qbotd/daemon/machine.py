"""The mode machine: a transitions ``AsyncMachine`` (``AsyncTimeout`` states, ``queued=True``).

The machine only decides *which* mode is active and *why*; what a mode does is a pure behavior
(``qbotd.behaviors.modes``) built by the mode's :class:`ModeSpec` on entry.  Modes are data: the
default table (:func:`default_modes`) plus any specs an extension passes to the daemon (the fleet's
``encircle``/``formation``), so a new mode plugs in without editing this file.

Every change is requested with a cause (``event: …``, ``timeout: …``, ``fault: …``, ``operator``)
and logged with it.  Callbacks are synchronous and short; long work never runs in ``on_enter``.

transitions 0.9.3 swallows a ``CancelledError`` raised into a task awaiting a trigger (upstream
#704): :func:`safe_trigger` re-raises it when the task is being cancelled, so a ``TaskGroup`` or
``asyncio.timeout`` around the machine still ends.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Any

from transitions.extensions.asyncio import AsyncMachine, AsyncTimeout
from transitions.extensions.states import add_state_features

from qbotd.behaviors.modes import (
    Behavior,
    DetectionBehavior,
    FollowBehavior,
    ManualBehavior,
    ModeRequest,
    StoppedBehavior,
)
from qbotd.config.robot import RobotConfig
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import DriverLimits
from qbotd.daemon.extension import DaemonSnapshot

STARTUP = "startup"
FAULT = "fault"
PREVIOUS = "@previous"
"""A ``ModeSpec.timeout_mode`` / request target meaning: the mode active before this one."""


@dataclass(frozen=True, slots=True)
class ModeEnv:
    """What a behavior factory may use to build the behavior of a mode being entered."""

    config: RobotConfig
    limits: DriverLimits
    previous: str
    cause: str


BehaviorFactory = Callable[[ModeEnv], Behavior]


@dataclass(frozen=True, slots=True)
class ModeSpec:
    """One mode of the machine, as data.

    ``aliases`` are extra names the operator may use (``qbotd mode detect``).  ``requires_camera``
    modes are not offered with ``camera.kind = "none"``.  ``timeout_s(config)`` (``None`` or ≤ 0 =
    no timeout) makes the state an ``AsyncTimeout`` that requests ``timeout_mode`` (or
    :data:`PREVIOUS`) with ``timeout_cause``.  ``entry_check(snapshot)`` (a
    :class:`~qbotd.daemon.extension.DaemonSnapshot`) returns a reason to refuse entry, or ``None`` (e.g. the fleet's encircle needs a shared estimate).
    """

    name: str
    factory: BehaviorFactory
    aliases: tuple[str, ...] = ()
    requires_camera: bool = True
    operator: bool = True
    """May be requested from the control socket / CLI."""
    timeout_s: Callable[[RobotConfig], float | None] | None = None
    timeout_mode: str = PREVIOUS
    timeout_cause: str = "timeout"
    remember_previous: bool = True
    """Whether this mode becomes the 'previous' mode that recalibration returns to."""
    entry_check: Callable[[DaemonSnapshot], str | None] | None = None


def default_modes() -> list[ModeSpec]:
    """The seed's modes (§4.3) plus the operator modes."""
    return [
        ModeSpec(
            "detection",
            lambda env: DetectionBehavior(env.config.control),
            aliases=("detect",),
            timeout_s=lambda c: c.modes.detection_timeout_s,
            timeout_mode="recalibration",
            timeout_cause="timeout: no target found",
        ),
        ModeSpec(
            "follow",
            lambda env: FollowBehavior(
                env.config.control, env.limits, target_lost_s=env.config.modes.target_lost_s
            ),
        ),
        ModeSpec(
            "recalibration",
            lambda env: StoppedBehavior(),
            aliases=("recalibrate",),
            timeout_s=lambda c: RECALIBRATION_TIMEOUT_S,
            timeout_mode=PREVIOUS,
            timeout_cause="timeout: recalibration did not finish",
            remember_previous=False,
        ),
        ModeSpec(
            "manual",
            lambda env: ManualBehavior(env.config.modes.manual_command_expiry_s),
            requires_camera=False,
        ),
        ModeSpec("stopped", lambda env: StoppedBehavior(), aliases=("stop",), requires_camera=False),
    ]


RECALIBRATION_TIMEOUT_S = 20.0
"""Longest time recalibration may hold the robot still before giving up, s."""


async def safe_trigger(trigger: Callable[[], Awaitable[bool]]) -> bool:
    """Await a transitions trigger; re-raise a cancellation the library swallowed (#704)."""
    result = await trigger()
    task = asyncio.current_task()
    if task is not None and task.cancelling():
        raise asyncio.CancelledError("cancelled while in a transitions trigger")
    return result


class _Model:
    """The machine's model; transitions adds ``state`` and the ``to_<mode>`` triggers."""

    state: str


class ModeMachine:
    """Which mode is active, since when and why.  Requests are queued; :meth:`run` applies them.

    ``on_change(mode, previous, cause)`` listeners run synchronously on every entered state.
    ``clock`` is the event loop's clock (injected so the machine works on simulated time).
    """

    def __init__(
        self,
        specs: Sequence[ModeSpec],
        env_factory: Callable[[str, str], ModeEnv],
        clock: Callable[[], float],
        *,
        camera: bool = True,
        config: RobotConfig,
    ) -> None:
        self._log = get_logger("modes")
        names = [spec.name for spec in specs]
        if len(set(names)) != len(names) or {STARTUP, FAULT} & set(names):
            raise ValueError(f"mode names must be unique and not startup/fault: {names}")
        self.specs = {spec.name: spec for spec in specs if camera or not spec.requires_camera}
        self.unavailable = {spec.name: "no camera (camera.kind = none)" for spec in specs if spec.name not in self.specs}
        self._aliases = {alias: spec.name for spec in specs for alias in (spec.name, *spec.aliases)}
        self._env_factory = env_factory
        self._clock = clock
        self._requests: asyncio.Queue[tuple[ModeRequest, str | None]] = asyncio.Queue(maxsize=64)
        self.dropped_requests = 0
        self.behavior: Behavior = StoppedBehavior()
        self.mode = STARTUP
        self.previous = STARTUP
        self.cause = "process start"
        self.since_s = clock()
        self.fault_reason = ""
        self.changes = 0
        self._resume = "detection"
        self.listeners: list[Callable[[str, str, str], None]] = []
        states: list[dict[str, Any]] = [{"name": STARTUP}, {"name": FAULT}]
        for spec in self.specs.values():
            state: dict[str, Any] = {"name": spec.name}
            timeout = spec.timeout_s(config) if spec.timeout_s is not None else None
            if timeout is not None and timeout > 0:
                state.update(timeout=timeout, on_timeout=self._timeout_callback(spec))
            states.append(state)
        self._model = _Model()
        self._machine = _TimeoutMachine(
            model=self._model,
            states=states,
            initial=STARTUP,
            queued=True,
            send_event=True,
            auto_transitions=True,
            after_state_change=self._entered,
        )

    # -- requests -------------------------------------------------------------------------------

    def resolve(self, name: str) -> str:
        """Map an operator name or alias to a mode name; ``KeyError`` with a reason if unknown."""
        mode = self._aliases.get(name)
        if mode in self.unavailable:
            raise KeyError(f"mode {name!r} unavailable: {self.unavailable[mode]}")
        if mode is not None:
            return mode
        known = ", ".join(sorted(a for a, m in self._aliases.items() if m in self.specs))
        shown = repr(name) if len(name) <= 32 else f"{name[:32]!r}… ({len(name)} characters)"
        raise KeyError(f"unknown mode {shown} (known: {known})")

    def request(self, mode: str, cause: str, source: str | None = None) -> bool:
        """Queue a mode change (never blocks; a full queue drops and counts the request).

        ``source`` is the mode that asked (a behavior, a state's timeout): the request is stale,
        and dropped, if the machine has left that mode by the time it is applied — a follow
        behavior's "target lost" must not undo a safety stop queued just before it.
        """
        try:
            self._requests.put_nowait((ModeRequest(mode, cause), source))
        except asyncio.QueueFull:
            self.dropped_requests += 1
            return False
        return True

    def _timeout_callback(self, spec: ModeSpec) -> Callable[[Any], None]:
        def on_timeout(event: Any) -> None:
            self.request(spec.timeout_mode, spec.timeout_cause, source=spec.name)

        return on_timeout

    async def run(self) -> None:
        """Apply queued requests forever (the machine's task)."""
        while True:
            req, source = await self._requests.get()
            if source is not None and source != self.mode:
                self._log.debug("stale mode request dropped", requested=req.mode, source=source, mode=self.mode)
                continue
            await self.apply(req.mode, req.cause)

    async def apply(self, mode: str, cause: str) -> bool:
        """Switch to ``mode`` now (``PREVIOUS`` = the mode to resume).  False if refused."""
        if mode == PREVIOUS:
            mode = self._resume
        if mode not in self.specs and mode != FAULT:
            self._log.warning("mode request refused", requested=mode, cause=cause, reason="unknown mode")
            return False
        if mode == self.mode and mode != FAULT:
            return True
        if mode == FAULT:
            self.fault_reason = cause
        return await safe_trigger(lambda: self._model.trigger(f"to_{mode}", cause=cause))  # type: ignore[attr-defined]

    # -- callbacks (synchronous, short) ---------------------------------------------------------

    def _entered(self, event: Any) -> None:
        mode = self._model.state
        previous = event.transition.source if event.transition is not None else self.mode
        cause = str(event.kwargs.get("cause", "?"))
        spec = self.specs.get(previous)
        if spec is not None and spec.remember_previous:
            self._resume = previous
        self.previous, self.mode, self.cause = previous, mode, cause
        self.since_s = self._clock()
        self.changes += 1
        if mode in self.specs:
            self.behavior = self.specs[mode].factory(self._env_factory(previous, cause))
            self.fault_reason = ""
        else:
            self.behavior = StoppedBehavior()
        self._log.info("mode change", mode=mode, previous=previous, cause=cause)
        for listener in self.listeners:
            listener(mode, previous, cause)

    def retune(self, env: ModeEnv) -> None:
        """New parameters for the active mode: a behavior with ``retune(env)`` keeps its state and
        takes the new settings; any other is rebuilt from its spec (it holds no state worth keeping)."""
        retune = getattr(self.behavior, "retune", None)
        if callable(retune):
            retune(env.config.control)
        elif self.mode in self.specs:
            self.behavior = self.specs[self.mode].factory(env)

    @property
    def resume_mode(self) -> str:
        """The mode a return to :data:`PREVIOUS` goes to."""
        return self._resume


@add_state_features(AsyncTimeout)
class _TimeoutMachine(AsyncMachine):
    """``AsyncMachine`` whose states accept ``timeout``/``on_timeout`` (timer = loop-clock task)."""

