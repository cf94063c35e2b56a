"""Collisions: every kind is detected, reported once per contact, and never passed through."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qbotd.testing.scenarios import scenario
from qbotd.world.world import World

ROOM = {"min_x_m": -3.0, "min_y_m": -3.0, "max_x_m": 3.0, "max_y_m": 3.0}
R = 0.175


def run(world: World, commands: dict[str, tuple[float, float]], until_s: float, check: Callable[[World], None]) -> None:
    """Drive every robot with its (v, ω) until ``until_s``, checking ``check`` after every substep."""
    while world.time_s < until_s - 1e-9:
        if round(world.time_s / world.substep_s) % 20 == 0:
            for name, (v, w) in commands.items():
                world.command_velocity(name, v, w)
        world.advance_by(world.substep_s)
        check(world)


def test_robot_wall_stops_at_the_wall_and_presses_centre_bumper() -> None:
    world = World(scenario(room=ROOM, robots=[{"name": "qbot1", "x_m": 2.0, "theta_deg": 0.0}]))
    gaps: list[float] = []
    run(world, {"qbot1": (0.5, 0.0)}, 4.0, lambda w: gaps.append(3.0 - w.pose("qbot1").x_m - R))
    assert min(gaps) > -1e-9  # never into the wall
    assert world.pose("qbot1").x_m == pytest.approx(3.0 - R, abs=1e-9)
    assert world.counters["robot_wall"] == 1  # one contact, held, not chattering
    event = [e for e in world.events if e.kind == "robot_wall"][0]
    assert event.robot == "qbot1" and event.other == "wall_east"
    assert event.t_s == pytest.approx(1.0 + (0.825 - 0.25) / 0.5, abs=0.01)  # 1 s ramp (0.25 m), then 0.5 m/s
    assert world.safety("qbot1").active() == ["bumper_center"]
    assert world.max_penetration_m <= 0.5 * world.substep_s + 1e-9


@pytest.mark.parametrize(("heading_deg", "bumper"), [(45.0, "bumper_left"), (135.0, "bumper_right"), (90.0, "bumper_center")])
def test_bumper_side_follows_contact_direction(heading_deg: float, bumper: str) -> None:
    world = World(scenario(room=ROOM, robots=[{"name": "qbot1", "y_m": 2.5, "theta_deg": heading_deg}]))
    run(world, {"qbot1": (0.3, 0.0)}, 3.0, lambda w: None)
    assert world.pose("qbot1").y_m <= 3.0 - R + 1e-9
    assert world.safety("qbot1").active() == [bumper]


def test_backing_away_releases_the_bumper() -> None:
    world = World(scenario(room=ROOM, robots=[{"name": "qbot1", "x_m": 2.6}]))
    run(world, {"qbot1": (0.3, 0.0)}, 2.0, lambda w: None)
    assert world.safety("qbot1").bumper_center
    run(world, {"qbot1": (-0.2, 0.0)}, 3.0, lambda w: None)
    assert not world.safety("qbot1").triggered
    assert world.counters["robot_wall"] == 1


def test_robot_robot_both_stop_and_both_feel_it() -> None:
    world = World(scenario(room=ROOM, robots=[{"name": "qbot1", "x_m": -1.0}, {"name": "qbot2", "x_m": 1.0, "theta_deg": 180.0}]))
    gaps: list[float] = []
    run(world, {"qbot1": (0.4, 0.0), "qbot2": (0.4, 0.0)}, 5.0,
        lambda w: gaps.append(w.pose("qbot1").distance_to(w.pose("qbot2")) - 2 * R))
    assert min(gaps) > -1e-9
    assert world.counters["robot_robot"] == 1
    assert [(e.robot, e.other) for e in world.events if e.kind == "robot_robot"] == [("qbot1", "qbot2")]
    assert world.safety("qbot1").bumper_center and world.safety("qbot2").bumper_center
    # Equal pushes: they meet in the middle.
    assert world.pose("qbot1").x_m == pytest.approx(-R, abs=1e-6)


def test_robot_box_never_enters_a_rotated_box() -> None:
    box = {"x_m": 1.5, "y_m": 0.0, "size_x_m": 0.4, "size_y_m": 0.8, "yaw_deg": 30.0}
    world = World(scenario(room=ROOM, boxes=[box], robots=[{"name": "qbot1", "x_m": -1.0}]))

    def inside_box(w: World) -> None:
        p = w.pose("qbot1")
        c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
        lx, ly = c * (p.x_m - 1.5) + s * p.y_m, -s * (p.x_m - 1.5) + c * p.y_m
        qx, qy = max(-0.2, min(0.2, lx)), max(-0.4, min(0.4, ly))
        assert math.hypot(lx - qx, ly - qy) > R - 1e-6

    run(world, {"qbot1": (0.5, 0.0)}, 6.0, inside_box)
    assert world.counters["robot_box"] == 1
    assert world.safety("qbot1").triggered


def test_robot_target_and_distractor_are_solid() -> None:
    world = World(scenario(
        room=ROOM,
        robots=[{"name": "qbot1", "x_m": -2.0}, {"name": "qbot2", "x_m": -2.0, "y_m": 1.0}],
        target={"motion": {"kind": "static", "x_m": 0.0, "y_m": 0.0}},
        distractors=[{"x_m": 0.0, "y_m": 1.0, "color": [200, 30, 30]}],
    ))
    run(world, {"qbot1": (0.4, 0.0), "qbot2": (0.4, 0.0)}, 8.0, lambda w: None)
    assert world.pose("qbot1").x_m == pytest.approx(-(R + 0.12), abs=1e-6)
    assert world.pose("qbot2").x_m == pytest.approx(-(R + 0.12), abs=1e-6)
    assert world.counters["robot_target"] == 1 and world.counters["robot_distractor"] == 1


def test_moving_target_pushes_a_robot_instead_of_passing_through() -> None:
    world = World(scenario(
        room=ROOM,
        robots=[{"name": "qbot1", "x_m": 0.6, "y_m": 0.0}],
        target={"motion": {"kind": "circle", "radius_m": 0.6, "speed_mps": 0.5, "phase_deg": -90.0}},
    ))
    def no_overlap(w: World) -> None:
        t, p = w.target(), w.pose("qbot1")
        assert math.hypot(t.x_m - p.x_m, t.y_m - p.y_m) >= R + 0.12 - 1e-6
    run(world, {}, 3.0, no_overlap)
    assert world.counters["robot_target"] >= 1
    assert world.pose("qbot1").distance_to(world.pose("qbot1").__class__(0.6, 0.0)) > 0.05


def test_chamber_wall_holds_the_robot_inside() -> None:
    world = World(scenario(chamber={"radius_m": 2.0}, robots=[{"name": "qbot1", "x_m": 1.0, "y_m": 1.0, "theta_deg": 45.0}],
                           target={"motion": {"kind": "static"}}))
    radii: list[float] = []
    run(world, {"qbot1": (0.5, 0.3)}, 8.0, lambda w: radii.append(math.hypot(w.pose("qbot1").x_m, w.pose("qbot1").y_m)))
    assert max(radii) <= 2.0 - R + 1e-9
    assert world.counters["robot_wall"] >= 1


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    starts=st.lists(st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.floats(-180, 180)), min_size=2, max_size=4),
    commands=st.lists(st.tuples(st.floats(-0.7, 0.7), st.floats(-3.0, 3.0)), min_size=4, max_size=4),
)
def test_nothing_ever_passes_through_anything(starts: list[tuple[float, float, float]], commands: list[tuple[float, float]]) -> None:
    robots = []
    for x, y, th in starts:  # place only non-overlapping robots
        if all(math.hypot(x - r["x_m"], y - r["y_m"]) > 2 * R + 0.01 for r in robots):
            robots.append({"name": f"r{len(robots)}", "x_m": x, "y_m": y, "theta_deg": th})
    world = World(scenario(
        room=ROOM,
        robots=robots,
        boxes=[{"x_m": 0.0, "y_m": 0.0, "size_x_m": 0.3, "size_y_m": 0.6, "yaw_deg": 20.0}],
        target={"motion": {"kind": "line", "x_m": 1.0, "y_m": 2.7, "heading_deg": -60.0, "speed_mps": 0.7}},
    ))
    for r in robots:  # skip robots that start inside the box or on the ball
        p = (r["x_m"], r["y_m"])
        if abs(p[0]) < 0.6 and abs(p[1]) < 0.6 or math.hypot(p[0] - 1.0, p[1] - 2.7) < 0.4:
            return
    plan = {r["name"]: commands[i] for i, r in enumerate(robots)}

    def check(w: World) -> None:
        poses = [w.pose(r["name"]) for r in robots]
        for i, p in enumerate(poses):
            assert -3.0 + R - 1e-6 <= p.x_m <= 3.0 - R + 1e-6 and -3.0 + R - 1e-6 <= p.y_m <= 3.0 - R + 1e-6
            for q in poses[i + 1 :]:
                assert p.distance_to(q) >= 2 * R - 1e-6
    run(world, plan, 3.0, check)
    assert world.max_penetration_m < 0.02
