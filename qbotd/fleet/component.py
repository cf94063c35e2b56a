"""The fleet as a daemon component: mesh node + shared estimate + the ``encircle``/``formation`` modes.

:func:`fleet_extension` returns what ``Daemon(components=…, modes=…)`` needs.  The component:

- runs a :class:`~qbotd.mesh.node.MeshNode` publishing this robot's state at ``mesh.rate_hz``
  (odometry pose and velocity, mode, its latest own observation in the world frame, its fused
  estimate, the signed distance of the point its safety layer controls);
- feeds :class:`~qbotd.fleet.knowledge.FleetKnowledge` with every new perception of this robot
  (on the daemon's tick) and every peer state the node accepts;
- gives the daemon ``estimate_source`` (so ``follow`` can pursue the fleet's estimate too) and
  ``ctx.extras["fleet"]`` (:class:`~qbotd.behaviors.fleet_modes.FleetSnapshot`) for the fleet modes;
- answers directed ``set_mode``/``stop`` commands from fleet members by requesting the mode;
- after a fleet mode fell back to detection (shared estimate lost), requests it again as soon as a
  fresh estimate exists; ``auto_mode`` enters a fleet mode once startup has passed.

The fleet clock is the driver's clock when it has one (``FakeDriver.clock()``: world time, shared
by every robot of one world; the driver's stamps are on it).  Otherwise — the QBot2, whose stamps
are on the event loop's monotonic clock, which means nothing on another robot — it is the wall
clock, which chrony or PTP keeps common to the fleet (docs/fleet.md, "Fleet clock"), and this
robot's own sightings are restamped onto it.  State stamps, message ages and the shared estimate
use it.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from qbotd.behaviors.fleet_modes import (
    FLEET_EXTRA,
    FleetBehavior,
    FleetKind,
    FleetSnapshot,
    settings_from_config,
)
from qbotd.config.fleet import FleetConfig
from qbotd.core.kinematics import integrate_arc
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import Odometry
from qbotd.core.views import EstimateView
from qbotd.fleet.knowledge import FleetKnowledge, JointSettings, report_of_estimate
from qbotd.mesh.node import LocalState, MeshNode
from qbotd.mesh.schema import VERSION, Ack, Command

if TYPE_CHECKING:
    import zmq.asyncio

    from qbotd.daemon.extension import ComponentHost, DaemonSnapshot
    from qbotd.daemon.machine import ModeSpec

FLEET_MODES: tuple[FleetKind, ...] = ("encircle", "formation")


class FleetComponent:
    """A :class:`~qbotd.daemon.extension.Component`: ``start(host)`` / ``run()`` / ``stop()``, the
    daemon supervises it."""

    name = "mesh"

    def __init__(
        self,
        fleet: FleetConfig,
        keys_dir: Path,
        *,
        auto_mode: str = "",
        context: zmq.asyncio.Context | None = None,
    ) -> None:
        self.fleet = fleet
        self.keys_dir = keys_dir
        self.auto_mode = auto_mode
        self._context = context
        self.host: ComponentHost | None = None
        self.node: MeshNode | None = None
        self.knowledge: FleetKnowledge | None = None
        self.behaviors: dict[str, FleetBehavior] = {}
        self._last_perception: object = None
        self._odometry: deque[Odometry] = deque(maxlen=64)
        """Recent odometry (one per control tick), to look up the pose at a frame's stamp."""
        self._resume: str = ""
        self._clock: Callable[[], float] = time.time
        self._stamps_on_fleet_clock = False
        """Whether the driver stamps on the fleet clock (it has one) or on the loop's."""
        self._log = get_logger("fleet")

    # -- clock --------------------------------------------------------------------------------
    def now(self) -> float:
        return self._clock()

    def to_fleet(self, stamp_s: float) -> float:
        """A driver stamp on the fleet clock (loop-clock stamps move by the clocks' current offset)."""
        if self._stamps_on_fleet_clock:
            return stamp_s
        return stamp_s + (self.now() - asyncio.get_running_loop().time())

    # -- lifecycle ----------------------------------------------------------------------------
    async def start(self, host: ComponentHost) -> None:
        self.host = host
        clock = host.driver_clock
        if clock is not None:
            self._clock = clock
            self._stamps_on_fleet_clock = True
        rid = host.robot_id
        est = self.fleet.estimation
        self.knowledge = FleetKnowledge(
            rid, self.fleet.mesh.peer_timeout_s, joint=JointSettings(est.joint_odometry, est.joint_max_robots),
            fleet_size=len(self.fleet.robots),
        )
        self.node = MeshNode(
            rid, self.fleet, keys_dir=self.keys_dir, clock=self.now, state=self._local_state,
            on_command=self._on_command, context=self._context,
        )
        self.node.listeners.append(lambda state, _heard: self._on_peer(state))
        await self.node.start()
        host.set_estimate_source(self._estimate_for_daemon)
        host.add_context_source(FLEET_EXTRA, self.snapshot)
        host.add_status_section("peers", self._peers_status)
        host.add_command("fleet", lambda req: self.status())
        host.on_tick(self._on_tick)
        host.on_mode(self._on_mode)
        host.on_ready(self._on_ready)

    async def run(self) -> None:
        assert self.node is not None
        node_task = asyncio.ensure_future(self.node.run())
        try:
            while True:
                await asyncio.sleep(0.2)
                if node_task.done():
                    node_task.result()
                self._maybe_resume()
        finally:
            node_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await node_task

    async def stop(self) -> None:
        if self.node is not None:
            await self.node.stop()

    def _daemon(self) -> DaemonSnapshot | None:
        """The daemon's state now (``None`` before ``start``)."""
        return self.host.snapshot() if self.host is not None else None

    # -- inputs -------------------------------------------------------------------------------
    def _on_peer(self, state: Any) -> None:
        assert self.knowledge is not None
        self.knowledge.on_state(state, self.now())

    def _on_tick(self, _loop_s: float) -> None:
        """Fuse this robot's newest perception (once) with the pose at the frame's stamp.

        The perception reaches the control tick a frame period or more after the frame was
        taken; a robot turning at 2 rad/s has turned ~0.1 rad by then, which is 10 cm at 1 m.
        """
        daemon = self._daemon()
        if daemon is None:
            return
        if daemon.odometry is not None and (not self._odometry or daemon.odometry is not self._odometry[-1]):
            self._odometry.append(daemon.odometry)
            if self.knowledge is not None and daemon.odometry.frame_id == "world":
                self.knowledge.track(daemon.odometry.pose)
        if daemon.perception is None or daemon.perception is self._last_perception:
            return
        self._last_perception = daemon.perception
        target = daemon.perception.target
        odom = pose_at(self._odometry, target.stamp_s)
        if odom is not None and self.knowledge is not None:
            fleet_stamped = dataclasses.replace(target, stamp_s=self.to_fleet(target.stamp_s))
            self.knowledge.observe(odom.pose, fleet_stamped, odom.angular_radps)

    # -- outputs ------------------------------------------------------------------------------
    def _local_state(self) -> LocalState | None:
        daemon = self._daemon()
        if daemon is None or daemon.odometry is None or self.knowledge is None:
            return None
        odom = daemon.odometry
        report = self.knowledge.publish_report()
        est = self.knowledge.estimate(self.now())
        behavior = self.behaviors.get(daemon.mode)
        return LocalState(
            self.now(), odom.pose.x_m, odom.pose.y_m, odom.pose.theta_rad, odom.linear_mps,
            odom.angular_radps, mode=daemon.mode, frame="world" if odom.frame_id == "world" else "odom",
            point_ahead_m=behavior.point_ahead_m if behavior else 0.0,
            target=report, estimate=None if est is None else report_of_estimate(est),
        )

    def snapshot(self) -> FleetSnapshot | None:
        daemon = self._daemon()
        if daemon is None or self.knowledge is None:
            return None
        now = self.now()
        pose = self.knowledge.fleet_pose(daemon.odometry.pose) if daemon.odometry is not None else None
        return FleetSnapshot(now, pose, tuple(self.knowledge.peer_views(now)), self.knowledge.estimate_view(now))

    def _estimate_for_daemon(self) -> EstimateView | None:
        if self.knowledge is None:
            return None
        now = self.now()
        daemon = self._daemon()
        odometry = daemon.odometry if daemon is not None else None
        # The daemon's own modes steer on the raw odometry pose: the estimate goes into that frame.
        view = self.knowledge.estimate_view(now) if odometry is None else self.knowledge.estimate_in_odometry(now, odometry.pose)
        if view is None:
            return None
        loop_now = asyncio.get_running_loop().time()  # behaviors compare stamps with the loop clock
        return dataclasses.replace(
            view, stamp_s=loop_now, last_update_s=loop_now - (now - view.last_update_s),
            started_s=loop_now - (now - view.started_s),
        )

    # -- modes --------------------------------------------------------------------------------
    def _on_mode(self, mode: str, previous: str, cause: str) -> None:
        if previous in FLEET_MODES and mode == "detection" and "estimate" in cause:
            self._resume = previous
        elif mode in FLEET_MODES or mode in ("stopped", "manual"):
            self._resume = ""

    def _on_ready(self, _mode: str) -> None:
        if self.auto_mode:
            self._resume = self.auto_mode

    def _maybe_resume(self) -> None:
        host, daemon = self.host, self._daemon()
        if not self._resume or host is None or daemon is None or self.knowledge is None or daemon.mode in FLEET_MODES:
            return
        if daemon.mode == "fault":  # a fault is lifted by the operator or its own recovery, never by the fleet
            return
        if self.knowledge.estimate(self.now()) is None or host.check_mode(self._resume) is not None:
            return
        mode, self._resume = self._resume, ""
        host.request_mode(mode, "event: shared target estimate available")

    def _on_command(self, command: Command) -> Ack:
        host = self.host
        rid = host.robot_id if host else ""
        if host is None:
            return Ack(VERSION, rid, command.seq, False, "not started")
        try:
            mode = host.request_mode(command.mode if command.kind == "set_mode" else "stopped",
                                       f"mesh: {command.sender}")
        except Exception as exc:  # RequestError: the reason goes back to the sender
            return Ack(VERSION, rid, command.seq, False, str(exc)[:256])
        return Ack(VERSION, rid, command.seq, True, mode)

    # -- status -------------------------------------------------------------------------------
    def _peers_status(self) -> list[dict[str, object]]:
        if self.node is None:
            return []
        return self.node.peers.snapshot(self.node.now())

    def status(self) -> dict[str, Any]:
        est = self.knowledge.estimate(self.now()) if self.knowledge else None
        node, daemon = self.node, self._daemon()
        return {
            "robot_id": daemon.robot_id if daemon else "",
            "mode": daemon.mode if daemon else "",
            "peers": self._peers_status(),
            "estimate": None if est is None else {
                "x_m": est.x_m, "y_m": est.y_m, "vx_mps": est.vx_mps, "vy_mps": est.vy_mps,
                "std_m": est.std_m, "updates": est.updates,
            },
            "dropped": dict(node.inbox.dropped) if node else {},
            "endpoints": {"pub": node.pub_endpoint, "router": node.router_endpoint} if node else {},
            "discovery": None if node is None or node.discovery is None else {
                "peers": dict(node.pub_endpoints), "beacons_sent": node.discovery.sent,
                "beacons_dropped": dict(node.discovery.filter.dropped),
            },
            "published": node.stats.published if node else 0,
            "redials": node.stats.redials if node else 0,
            "security": self.fleet.mesh.security,
        }


def pose_at(history: deque[Odometry], stamp_s: float) -> Odometry | None:
    """The odometry sample nearest to ``stamp_s``, moved along its arc to exactly that time."""
    if not history:
        return None
    best = min(history, key=lambda o: abs(o.stamp_s - stamp_s))
    dt = stamp_s - best.stamp_s
    if not math.isfinite(dt) or abs(dt) > 0.2:
        return best
    pose = integrate_arc(best.pose, best.linear_mps, best.angular_radps, dt)
    return Odometry(stamp_s, pose, best.linear_mps, best.angular_radps, best.frame_id)


def fleet_mode_specs(component: FleetComponent) -> list[ModeSpec]:
    """``encircle`` and ``formation`` as daemon modes, their behaviors built from ``fleet.toml``."""
    from qbotd.daemon.machine import ModeEnv, ModeSpec

    def factory(kind: FleetKind) -> Callable[[ModeEnv], FleetBehavior]:
        def build(env: ModeEnv) -> FleetBehavior:
            settings = settings_from_config(
                component.fleet.encircle, component.fleet.formation, env.limits, env.config.control.max_linear_mps,
                env.config.control.search_rate_radps,
            )
            behavior = FleetBehavior(env.config.robot.id, kind, settings)
            component.behaviors[kind] = behavior
            return behavior

        return build

    def needs_estimate(_daemon: DaemonSnapshot) -> str | None:
        if component.knowledge is None or component.knowledge.estimate(component.now()) is None:
            return "no shared target estimate yet (nobody sees the target)"
        return None

    return [
        ModeSpec("encircle", factory("encircle"), aliases=("circle",), entry_check=needs_estimate),
        ModeSpec("formation", factory("formation")),
    ]


def fleet_extension(
    fleet: FleetConfig, keys_dir: Path, auto_mode: str = "", context: Any = None
) -> tuple[FleetComponent, list[ModeSpec]]:
    """The component and mode specs to pass to ``Daemon(components=[c], modes=specs)``."""
    component = FleetComponent(fleet, keys_dir, auto_mode=auto_mode, context=context)
    return component, fleet_mode_specs(component)


