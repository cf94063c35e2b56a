"""What the fleet modes do: ``encircle`` and ``formation`` as pure behaviors.

One control step: extrapolate every peer's last published pose by its message age (stamps are on
the fleet clock), compute the nominal single-integrator velocity of this robot's point ahead from
the law (:mod:`behaviors.encircle` or :mod:`behaviors.formation`), add yaw-rate terms as sideways
point velocities (a small gaze toward the estimated target, the feed-forward of the commanded
direction's turn rate, a push out of the unstable heading after a reverse switch), cap the yaw
rate so the accel-limited base can stop on the heading, filter the result through the safety layer
(:mod:`behaviors.barrier`: neighbours and the target as constraints, wheel limits inside the same
QP) and map it to (v, ω).  While the shared estimate is young (``acquire_s``) encircle holds
range facing the target instead, so every camera feeds the filter before the ring forms.
Without a fresh shared estimate for ``estimate_grace_s`` the robot stops
and asks for ``detection`` (encircle), or keeps the formation without an anchor (formation).

No I/O and no clock reads: the caller passes the time, the pose, the peers and the estimate.
:class:`FleetBehavior` adapts this to the daemon's ``Behavior`` protocol (``step(ModeContext)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

from qbotd.behaviors.barrier import Obstacle, SafetyParams, point_ahead, safe_unicycle_command
from qbotd.behaviors.encircle import EncircleParams, encircle_velocity, hold_range_velocity
from qbotd.behaviors.formation import FormationParams, formation_velocity
from qbotd.behaviors.modes import ModeContext, ModeRequest, Step
from qbotd.behaviors.settings import EncircleSection, FormationSection
from qbotd.core.commands import STOP, VelocityCommand
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.robot import DriverLimits
from qbotd.core.views import EstimateView, PeerView

FleetKind = Literal["encircle", "formation"]


def extrapolate(
    peers: Sequence[PeerView], t_s: float, max_extrapolation_s: float = 0.5
) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Every peer's centre and controlled point carried forward to ``t_s`` (:meth:`PeerView.carried_to`)."""
    carried = [p.carried_to(t_s, max_extrapolation_s) for p in peers]
    return [c for c, _ in carried], [pt for _, pt in carried]


@dataclass(frozen=True, slots=True)
class FleetSettings:
    encircle: EncircleParams = EncircleParams()
    formation: FormationParams = FormationParams()
    safety: SafetyParams = SafetyParams()
    gaze_gain: float = 1.2
    """Turn toward the estimated target (1/s on the bearing), blended out at speed."""
    estimate_grace_s: float = 1.0
    """Without a fresh estimate for this long, encircle asks for detection."""
    estimate_max_age_s: float = 1.0
    search_rate_radps: float = 1.0
    """The turn rate of the daemon's detection mode (robot.toml ``control.search_rate_radps``),
    which a robot without the shared estimate falls back to; ``qbotd sim --fast`` turns it in
    place at this rate."""
    forward_after_s: float = 8.0
    """Drive backward when the target is behind the direction of travel, so the forward camera
    faces it (sightings ~75 % of the time instead of ~37 %, but every switch is a half turn that
    costs ~0.15 m of ring error) — only until the shared estimate has tracked the target this
    long without a restart (the coordinated-turn filter has learnt its velocity and turn rate);
    from then on the fleet coasts between sightings.  0 = never reverse, inf = always may."""
    acquire_s: float = 6.0
    """While the shared estimate is younger than this (since the filter's last start), every
    robot holds its range to the target *facing it* instead of running the ring law, so all the
    cameras feed the filter while it learns the target's velocity and turn rate; the ring forms
    after.  Driving to ring slots on a filter with 1–2 s of data left the ball out of every
    camera for 3–5 s and the robots drove into it (3 of 60 seeds).  0 = straight to the ring."""
    acquire_gaze_gain: float = 1.2
    """Turn toward the target while acquiring (1/s on sin(bearing)), at any speed."""
    look_when_older_s: float = 0.0
    """Turn around to look only when nobody has seen the target for this long."""
    reverse_above_deg: float = 110.0
    """Reverse when the target lies more than this off the direction of travel (forward again
    below 180° minus this)."""
    min_dwell_s: float = 3.0
    """Keep a driving direction at least this long (each switch costs a half turn)."""
    braking_accel_radps2: float = 2.0
    """Angular deceleration the yaw-rate cap assumes (the base's 3.5 rad/s² derated for the
    control period and command latency); 0 disables the cap."""
    min_turn_cap_radps: float = 0.8
    """The cap never goes below this (a ring turning with the target needs ~0.5 rad/s)."""
    turn_ff_tau_s: float = 0.5
    """Low-pass time constant of the commanded direction's turn rate (0 disables the feed-forward)."""
    turn_ff_max_radps: float = 1.0
    align_gain: float = 1.0
    """Heading alignment (1/s): adds k·(e − sin e) to the yaw rate, e the error between the
    heading and the direction of travel (reversed when driving backward).  The point-ahead map
    alone turns at (|u|/d)·sin e, which vanishes at e = π: right after a reverse switch the
    robot would first drive the wrong way until a perturbation grows.  ≈ 0 for small e."""


LEAVING_MODES = frozenset({"low_battery", "docking"})
"""A peer in one of these modes has left the formation (its battery is low): it takes no slot on
the ring and no place in the formation, but the safety barrier still keeps clear of it."""


@dataclass(frozen=True, slots=True)
class FleetInputs:
    robot_id: str
    now_s: float
    pose: Pose2D
    peers: Sequence[PeerView]
    estimate: EstimateView | None


@dataclass(frozen=True, slots=True)
class FleetOutput:
    command: VelocityCommand
    u_nominal: tuple[float, float] = (0.0, 0.0)
    u_safe: tuple[float, float] = (0.0, 0.0)
    barrier_active: bool = False
    feasible: bool = True
    fallback: str | None = None
    """A mode to request and why, e.g. ``"detection"`` when the shared estimate is lost."""
    cause: str = ""


class FleetController:
    """The same law on every robot: one instance per robot, ``step`` every control period."""

    def __init__(self, kind: FleetKind, settings: FleetSettings = FleetSettings()) -> None:
        self.kind = kind
        self.settings = settings
        self._estimate_seen_s = -math.inf
        self._started_s: float | None = None
        self.reverse = False
        self.switches = 0
        d = abs(settings.safety.point_ahead_m)
        self._safety_forward = replace(settings.safety, point_ahead_m=d)
        self._safety_reverse = replace(settings.safety, point_ahead_m=-d)
        self._switched_s = -math.inf
        self._dir_prev: tuple[float, float] | None = None
        self._turn_ff = 0.0

    @property
    def point_ahead_m(self) -> float:
        """The signed d this robot controls now (publish it: peers' barriers need it)."""
        d = abs(self.settings.safety.point_ahead_m)
        return -d if self.reverse else d

    def _choose_direction(
        self, now_s: float, pose: Pose2D, u: tuple[float, float], est: EstimateView | None, others: list[tuple[float, float]]
    ) -> None:
        """Drive in reverse when the target is behind the direction of travel, so the camera
        (which looks forward) faces it; switch only where the new point is inside the safe set,
        so the barrier's invariant survives the jump of the controlled point."""
        if est is None or math.hypot(*u) < 0.05:
            return
        may_reverse = now_s - est.started_s < self.settings.forward_after_s
        if not (may_reverse or self.reverse):
            return
        heading_of_travel = math.atan2(u[1], u[0])
        to_target = math.atan2(est.y_m - pose.y_m, est.x_m - pose.x_m)
        off = abs(wrap_angle(to_target - heading_of_travel))
        behind = off > math.radians(self.settings.reverse_above_deg)
        ahead = off < math.radians(180.0 - self.settings.reverse_above_deg)
        want = (True if behind else False if ahead else self.reverse) and may_reverse
        if want == self.reverse or now_s - self._switched_s < self.settings.min_dwell_s:
            return
        if now_s - est.last_update_s < self.settings.look_when_older_s:
            return
        d = abs(self.settings.safety.point_ahead_m) * (-1.0 if want else 1.0)
        new = point_ahead(pose.x_m, pose.y_m, pose.theta_rad, d)
        sp = self.settings.safety
        if any(math.dist(new, o) < sp.pair_distance_m for o in others):
            return
        if math.dist(new, (est.x_m, est.y_m)) < sp.obstacle_distance_m:
            return
        self.reverse = want
        self.switches += 1
        self._switched_s = now_s

    def _fresh(self, inputs: FleetInputs) -> EstimateView | None:
        est = inputs.estimate
        if est is None or inputs.now_s - est.stamp_s > self.settings.estimate_max_age_s:
            return None
        return est

    def step(self, inputs: FleetInputs) -> FleetOutput:
        s = self.settings
        if self._started_s is None:
            self._started_s = inputs.now_s
        est = self._fresh(inputs)
        if est is not None:
            self._estimate_seen_s = inputs.now_s
        elif self.kind == "encircle":
            since = max(self._estimate_seen_s, self._started_s)
            if inputs.now_s - since > s.estimate_grace_s:
                return FleetOutput(STOP, fallback="detection", cause="shared target estimate lost")
            return FleetOutput(STOP)
        pose = inputs.pose
        peer_centres, peer_points = extrapolate(inputs.peers, inputs.now_s)
        acquiring = self.kind == "encircle" and est is not None and inputs.now_s - est.started_s < s.acquire_s
        if acquiring:
            assert est is not None
            u = hold_range_velocity((pose.x_m, pose.y_m), (est.x_m, est.y_m), (est.vx_mps, est.vy_mps), s.encircle)
        else:
            u = self._nominal(inputs, pose, est, peer_centres)
        self._choose_direction(inputs.now_s, pose, u, est, peer_points)
        safety = self._safety_reverse if self.reverse else self._safety_forward
        if est is not None:
            u = self._add_gaze(pose, u, est, s.acquire_gaze_gain if acquiring else None)
        if not acquiring:  # the gaze sets the heading; the travel is radial, along it
            u = self._add_alignment(pose, u)
        u = self._add_turn_feedforward(inputs.now_s, pose, u)
        safety = self._braking_limit(pose, u, safety)
        obstacles = [] if est is None else [Obstacle(est.x_m, est.y_m, est.vx_mps, est.vy_mps)]
        safe = safe_unicycle_command((pose.x_m, pose.y_m, pose.theta_rad), u, peer_points, obstacles, safety)
        command = VelocityCommand(safe.linear_mps, safe.angular_radps)
        return FleetOutput(command, u, safe.u, safe.modified, safe.feasible)

    def _nominal(
        self,
        inputs: FleetInputs,
        pose: Pose2D,
        est: EstimateView | None,
        peer_points: list[tuple[float, float]],
    ) -> tuple[float, float]:
        """The law evaluated at the robot centres (so the centres settle on the shape), applied
        as the velocity of the controlled point."""
        s = self.settings
        own = (pose.x_m, pose.y_m)
        members = [(p, pt) for p, pt in zip(inputs.peers, peer_points) if p.mode not in LEAVING_MODES]
        if self.kind == "encircle":
            assert est is not None
            target = (est.x_m, est.y_m)
            return encircle_velocity(own, [pt for _, pt in members], target, (est.vx_mps, est.vy_mps), s.encircle)
        else:
            positions = {p.robot_id: pt for p, pt in members}
            positions[inputs.robot_id] = own
            anchor = None if est is None else (est.x_m, est.y_m)
            vel = (0.0, 0.0) if est is None else (est.vx_mps, est.vy_mps)
            u = formation_velocity(inputs.robot_id, positions, s.formation, anchor, vel)
        return u

    def _turned(self, pose: Pose2D, u: tuple[float, float], w: float) -> tuple[float, float]:
        """``u`` plus the sideways point velocity d·w that adds exactly ``w`` to ω (the point
        ahead of a robot turning in place moves at d·ω across the heading)."""
        side = self.point_ahead_m * w
        return u[0] - math.sin(pose.theta_rad) * side, u[1] + math.cos(pose.theta_rad) * side

    def _braking_limit(self, pose: Pose2D, u: tuple[float, float], safety: SafetyParams) -> SafetyParams:
        """Cap |ω| so the base can still stop turning where the heading meets the travel
        direction: ω² ≤ 2·α·|e| (α the base's angular deceleration, derated).  Without it the
        point-ahead law asks for 3 rad/s until the last moment and the accel-limited base
        overshoots by ~70° (measured), driving the wrong way for a second after every reverse
        switch.  A tighter symmetric limit is still a linear constraint containing u = 0, so
        the safety QP keeps its guarantees."""
        alpha = self.settings.braking_accel_radps2
        if alpha <= 0.0 or math.hypot(*u) < 1e-3:
            return safety
        want = math.atan2(u[1], u[0]) + (math.pi if self.reverse else 0.0)
        e = abs(wrap_angle(want - pose.theta_rad))
        cap = max(self.settings.min_turn_cap_radps, math.sqrt(2.0 * alpha * e))
        if cap >= safety.max_angular_speed_radps:
            return safety
        return replace(safety, max_angular_speed_radps=cap)

    def _add_turn_feedforward(self, now_s: float, pose: Pose2D, u: tuple[float, float]) -> tuple[float, float]:
        """Add the turn rate of the commanded direction to ω (through a sideways point velocity
        d·ω_ff).  The point ahead moves at v·e_θ + d·θ̇·e_⊥: on a ring that turns with the
        target (0.5 rad/s in the demo) the centre otherwise falls d·θ̇/k_ρ ≈ 4 cm off."""
        tau = self.settings.turn_ff_tau_s
        speed = math.hypot(*u)
        if tau <= 0.0 or speed < 0.05:
            self._dir_prev = None
            return u
        direction = math.atan2(u[1], u[0])
        if self._dir_prev is not None:
            t_prev, d_prev = self._dir_prev
            dt = now_s - t_prev
            if 0.0 < dt < 0.5:
                rate = wrap_angle(direction - d_prev) / dt
                self._turn_ff += min(1.0, dt / tau) * (rate - self._turn_ff)
        self._dir_prev = (now_s, direction)
        w = max(-self.settings.turn_ff_max_radps, min(self.settings.turn_ff_max_radps, self._turn_ff))
        return self._turned(pose, u, w)

    def _add_alignment(self, pose: Pose2D, u: tuple[float, float]) -> tuple[float, float]:
        """Turn the heading onto the direction of travel through the unstable half (see
        :attr:`FleetSettings.align_gain`); a sideways point velocity d·w adds exactly w to ω."""
        k = self.settings.align_gain
        if k <= 0.0 or math.hypot(*u) < 1e-3:
            return u
        want = math.atan2(u[1], u[0]) + (math.pi if self.reverse else 0.0)
        e = wrap_angle(want - pose.theta_rad)
        return self._turned(pose, u, k * (e - math.sin(e)))

    def _add_gaze(
        self, pose: Pose2D, u: tuple[float, float], est: EstimateView, full_gain: float | None = None
    ) -> tuple[float, float]:
        """Rotate the camera toward the target: at ``gaze_gain`` blended out as the law asks for
        more motion, or at ``full_gain`` whatever the speed (acquiring).

        A turn in place at rate ω moves the point ahead at d·ω sideways, so the term is a
        velocity like any other and goes through the same safety filter.
        """
        bx, by = pose.to_body(est.x_m, est.y_m)
        bearing = math.atan2(by, bx)
        if full_gain is None:
            speed = math.hypot(*u)
            blend = max(0.0, 1.0 - speed / max(self.settings.encircle.max_speed_mps, 1e-6))
            w = self.settings.gaze_gain * blend * math.sin(bearing)
        else:
            w = full_gain * math.sin(bearing)
        return self._turned(pose, u, w)


def settings_from_config(
    encircle: EncircleSection,
    formation: FormationSection,
    limits: DriverLimits,
    max_linear_mps: float | None = None,
    search_rate_radps: float = 1.0,
) -> FleetSettings:
    """Build :class:`FleetSettings` from ``fleet.toml``'s ``[encircle]``/``[formation]`` tables
    (and, from robot.toml, the speed cap and the detection mode's search rate)."""
    wheel = min(limits.max_wheel_speed_mps, max_linear_mps or limits.max_wheel_speed_mps)
    speed = 0.9 * wheel
    return FleetSettings(
        encircle=EncircleParams(
            encircle.radius_m, encircle.angular_speed_radps, encircle.radial_gain,
            encircle.spacing_gain, speed,
        ),
        formation=FormationParams(formation.shape, formation.spacing_m, formation.gain, 0.5, speed),
        safety=SafetyParams(
            safety_distance_m=encircle.safety_distance_m,
            target_clearance_m=encircle.target_clearance_m,
            wheel_base_m=limits.wheel_base_m,
            max_wheel_speed_mps=wheel,
            max_angular_speed_radps=limits.max_angular_speed_radps,
        ),
        search_rate_radps=search_rate_radps,
    )


PeersProvider = Callable[[float], Sequence[PeerView]]
EstimateProvider = Callable[[float], EstimateView | None]


FLEET_EXTRA = "fleet"
"""The ``ModeContext.extras`` key under which the fleet component passes a :class:`FleetSnapshot`."""


@dataclass(frozen=True, slots=True)
class FleetSnapshot:
    """What the mesh component knows at one control tick (times on the fleet clock)."""

    now_s: float
    pose: Pose2D | None
    peers: tuple[PeerView, ...]
    estimate: EstimateView | None


class FleetBehavior:
    """The daemon-side adapter: ``step(ModeContext) -> Step`` around a :class:`FleetController`.

    Reads the fleet's view from ``ctx.extras["fleet"]`` (no snapshot → stop; the component is
    missing).  Publishes the signed control-point distance it uses through
    :attr:`point_ahead_m`, which the component puts into the robot's state messages.
    """

    def __init__(self, robot_id: str, kind: FleetKind, settings: FleetSettings) -> None:
        self.robot_id = robot_id
        self.controller = FleetController(kind, settings)

    @property
    def point_ahead_m(self) -> float:
        return self.controller.point_ahead_m

    def step(self, ctx: ModeContext) -> Step:
        snap = ctx.extras.get(FLEET_EXTRA)
        if not isinstance(snap, FleetSnapshot):
            return Step(STOP, ModeRequest("detection", "fleet mesh is not running"))
        pose = snap.pose if snap.pose is not None else ctx.pose
        if pose is None:
            return Step(STOP)
        out = self.controller.step(FleetInputs(self.robot_id, snap.now_s, pose, snap.peers, snap.estimate))
        if out.fallback is not None:
            return Step(STOP, ModeRequest(out.fallback, out.cause))
        return Step(out.command)
