"""The daemon's live-parameter service: the ``param`` socket command, the Foxglove Parameters panel.

Every daemon runs one :class:`LiveParameters` (a built-in component).  A change from any source
(control socket, the fleet mesh, a Foxglove client) goes through :meth:`LiveParameters.submit`:
validated against the newest accepted config by :func:`qbotd.daemon.params.validate`, queued, and
applied by this component's task — a new vision pipeline is built in the vision thread first when
a vision or camera-mount key changed, then the daemon's config is swapped and the active mode's
behavior retuned, all between two control ticks, so the next tick runs on the new values.  Each
change is logged (``parameter changed``) and recorded to telemetry ``/<id>/params``.
"""

from __future__ import annotations

import asyncio
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import msgspec

from qbotd.config.robot import RobotConfig, override_path
from qbotd.core.errors import ConfigError
from qbotd.core.logsetup import get_logger
from qbotd.core.toml import parse_override
from qbotd.daemon.control_socket import RequestError
from qbotd.daemon.params import Change, describe, persist, validate, values
from qbotd.telemetry import sink as tm

if TYPE_CHECKING:
    from qbotd.daemon.parts import DaemonInternals

PARAMS = "params"
"""Telemetry topic suffix: one record per applied change (key, old, new, source)."""

_THRESHOLD_KEYS = ("vision.color_space", "vision.hsv_lower", "vision.hsv_upper", "vision.rgb_lower", "vision.rgb_upper")
"""Keys that define the colour model: changing one replaces a loaded/learned calibration."""


class ParameterServer(Protocol):
    """A live view that can show and edit parameters (``FoxgloveLive``)."""

    def serve_parameters(self, host: ParameterHost) -> None: ...

    def publish_parameters(self, values: Mapping[str, Any]) -> None: ...


class ParameterHost(Protocol):
    """What a parameter server calls, from its own thread."""

    def parameter_values(self) -> dict[str, Any]: ...

    def set_from_thread(self, pairs: Sequence[tuple[str, Any]], source: str) -> dict[str, Any]:
        """Validate now, apply on the loop; returns every value (refused ones unchanged)."""
        ...


class LiveParameters:
    """The built-in component behind ``qbotd param`` (see the module docstring)."""

    name = "params"

    def __init__(self, config_path: Path | None = None) -> None:
        self.config_path = config_path
        self.applied = 0
        self.refused = 0
        self._daemon: DaemonInternals | None = None
        self._target: RobotConfig | None = None
        self._queue: asyncio.Queue[tuple[RobotConfig, list[Change], str]] = asyncio.Queue()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._snapshot: dict[str, Any] = {}
        self._servers: list[ParameterServer] = []
        self._log = get_logger("params")

    # -- component ------------------------------------------------------------------------------

    async def start(self, daemon: DaemonInternals) -> None:
        self._daemon = daemon
        self._target = daemon.config
        self._snapshot = values(daemon.config)
        self._loop = asyncio.get_running_loop()
        self._log = get_logger("params", robot_id=daemon.robot_id)
        daemon.socket_commands["param"] = self._cmd_param
        daemon.status_sections["params"] = lambda: {"applied": self.applied, "refused": self.refused}
        for sink in _sinks(daemon.sink):
            if callable(getattr(sink, "serve_parameters", None)):
                server: ParameterServer = sink
                server.serve_parameters(self)
                self._servers.append(server)

    async def run(self) -> None:
        while True:
            config, changes, source = await self._queue.get()
            await self._apply(config, changes, source)

    async def stop(self) -> None:
        return None

    # -- changes --------------------------------------------------------------------------------

    def submit(self, pairs: Sequence[tuple[str, Any]], source: str, *, persist_changes: bool = False) -> list[Change]:
        """Validate ``pairs`` against the newest accepted config and queue them; ``ConfigError``
        (the one-line reason) when any is refused — then nothing of this request is applied."""
        assert self._target is not None
        try:
            new, changes = validate(self._target, pairs)
        except ConfigError as exc:
            self.refused += 1
            self._log.warning("parameter refused", source=source, error=str(exc))
            raise
        if persist_changes:
            path = self.persist_path()
            after = values(new)
            persist(path, [Change(key, None, after[key]) for key, _ in pairs])
            self._log.info("parameters persisted", path=str(path), keys=[k for k, _ in pairs])
        self._target = new
        self._snapshot = values(new)
        if changes:
            self._queue.put_nowait((new, changes, source))
        return changes

    def persist_path(self) -> Path:
        from qbotd.core.defaults import packaged_dir

        if self.config_path is None or self.config_path.resolve().parent == packaged_dir().resolve():
            raise ConfigError("param: --persist: this daemon runs on the packaged defaults; start it with --config FILE (qbotd config init DIR writes one)")
        return override_path(self.config_path)

    async def _apply(self, config: RobotConfig, changes: list[Change], source: str) -> None:
        daemon = self._daemon
        assert daemon is not None
        keys = {c.key for c in changes}
        if daemon.vision is not None and daemon.vision.pipeline is not None and any(
            k.startswith("vision.") or k.startswith("camera.") for k in keys
        ):
            old = daemon.vision.pipeline
            rebuild_thresholds = bool(keys & set(_THRESHOLD_KEYS))
            daemon.vision.pipeline = await daemon.vision.call(_rebuilt, daemon, config, old, rebuild_thresholds)
        daemon.config = config
        if daemon.machine is not None:
            daemon.machine.retune(daemon.mode_env_now())
        now = asyncio.get_running_loop().time()
        for change in changes:
            self.applied += 1
            self._log.info("parameter changed", key=change.key, old=change.old, new=change.new, source=source)
            daemon.sink.record(
                tm.topic(daemon.robot_id, PARAMS), now, {"key": change.key, "old": change.old, "new": change.new, "source": source}
            )
        for server in self._servers:
            server.publish_parameters({c.key: c.new for c in changes})

    # -- control socket ---------------------------------------------------------------------------

    def _cmd_param(self, req: Mapping[str, Any]) -> Mapping[str, Any]:
        assert self._target is not None
        op = req.get("op", "list")
        keys = req.get("keys", [])
        if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
            raise RequestError("param: 'keys' must be a list of key paths")
        try:
            if op in ("list", "get"):
                return {"params": describe(self._target, keys)}
            if op == "set":
                raw = req.get("set")
                if not isinstance(raw, list) or not all(isinstance(t, str) for t in raw):
                    raise RequestError("param set: 'set' must be a list of 'KEY=VALUE' strings")
                pairs = [parse_override(t) for t in raw]
                source = str(req.get("source") or "socket")
                changes = self.submit(pairs, source, persist_changes=bool(req.get("persist", False)))
                return {
                    "changed": [{"key": c.key, "old": c.old, "new": c.new} for c in changes],
                    "applies": "next control tick",
                    "persisted": str(self.persist_path()) if req.get("persist") else "",
                }
        except ConfigError as exc:
            raise RequestError(str(exc).replace("--set ", "param set ")) from None
        raise RequestError(f"param: unknown op {op!r} (known: list, get, set)")

    # -- parameter servers (other threads) --------------------------------------------------------

    def parameter_values(self) -> dict[str, Any]:
        return dict(self._snapshot)

    def set_from_thread(self, pairs: Sequence[tuple[str, Any]], source: str) -> dict[str, Any]:
        target = self._target
        assert target is not None and self._loop is not None
        try:
            validate(target, pairs)
        except ConfigError as exc:
            self._log.warning("parameter refused", source=source, error=str(exc))
            self.refused += 1
            return self.parameter_values()
        self._loop.call_soon_threadsafe(self._submit_quietly, list(pairs), source)
        return {**self.parameter_values(), **dict(pairs)}

    def _submit_quietly(self, pairs: list[tuple[str, Any]], source: str) -> None:
        try:
            self.submit(pairs, source)
        except ConfigError:
            pass  # logged and counted by submit


def _rebuilt(daemon: DaemonInternals, config: RobotConfig, old: Any, new_thresholds: bool) -> Any:
    """A pipeline for ``config`` (vision thread): the colour model from the new thresholds when
    they changed, else the one in use (loaded, recalibrated or self-trained) carried over."""
    settings = config.vision
    if new_thresholds:
        settings = msgspec.structs.replace(settings, calibration_file="")
    pipeline = daemon.build_pipeline(msgspec.structs.replace(config, vision=settings))
    if not new_thresholds and hasattr(old, "calibration"):
        pipeline.apply_calibration(old.calibration)
    return pipeline


def _sinks(sink: Any) -> list[Any]:
    """``sink`` and, for a tee, the sinks it fans out to."""
    inner = getattr(sink, "sinks", None)
    return [sink, *inner] if isinstance(inner, tuple) else [sink]

