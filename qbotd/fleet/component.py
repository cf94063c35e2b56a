"""The fleet as a daemon component: mesh node + shared estimate + the ``encircle``/``formation`` modes.

:func:`fleet_extension` returns what ``Daemon(components=…, modes=…)`` needs.  The component:

- runs a :class:`~qbotd.mesh.node.MeshNode` publishing this robot's state at ``mesh.rate_hz``
  (odometry pose and velocity, mode, its latest own observation in the world frame, its fused
  estimate, the signed distance of the point its safety layer controls);
- feeds :class:`~qbotd.fleet.knowledge.FleetKnowledge` with every new perception of this robot
  (on the daemon's tick) and every peer state the node accepts;
- gives the daemon ``estimate_source`` (so ``follow`` can pursue the fleet's estimate too) and
  ``ctx.extras["fleet"]`` (:class:`~qbotd.behaviors.fleet_modes.FleetSnapshot`) for the fleet modes;
- answers directed commands: ``set_mode`` from operators; the fleet-wide ``stop`` (from an
  operator, or relayed by a peer robot with the operator's token) latches ``stopped`` — no other
  mode may be entered until an operator's ``resume`` (only safety faults outrank it) — and is
  relayed once to every peer, so one reachable robot is enough;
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

from qbotd.behaviors.distrust import DepthPoints, depth_points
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
from qbotd.mesh.impairment import NetworkModel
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
        impairment: NetworkModel | None = None,
    ) -> None:
        self.fleet = fleet
        self.impairment = impairment
        """Test-only network model for the node (``qbotd sim --net``, ``QBOTD_TEST_NET``)."""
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
        self.fleet_stop: dict[str, object] | None = None
        """The fleet stop in force: who stopped the robot, through which peer, its token, when."""
        self._stop_tokens: set[str] = set()
        self._before_stop = ""
        self._relays: set[asyncio.Task[None]] = set()
        self.relay_attempts = 3
        self.relay_timeout_s = 0.3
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
            on_command=self._on_command, context=self._context, impairment=self.impairment,
        )
        self.node.listeners.append(lambda state, _heard: self._on_peer(state))
        await self.node.start()
        host.set_estimate_source(self._estimate_for_daemon)
        host.add_context_source(FLEET_EXTRA, self.snapshot)
        host.add_status_section("peers", self._peers_status)
        host.add_status_section("hold_reason", self.hold_reason)
        host.add_status_section("fleet_stop", lambda: self.fleet_stop)
        host.add_mode_guard(self._stop_gate)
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
        for task in list(self._relays):
            task.cancel()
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
        k = self.knowledge
        pose = k.fleet_pose(daemon.odometry.pose) if daemon.odometry is not None else None
        return FleetSnapshot(now, pose, tuple(k.peer_views(now)), k.estimate_view(now), tuple(k.silent_views(now)),
                             self._depth(daemon), k.last_heard_s())

    def _depth(self, daemon: DaemonSnapshot) -> DepthPoints | None:
        """This robot's newest depth obstacle points in the fleet frame, at the frame's pose."""
        if daemon.perception is None or self.knowledge is None:
            return None
        report = daemon.perception.obstacles
        odom = pose_at(self._odometry, report.stamp_s)
        if odom is None or odom.frame_id != "world":
            return None
        points = depth_points(report, self.knowledge.fleet_pose(odom.pose))
        return dataclasses.replace(points, stamp_s=self.to_fleet(report.stamp_s))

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

    def _on_command(self, command: Command, origin: str) -> Ack:
        """``origin``: ``operator:NAME``, ``robot:ID`` (CURVE-proved) or ``plain:SENDER``; the
        node has already refused operator-only kinds from robot keys."""
        host = self.host
        rid = host.robot_id if host else ""
        if host is None:
            return Ack(VERSION, rid, command.seq, False, "not started")
        if command.kind in ("stop", "relay_stop"):
            return self._fleet_stopped(host, command, origin)
        if command.kind == "resume":
            return self._fleet_resumed(host, command)
        try:
            mode = host.request_mode(command.mode, f"mesh: {origin}")
        except Exception as exc:  # RequestError: the reason goes back to the sender
            return Ack(VERSION, rid, command.seq, False, str(exc)[:256])
        return Ack(VERSION, rid, command.seq, True, mode)

    # -- fleet-wide stop --------------------------------------------------------------------------
    def _stop_gate(self, mode: str) -> str | None:
        if self.fleet_stop is None or mode == "stopped":
            return None
        return f"fleet stop by {self.fleet_stop['by']} in force (qbotd fleet resume)"

    def _fleet_stopped(self, host: ComponentHost, command: Command, origin: str) -> Ack:
        """Latch ``stopped``; relay a stop heard for the first time to every other peer."""
        token = command.mode or f"{command.sender}:{command.seq}"
        operator = token.split(":", 1)[0] if command.kind == "relay_stop" else command.sender
        first = token not in self._stop_tokens
        if not first and self.fleet_stop is None:
            return Ack(VERSION, host.robot_id, command.seq, True, "already resumed after this stop")
        self._stop_tokens.add(token)
        if self.fleet_stop is None:
            self._before_stop = host.snapshot().mode
            via = origin.split(":", 1)[1] if origin.startswith("robot:") else ""
            self.fleet_stop = {"by": operator, "via": via, "token": token, "at_s": self.now()}
            self._log.warning("fleet_stop", by=operator, via=via, token=token)
        try:
            host.request_mode("stopped", f"fleet stop by {operator}")
        except Exception as exc:  # e.g. in a fault: latched all the same, the fault outranks it
            detail = f"stop latched ({exc})"
        else:
            detail = "stopped"
        if first:
            self._relay(host.robot_id, token, origin.split(":", 1)[1] if origin.startswith("robot:") else "")
        return Ack(VERSION, host.robot_id, command.seq, True, detail[:256])

    def _relay(self, me: str, token: str, skip: str) -> None:
        if self.node is None:
            return
        for peer in sorted(self.node.router_endpoints):
            if peer in (me, skip):
                continue
            task = asyncio.ensure_future(self._relay_to(peer, token))
            self._relays.add(task)
            task.add_done_callback(self._relays.discard)

    async def _relay_to(self, peer: str, token: str) -> None:
        assert self.node is not None
        for _ in range(self.relay_attempts):
            try:
                ack = await self.node.send_command(peer, "relay_stop", token, timeout_s=self.relay_timeout_s, keep=True)
            except Exception as exc:  # ConfigError, ZMQError: log and give up on this peer
                self._log.warning("fleet_stop_relay_failed", peer=peer, error=str(exc))
                return
            if ack is not None:
                return

    def _fleet_resumed(self, host: ComponentHost, command: Command) -> Ack:
        """An operator lifts the stop: back to the mode before it (or search, then that mode)."""
        if self.fleet_stop is None:
            return Ack(VERSION, host.robot_id, command.seq, True, f"not stopped ({host.snapshot().mode})")
        self._log.warning("fleet_resume", by=command.sender, stopped_by=self.fleet_stop["by"])
        self.fleet_stop = None
        mode = self._before_stop if self._before_stop not in ("", "fault", "startup") else "stopped"
        try:
            host.request_mode(mode, f"fleet resume by {command.sender}")
        except Exception as exc:
            if mode in FLEET_MODES:  # e.g. the estimate went stale while everyone stood still:
                with contextlib.suppress(Exception):  # search, and enter it once the fleet has one
                    host.request_mode("detection", f"fleet resume by {command.sender}")
                self._resume = mode
                return Ack(VERSION, host.robot_id, command.seq, True, f"resumed; {mode} once the target is found"[:256])
            return Ack(VERSION, host.robot_id, command.seq, True, f"resumed; stays stopped ({exc})"[:256])
        return Ack(VERSION, host.robot_id, command.seq, True, mode)

    # -- status -------------------------------------------------------------------------------
    def _peers_status(self) -> list[dict[str, object]]:
        if self.node is None:
            return []
        return self.node.peers.snapshot(self.node.now())

    def hold_reason(self) -> str:
        """Why the running fleet mode holds position ("" = it runs its law, or no fleet mode)."""
        daemon = self._daemon()
        behavior = self.behaviors.get(daemon.mode) if daemon is not None else None
        return behavior.hold_reason if behavior is not None else ""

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
            "hold_reason": self.hold_reason(),
            "zap": node.zap_counts() if node else {},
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
                env.config.control.search_rate_radps, component.fleet.safety,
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
    fleet: FleetConfig, keys_dir: Path, auto_mode: str = "", context: Any = None,
    impairment: NetworkModel | None = None,
) -> tuple[FleetComponent, list[ModeSpec]]:
    """The component and mode specs to pass to ``Daemon(components=[c], modes=specs)``."""
    component = FleetComponent(fleet, keys_dir, auto_mode=auto_mode, context=context, impairment=impairment)
    return component, fleet_mode_specs(component)


