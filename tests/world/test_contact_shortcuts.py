"""The world's per-substep shortcuts change nothing: few-robot pair broad phase, far target and
distractors skipped, encoder noise drawn in blocks — compared bit for bit with a world that
tests everything and draws two values per substep."""

from __future__ import annotations

import pytest

import qbotd.world.world as world_module
from qbotd.core.geometry import Pose2D
from qbotd.testing.scenarios import scenario
from qbotd.world.collisions import disc_disc
from qbotd.world.world import World


class _AllPairsWorld(World):
    """Reference: the exact contact test on every robot pair and every wall, no broad phase."""

    def _near_room_wall(self, robot):  # type: ignore[no-untyped-def]
        return True

    def _pair_contacts(self):  # type: ignore[no-untyped-def]
        items = [(name, robot) for name, robot in self._robots.items() if robot.present]
        out = []
        for i, (na, a) in enumerate(items):
            for nb, b in items[i + 1 :]:
                pa, pb = a.drive.pose, b.drive.pose
                c = disc_disc(pa.x_m, pa.y_m, a.drive.limits.robot_radius_m, pb.x_m, pb.y_m, b.drive.limits.robot_radius_m)
                out.append((na, a, nb, b, c))
        return out


class _ExhaustiveWorld(_AllPairsWorld):
    """Reference: every pair and every wall (as above), and the target and every
    distractor tested exactly too."""

    @staticmethod
    def _disc_may_matter(robot, key, x_m, y_m, radius_m):  # type: ignore[no-untyped-def]
        return True


def _drive(world: World, commands: dict[str, tuple[float, float]], until_s: float) -> None:
    while world.time_s < until_s - 1e-9:
        if round(world.time_s / world.substep_s) % 20 == 0:
            for name, (v, w) in commands.items():
                world.command_velocity(name, v, w)
        world.advance_by(world.substep_s)


def _small_crowd(seed: int) -> tuple[World, World, dict[str, tuple[float, float]]]:
    """Six robots (below the numpy broad phase's threshold) driven into a ball on a circle, two
    distractors, a wall and each other in a small room."""
    starts = [(0.35, -0.62, 90.0), (0.9, 0.2, 90.0), (-1.2, -0.9, 180.0), (0.2, -1.0, 0.0), (1.0, -1.0, 180.0), (-1.2, 0.3, 90.0)]
    robots = [{"name": f"r{i}", "x_m": x, "y_m": y, "theta_deg": th} for i, (x, y, th) in enumerate(starts)]
    scn = scenario(
        room={"min_x_m": -1.6, "min_y_m": -1.4, "max_x_m": 1.6, "max_y_m": 1.4},
        robots=robots,
        target={"motion": {"kind": "circle", "radius_m": 0.5, "speed_mps": 0.4}},
        distractors=[{"x_m": 0.9, "y_m": 0.9, "color": [200, 30, 30]}, {"x_m": -1.2, "y_m": 0.9, "color": [30, 200, 30]}],
        noise={"odom_noise_std": 0.01, "speed_noise_std": 0.02, "seed": seed},
    )
    # into the ball's path, a distractor, a wall, each other, the other distractor
    commands = {f"r{i}": (0.3, 0.05 * (i - 2.5)) for i in range(6)} | {"r0": (0.0, 0.0)}
    return World(scn, seed=seed), _ExhaustiveWorld(scn, seed=seed), commands


@pytest.mark.parametrize("seed", [0, 1])
def test_few_robot_shortcuts_change_nothing(seed: int) -> None:
    fast, ref, commands = _small_crowd(seed)
    assert len(fast.robot_names) <= world_module._BROAD_MIN_ROBOTS
    for t_end in (4.0, 8.0):
        for world in (fast, ref):
            _drive(world, commands, t_end)
        for name in fast.robot_names:
            assert fast.pose(name) == ref.pose(name)
            assert fast.odometry(name) == ref.odometry(name)
            assert fast._robots[name].contacts == ref._robots[name].contacts
            assert fast.safety(name) == ref.safety(name)
        assert list(fast.events) == list(ref.events)
        assert fast.max_penetration_m == ref.max_penetration_m
        for world in (fast, ref):  # a robot carried away mid-contact (r5 touches a distractor and a wall)
            world.place("r5", Pose2D(1.3, 1.1, 0.0))
    kinds = fast.counters  # every kind of contact happened
    assert kinds["robot_robot"] > 0 and kinds["robot_target"] > 0 and kinds["robot_distractor"] > 0 and kinds["robot_wall"] > 0


def test_encoder_noise_drawn_in_blocks_is_the_same_stream(monkeypatch: pytest.MonkeyPatch) -> None:
    """Odometry with the noise drawn 512 values at a time equals two values per substep."""
    def run() -> list[Pose2D]:
        fast, _, commands = _small_crowd(3)
        _drive(fast, commands, 6.0)
        return [fast.odometry(n).pose for n in fast.robot_names]

    blocks = run()
    monkeypatch.setattr(world_module, "_ODOM_BLOCK", 2)
    pairs = run()
    assert blocks == pairs
    assert blocks != [Pose2D(0.0, 0.0, 0.0)] * len(blocks)


def _crowd() -> tuple[World, World, dict[str, tuple[float, float]]]:
    """24 robots on a tight grid in a small room, each turning and driving: many simultaneous,
    chained robot-robot contacts (pushes propagate through neighbours), walls too."""
    robots = [
        {"name": f"r{i}", "x_m": -1.5 + 0.5 * (i % 6), "y_m": -1.0 + 0.5 * (i // 6), "theta_deg": 37.0 * i % 360.0}
        for i in range(24)
    ]
    room = {"min_x_m": -2.0, "min_y_m": -1.6, "max_x_m": 1.4, "max_y_m": 1.2}
    scn = scenario(room=room, robots=robots)
    commands = {f"r{i}": (0.3 + 0.02 * (i % 5), 0.4 * ((i % 3) - 1)) for i in range(24)}
    return World(scn, seed=3), _AllPairsWorld(scn, seed=3), commands


def test_contact_broad_phase_changes_nothing() -> None:
    """Skipping far robot pairs and far walls gives the same poses, contacts, bumpers and events
    bit for bit as testing everything — including a robot teleported away mid-contact."""
    fast, ref, commands = _crowd()
    for t_end in (3.0, 5.0):
        for world in (fast, ref):
            _drive(world, commands, t_end)
        assert fast.counters["robot_robot"] > 10 and fast.counters["robot_wall"] > 3  # the crowd really collides
        for name in fast.robot_names:
            assert fast.pose(name) == ref.pose(name)
            assert fast._robots[name].contacts == ref._robots[name].contacts
            assert fast.safety(name) == ref.safety(name)
        assert list(fast.events) == list(ref.events)
        assert fast.max_penetration_m == ref.max_penetration_m
        touching = next(n for n in fast.robot_names if any(k.startswith("robot:") for k in fast._robots[n].contacts))
        for world in (fast, ref):
            world.place(touching, Pose2D(0.9, 0.9, 0.0))  # away from its partner, which still feels it
