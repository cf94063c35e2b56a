"""World physics: exact kinematics, limits, watchdog, collisions, noise, battery, sensors, scene."""

from __future__ import annotations

import math

import pytest

from qbotd.codecs.kobuki import battery_percent
from qbotd.core.camera import CameraMount
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.robot import DriverLimits
from qbotd.testing.scenarios import scenario
from qbotd.world.world import World

STIFF = DriverLimits(max_linear_accel_mps2=1e6, max_angular_accel_radps2=1e6)
"""Acceleration limits so high the command is reached within the first substep (closed form)."""


def drive(world: World, name: str, linear: float, angular: float, until_s: float, every_s: float = 0.1) -> None:
    """Re-command (v, ω) every ``every_s`` (as a control loop would) until ``until_s``."""
    while world.time_s < until_s - 1e-9:
        world.command_velocity(name, linear, angular)
        world.advance_to(min(until_s, world.time_s + every_s))


def unicycle(pose: Pose2D, v: float, w: float, t: float) -> Pose2D:
    """Closed-form unicycle solution for constant (v, ω)."""
    if abs(w) < 1e-12:
        return Pose2D(pose.x_m + v * t * math.cos(pose.theta_rad), pose.y_m + v * t * math.sin(pose.theta_rad), pose.theta_rad)
    th = pose.theta_rad + w * t
    return Pose2D(
        pose.x_m + v / w * (math.sin(th) - math.sin(pose.theta_rad)),
        pose.y_m - v / w * (math.cos(th) - math.cos(pose.theta_rad)),
        wrap_angle(th),
    )


@pytest.mark.parametrize(
    ("v", "w"),
    [(0.3, 0.0), (-0.2, 0.0), (0.3, 0.5), (0.2, -1.2), (0.0, 1.0), (0.0, -2.5)],
    ids=["straight", "reverse", "arc-left", "arc-right", "turn-left", "turn-right"],
)
def test_kinematics_match_closed_form_unicycle_within_1mm(v: float, w: float) -> None:
    start = Pose2D(1.0, -2.0, 0.7)
    world = World(scenario(robots=[{"name": "qbot1", "x_m": 1.0, "y_m": -2.0, "theta_deg": math.degrees(0.7)}]), STIFF)
    drive(world, "qbot1", v, w, 10.0)
    got, want = world.pose("qbot1"), unicycle(start, v, w, 10.0)
    assert math.hypot(got.x_m - want.x_m, got.y_m - want.y_m) < 1e-3
    assert abs(wrap_angle(got.theta_rad - want.theta_rad)) < 1e-3 / 0.1175  # 1 mm at the wheel
    odom = world.odometry("qbot1")
    assert odom.frame_id == "world" and odom.pose == got  # no noise: perfect odometry
    assert math.isclose(odom.linear_mps, v, abs_tol=1e-9) and math.isclose(odom.angular_radps, w, abs_tol=1e-9)


def test_saturation_keeps_curvature() -> None:
    world = World(scenario(), STIFF)
    world.command_velocity("qbot1", 1.0, 2.0)  # wheels 0.765 / 1.235 m/s → scaled to ≤ 0.7
    world.advance_to(0.05)
    snap = world.snapshot("qbot1")
    assert max(abs(snap.wheel_left_mps), abs(snap.wheel_right_mps)) == pytest.approx(0.7)
    v, w = world.odometry("qbot1").linear_mps, world.odometry("qbot1").angular_radps
    assert v / w == pytest.approx(0.5)  # the commanded radius, 1.0 / 2.0
    drive(world, "qbot1", 1.0, 2.0, 3.0)
    p = world.pose("qbot1")
    assert math.hypot(p.x_m - 0.0, p.y_m - 0.5) == pytest.approx(0.5, abs=1e-6)  # on the 0.5 m circle


def test_acceleration_limits_are_respected() -> None:
    limits = DriverLimits(max_linear_accel_mps2=0.5, max_angular_accel_radps2=3.5)
    world = World(scenario(), limits)
    speeds = []
    for _ in range(300):
        world.command_velocity("qbot1", 0.6, 0.0)
        world.advance_by(world.substep_s)
        speeds.append(world.odometry("qbot1").linear_mps)
    steps = [b - a for a, b in zip([0.0, *speeds], speeds)]
    assert max(steps) <= 0.5 * world.substep_s + 1e-12
    assert speeds[99] == pytest.approx(0.25)  # 0.5 m/s² × 0.5 s
    assert speeds[-1] == pytest.approx(0.6)  # reached after 1.2 s, then held
    world.command_velocity("qbot1", 0.0, 4.0)
    world.advance_to(world.time_s + 0.1)
    assert world.odometry("qbot1").angular_radps == pytest.approx(0.35)  # 3.5 rad/s² × 0.1 s


def test_watchdog_stops_a_robot_whose_commands_stop() -> None:
    world = World(scenario(), STIFF)
    drive(world, "qbot1", 0.4, 0.0, 1.0)
    x_before = world.pose("qbot1").x_m
    assert world.odometry("qbot1").linear_mps == pytest.approx(0.4)
    world.advance_to(3.0)  # no more commands
    assert world.odometry("qbot1").linear_mps == 0.0
    travelled = world.pose("qbot1").x_m - x_before
    assert 0.0 < travelled <= 0.4 * (world.limits("qbot1").command_timeout_s + 0.1) + 1e-9
    assert [e.kind for e in world.events] == ["watchdog"]
    assert world.events[0].t_s == pytest.approx(1.0 - 0.1 + 0.2, abs=0.01)  # last command + timeout


def test_advance_granularity_does_not_change_the_result() -> None:
    noisy = {"speed_noise_std": 0.05, "slip_fraction": 0.02, "odom_noise_std": 0.02, "seed": 4}
    a = World(scenario(noise=noisy))
    b = World(scenario(noise=noisy))
    a.command_velocity("qbot1", 0.3, 0.4)
    b.command_velocity("qbot1", 0.3, 0.4)
    a.advance_to(0.15)
    for _ in range(30):
        b.advance_by(0.005)
    assert a.pose("qbot1") == b.pose("qbot1") and a.odometry("qbot1") == b.odometry("qbot1")


def _noisy_run(seed: int, world_seed: int = 0) -> World:
    noise = {"speed_noise_std": 0.05, "slip_fraction": 0.02, "odom_noise_std": 0.03, "odom_wheel_base_error": 0.02, "seed": seed}
    world = World(scenario(noise=noise), seed=world_seed)
    drive(world, "qbot1", 0.3, 0.3, 5.0)
    return world


def test_seeded_noise_is_reproducible_and_seed_dependent() -> None:
    first, again, other, offset = _noisy_run(1), _noisy_run(1), _noisy_run(2), _noisy_run(1, world_seed=5)
    assert first.pose("qbot1") == again.pose("qbot1")
    assert first.odometry("qbot1") == again.odometry("qbot1")
    assert first.pose("qbot1") != other.pose("qbot1")
    assert first.pose("qbot1") != offset.pose("qbot1")
    # Odometry drifts away from the truth, but stays in the right neighbourhood.
    drift = first.pose("qbot1").distance_to(first.odometry("qbot1").pose)
    assert 0.001 < drift < 0.3
    ideal = World(scenario(), STIFF)
    drive(ideal, "qbot1", 0.3, 0.3, 5.0)
    assert first.pose("qbot1").distance_to(ideal.pose("qbot1")) > 0.001  # slip loses distance


def test_battery_drains_and_reports_kobuki_percent() -> None:
    assert battery_percent(16.5) == pytest.approx(100.0)
    assert battery_percent(13.2) == pytest.approx(5.0)
    assert battery_percent(12.0) == 0.0
    idle = World(scenario())
    moving = World(scenario())
    idle.advance_to(60.0)
    drive(moving, "qbot1", 0.5, 0.0, 60.0)
    start = idle.scenario.battery.start_v
    assert idle.battery("qbot1").voltage_v == pytest.approx(start - 0.5 / 60, rel=1e-6)
    assert moving.battery("qbot1").voltage_v < idle.battery("qbot1").voltage_v < start
    assert idle.battery("qbot1").percent == pytest.approx(battery_percent(idle.battery("qbot1").voltage_v))


def test_scripted_safety_events() -> None:
    world = World(scenario(events=[
        {"t_s": 1.0, "robot": "qbot1", "kind": "wheel_drop", "side": "left", "duration_s": 0.5},
        {"t_s": 2.0, "robot": "qbot1", "kind": "cliff", "side": "center", "duration_s": 0.5},
    ]))
    world.advance_to(0.9)
    assert not world.safety("qbot1").triggered
    world.advance_to(1.2)
    assert world.safety("qbot1").active() == ["wheel_drop_left"]
    world.advance_to(2.1)
    assert world.safety("qbot1").active() == ["cliff_center"]
    world.advance_to(3.0)
    assert not world.safety("qbot1").triggered
    assert [(e.kind, e.other) for e in world.events] == [("wheel_drop", "left"), ("cliff", "center")]


def test_scene_shows_others_not_self() -> None:
    world = World(scenario(
        robots=[{"name": "qbot1"}, {"name": "qbot2", "x_m": 2.0, "y_m": 1.0}],
        distractors=[{"x_m": 3.0, "y_m": -1.0, "color": [40, 90, 220]}],
        boxes=[{"x_m": -3.0, "y_m": 0.0, "size_x_m": 0.5, "size_y_m": 0.5, "yaw_deg": 90.0}],
        lighting=[{"t_s": 0.0, "level": 1.0}, {"t_s": 1.0, "level": 0.4}],
    ))
    scene = world.scene("qbot1")
    assert [c.name for c in scene.cylinders] == ["qbot2"]
    assert (scene.cylinders[0].x_m, scene.cylinders[0].y_m, scene.cylinders[0].radius_m) == (2.0, 1.0, 0.175)
    target = [s for s in scene.spheres if s.is_target]
    assert len(target) == 1 and target[0].radius_m == 0.12 and target[0].z_m == 0.12
    assert (target[0].x_m, target[0].y_m) == (15.0, 15.0)
    assert len(scene.spheres) == 2 and scene.spheres[1].color == (40, 90, 220)
    assert scene.boxes[0].yaw_rad == pytest.approx(math.pi / 2)
    assert scene.room is not None and scene.chamber is None
    assert scene.lighting.level == 1.0
    world.advance_to(1.5)
    assert world.scene("qbot2").lighting.level == 0.4
    assert world.scene("qbot2").stamp_s == 1.5
    assert [c.name for c in world.scene().cylinders] == ["qbot1", "qbot2"]
    cam = world.camera_pose("qbot2", CameraMount(0.3, 0.1, 0.2))
    assert cam.robot == world.pose("qbot2") and cam.tilt_rad == 0.2


def test_unknown_robot_names_the_known_ones() -> None:
    world = World(scenario())
    with pytest.raises(KeyError, match="qbot1"):
        world.pose("qbot7")


def test_parked_robot_is_out_of_the_world_until_unparked() -> None:
    world = World(scenario(robots=[{"name": "qbot1"}, {"name": "qbot2", "x_m": 0.5}]))
    world.command_velocity("qbot2", 0.3, 0.0)
    world.advance_to(0.1)
    world.park("qbot2")
    parked = world.pose("qbot2")
    assert not world.present("qbot2")
    assert [c.name for c in world.scene("qbot1").cylinders] == []
    world.command_velocity("qbot1", 0.4, 0.0)  # qbot1 drives through where qbot2 stood
    for _ in range(30):
        world.command_velocity("qbot1", 0.4, 0.0)
        world.advance_by(0.1)
    assert world.pose("qbot2") == parked and world.counters["robot_robot"] == 0
    assert world.pose("qbot1").x_m > 0.9
    world.unpark("qbot2", Pose2D(-2.0, 0.0, 0.0))
    assert world.present("qbot2") and [c.name for c in world.scene("qbot1").cylinders] == ["qbot2"]
    world.command_velocity("qbot2", 0.3, 0.0)
    world.advance_by(1.0)
    assert world.pose("qbot2").x_m > -2.0


def test_cliff_region_fires_front_sensors_then_wheel_drops() -> None:
    world = World(scenario(cliffs=[{"x_m": 2.0, "y_m": 0.0, "size_x_m": 1.0, "size_y_m": 4.0}]), STIFF)
    seen: list[list[str]] = []
    while world.time_s < 6.0:
        world.command_velocity("qbot1", 0.3, 0.0)
        world.advance_by(0.05)
        active = world.safety("qbot1").active()
        if active and (not seen or seen[-1] != active):
            seen.append(active)
        if "wheel_drop_left" in active:
            break
    # Edge at x = 1.5: the centre sensor (0.15 m ahead) first, at x ≈ 1.35; the 45° ones at
    # x ≈ 1.394; the wheels (on the axle) when the centre crosses 1.5.
    assert seen[0] == ["cliff_center"]
    assert seen[1] == ["cliff_left", "cliff_center", "cliff_right"]
    assert seen[-1] == ["cliff_left", "cliff_center", "cliff_right", "wheel_drop_left", "wheel_drop_right"]
    assert world.pose("qbot1").x_m == pytest.approx(1.5, abs=0.016)
    kinds = [(e.kind, e.other) for e in world.events if e.kind in ("cliff", "wheel_drop")]
    assert kinds[0] == ("cliff", "center") and ("wheel_drop", "left") in kinds and ("wheel_drop", "right") in kinds
