"""``qbotd world``: serve one fake world over ZeroMQ; ``qbotd world record``: write a fakenect recording.

``qbotd world --scenario FILE [--bind tcp://127.0.0.1:5555] [--lockstep] [--duration S] [--json]``
binds a ROUTER socket and serves until SIGTERM/SIGINT (exit 0) or until world time reaches
``--duration``.  With ``--json`` stdout carries exactly two JSON lines — ``{"event": "serving", …}``
once bound (with the resolved endpoint, so ``--bind tcp://127.0.0.1:0`` picks a free port) and
``{"event": "stopped", …}`` with the counters — and logs go to stderr.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from qbotd.cli.common import (
    CliError,
    add_config_options,
    finite_float,
    non_negative_int,
    positive_float,
    positive_int,
    print_json,
    robot_config_from_args,
)

DEFAULT_BIND = "tcp://127.0.0.1:5555"


def register(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "world", help="serve a fake world to robot processes over ZeroMQ (or record from it)"
    )
    parser.add_argument("--scenario", default="", help="scenario TOML or bare name (default: config/scenarios/demo.toml)")
    parser.add_argument("--bind", default=DEFAULT_BIND, help=f"ZeroMQ endpoint to bind (default {DEFAULT_BIND}; port 0 = any free port)")
    parser.add_argument("--lockstep", action="store_true", help="advance only on step requests from a controller (faster than real time)")
    parser.add_argument("--duration", type=positive_float, default=None, metavar="S", help="stop when world time reaches S seconds")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="noise seed offset (default 0)")
    parser.add_argument("--json", action="store_true", help="JSON lines on stdout (serving, stopped); logs to stderr")
    parser.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    parser.set_defaults(handler=_serve)
    actions = parser.add_subparsers(dest="world_command", metavar="ACTION", parser_class=type(parser))
    actions.required = False
    record = actions.add_parser("record", help="render one robot's Kinect view into a fakenect recording directory")
    add_config_options(record)
    record.add_argument("--scenario", dest="record_scenario", default="", help="scenario TOML or bare name (default: demo)")
    record.add_argument("--robot", default="qbot1", help="whose camera (default qbot1)")
    record.add_argument("--out", type=Path, required=True, help="output directory (INDEX.txt, r-*.ppm, d-*.pgm, a-*.dump)")
    record.add_argument("--frames", type=positive_int, default=30, help="number of frames (default 30)")
    record.add_argument("--rate-hz", type=positive_float, default=30.0, help="frame rate, world time (default 30)")
    record.add_argument("--turn-radps", type=finite_float, default=0.0, help="turn the robot in place while recording (default 0)")
    record.add_argument("--overwrite", action="store_true", help="replace an existing recording in --out")
    record.add_argument("--seed", type=non_negative_int, default=0, help="world and sensor noise seed")
    record.set_defaults(handler=_record)


def _record(args: argparse.Namespace) -> int:
    """Advance the world frame by frame, render ``--robot``'s view, hand the frames to fakenect."""
    import importlib

    try:
        module = importlib.import_module("qbotd.worldio.fakenect")
    except ImportError as exc:
        raise CliError(f"world record: the fakenect writer is not available ({exc})") from None
    write_recording = getattr(module, "write_recording", None)
    if write_recording is None:
        raise CliError("world record: qbotd.worldio.fakenect has no write_recording()")
    from qbotd.world.render import Renderer
    from qbotd.world.scenario import load_scenario
    from qbotd.world.world import World

    config = robot_config_from_args(args)
    scenario = load_scenario(args.record_scenario, robot_radius_m=config.limits.robot_radius_m)
    world = World(scenario, config.limits, seed=args.seed)
    try:
        world.pose(args.robot)
    except KeyError as exc:
        raise CliError(f"world record: {exc.args[0]}") from None
    renderer = Renderer(config.camera.intrinsics(), seed=args.seed)
    mount = config.camera.mount()

    def frames() -> Iterator[tuple[Any, Any]]:
        for i in range(args.frames):
            world.advance_to(i / args.rate_hz)
            world.command_velocity(args.robot, 0.0, args.turn_radps)
            yield renderer.render(world.scene(args.robot), world.camera_pose(args.robot, mount))

    try:
        info = write_recording(args.out, frames(), rate_hz=args.rate_hz, overwrite=args.overwrite)
    except FileExistsError:
        raise CliError(f"world record: {args.out} already holds a recording (use --overwrite)") from None
    except (OSError, ValueError) as exc:
        raise CliError(f"world record: {exc}") from None
    print_json({"path": str(info.path), "frames": info.frames, "rate_hz": info.rate_hz, "robot": args.robot, "scenario": scenario.name})
    return 0


def _serve(args: argparse.Namespace) -> int:
    from qbotd.config.fleet import tcp_port_problem
    from qbotd.core.logsetup import configure
    from qbotd.world.scenario import load_scenario
    from qbotd.world.world import World

    problem = tcp_port_problem(args.bind, allow_any=True)
    if problem is not None:
        raise CliError(f"--bind {problem}", exit_code=2)
    configure("world", args.log_level, stream=sys.stderr if args.json else None)
    scenario = load_scenario(args.scenario)
    world = World(scenario, seed=args.seed)
    return asyncio.run(_run(args, world))


async def _run(args: argparse.Namespace, world: Any) -> int:
    import zmq.asyncio

    from qbotd.worldio.server import WorldServer

    context = zmq.asyncio.Context()
    server = WorldServer(world, args.bind, args.lockstep, context)
    try:
        try:
            endpoint = await server.start()
        except OSError as exc:
            raise CliError(f"world: {exc}") from None
        info = {
            "event": "serving",
            "endpoint": endpoint,
            "lockstep": args.lockstep,
            "scenario": world.scenario.name,
            "robots": list(world.robot_names),
        }
        if args.json:
            print_json(info)
        else:
            mode = "lock-step" if args.lockstep else "real time"
            print(f"world {world.scenario.name or '(unnamed)'} serving on {endpoint} ({mode}); robots: {', '.join(world.robot_names)}", flush=True)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, stop.set)
        serving = asyncio.create_task(server.run(args.duration))
        stopping = asyncio.create_task(stop.wait())
        await asyncio.wait({serving, stopping}, return_when=asyncio.FIRST_COMPLETED)
        for task in (serving, stopping):
            task.cancel()
        results = await asyncio.gather(serving, stopping, return_exceptions=True)
        for result in results:
            if isinstance(result, Exception):
                raise result
        summary = {"event": "stopped", **server.stats()}
        if args.json:
            print_json(summary)
        else:
            print(f"world stopped at t = {world.time_s:.2f} s; requests {server.requests}, malformed {server.malformed}, collisions {dict(world.counters)}", flush=True)
        return 0
    finally:
        await server.stop()
        context.term()
