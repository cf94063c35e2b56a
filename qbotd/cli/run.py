"""``qbotd run``: the per-robot daemon as a process (signals, logging, systemd notify).

The :class:`qbotd.daemon.app.Daemon` itself is process-agnostic; this entry point adds what is
process-global: structlog configuration, SIGTERM/SIGINT handling (wheels zero, driver closed,
exit 0 within 1 s), and the sd_notify protocol (READY=1 once startup passes, STATUS= on mode
changes, WATCHDOG=1 from the control loop, STOPPING=1 on shutdown).  Exit codes: 0 stopped by a
signal, 1 a task crashed (systemd restarts it), 2 bad config or arguments.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from qbotd.cli.common import CliError, add_config_options, robot_config_from_args

if TYPE_CHECKING:
    from qbotd.config.fleet import FleetConfig
    from qbotd.config.robot import RobotConfig
    from qbotd.daemon.extension import Component
    from qbotd.daemon.machine import ModeSpec
    from qbotd.telemetry.sink import TelemetrySink


SWITCH_INTERVAL_S = 0.0005


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "run",
        help="run the robot daemon (modes, vision, control loop, control socket)",
        description="Run one robot's daemon in the foreground.  Stop it with SIGTERM or Ctrl-C.",
    )
    add_config_options(p)
    p.add_argument("--robot-id", help="override robot.id (also names the socket and the fake robot)")
    p.add_argument("--driver", help="override robot.driver: fake or qbot2")
    p.add_argument("--serial", metavar="PATH", help="override qbot2.device (qbot2 driver), e.g. /dev/kobuki")
    p.add_argument("--camera", metavar="KIND", help="override camera.kind: none, or a camera the driver serves (fake: fake; qbot2: kinect)")
    p.add_argument("--socket", metavar="PATH", help="control socket path (default: RobotConfig.socket_path())")
    p.add_argument("--scenario", metavar="FILE", help="override fake.scenario (in-process world)")
    p.add_argument("--world", metavar="ENDPOINT", help="override fake.world_endpoint, e.g. tcp://127.0.0.1:5600")
    p.add_argument("--log-level", choices=["debug", "info", "warning", "error"], help="override robot.log_level")
    add_sink_options(p)
    add_extension_options(p)
    p.set_defaults(handler=run_command)


def add_sink_options(parser: argparse.ArgumentParser) -> None:
    """Telemetry flags: ``--record``, ``--foxglove`` (see ``qbotd.telemetry.build``)."""
    from qbotd.cli.telemetry_args import add_telemetry_arguments

    add_telemetry_arguments(parser)


def build_sink(args: argparse.Namespace, config: RobotConfig) -> TelemetrySink:
    """The telemetry sink for this run (NullSink without ``--record``/``--foxglove``)."""
    from qbotd.cli.telemetry_args import sink_from_args

    return sink_from_args(args, robot_id=config.robot.id, metadata={"driver": config.robot.driver})


def add_extension_options(parser: argparse.ArgumentParser) -> None:
    """Fleet flags: ``--fleet FILE`` joins the mesh (``--fleet-mode`` enters a fleet mode)."""
    group = parser.add_argument_group("fleet")
    group.add_argument("--fleet", type=Path, default=None, metavar="FILE", help="fleet.toml: join the fleet mesh (keys from mesh.keys_dir)")
    group.add_argument("--fleet-mode", choices=["encircle", "formation"], default="", help="enter this fleet mode once startup passed and a shared estimate exists")


def build_extensions(args: argparse.Namespace, fleet: FleetConfig | None) -> tuple[list[Component], list[ModeSpec]]:
    """Components and extra modes for the Daemon (the fleet mesh when ``--fleet`` is given)."""
    if fleet is None:
        if args.fleet_mode:
            raise CliError("--fleet-mode needs --fleet FILE", exit_code=2)
        return [], []
    from qbotd.fleet.component import fleet_extension
    from qbotd.mesh.keys import resolve_keys_dir

    component, specs = fleet_extension(fleet, resolve_keys_dir(args.fleet, fleet), auto_mode=args.fleet_mode)
    return [component], specs


def overrides_from_args(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """Flag → config key overrides, applied after ``--set`` (flags win)."""
    pairs = [
        ("robot.id", args.robot_id),
        ("robot.driver", args.driver),
        ("qbot2.device", args.serial),
        ("camera.kind", args.camera),
        ("fake.scenario", args.scenario),
        ("fake.world_endpoint", args.world),
        ("robot.log_level", args.log_level),
        ("robot.socket_path", getattr(args, "socket", None)),
    ]
    return [(key, value) for key, value in pairs if value is not None]


def _stopped_while_starting(signum: int, frame: object) -> None:
    """SIGTERM before the daemon installed its own handler: nothing has been commanded yet, so
    stopping is simply exiting (0), not the default kill (a supervisor would log a crash)."""
    raise SystemExit(0)


def run_command(args: argparse.Namespace) -> int:
    import signal

    signal.signal(signal.SIGTERM, _stopped_while_starting)
    from qbotd.config.fleet import load_fleet_config

    config = robot_config_from_args(args, overrides_from_args(args))
    fleet = load_fleet_config(args.fleet) if args.fleet is not None else None
    if fleet is not None:
        config = fleet.with_start_pose(config, str(args.fleet))
    from qbotd import __version__
    from qbotd.config.robot import default_robot_config_path
    from qbotd.core.logsetup import configure, get_logger

    configure(config.robot.id, config.robot.log_level)
    # The first line of every run: which build, which config (a journal read later needs both).
    get_logger("run").info("qbotd starting", version=__version__, config=str(args.config or default_robot_config_path()),
                           fleet=str(args.fleet) if args.fleet is not None else None)
    components, modes = build_extensions(args, fleet)
    sink = build_sink(args, config)
    import asyncio
    import sys

    # A worker thread running Python bytecode holds the GIL for up to the switch interval
    # (5 ms by default) before the event loop may run; 0.5 ms keeps that out of the control
    # loop's jitter and the frame-to-command latency.
    sys.setswitchinterval(SWITCH_INTERVAL_S)

    try:
        from qbotd.config.robot import default_robot_config_path

        config_path = args.config or default_robot_config_path()
        return asyncio.run(_main(config, sink, components, modes, config_path))
    finally:
        sink.close()


async def _main(
    config: RobotConfig,
    sink: TelemetrySink,
    components: list[Component],
    modes: list[ModeSpec],
    config_path: Path | None = None,
) -> int:
    import asyncio
    import signal

    from qbotd.core.errors import QbotdError
    from qbotd.core.logsetup import get_logger
    from qbotd.daemon.app import Daemon, DaemonCrashed, DaemonOptions
    from qbotd.daemon.notify import Notifier
    from qbotd.drivers.registry import create_driver

    log = get_logger("run")
    notifier = Notifier.from_env()
    driver = create_driver(config)  # DriverRegistryError: one line, exit 2
    options = DaemonOptions(config_path=config_path)
    daemon = Daemon(config, driver, sink=sink, components=components, modes=modes, options=options)
    daemon.on_ready.append(lambda mode: notifier.ready(f"{config.robot.id}: {mode}"))
    daemon.on_mode.append(
        lambda mode, previous, cause: notifier.status(f"{config.robot.id}: {mode} ({cause})")
    )
    daemon.on_tick.append(notifier.watchdog)
    loop = asyncio.get_running_loop()
    signals = (signal.SIGTERM, signal.SIGINT)
    for sig in signals:
        loop.add_signal_handler(sig, daemon.request_stop)
    try:
        try:
            await daemon.start()
        except QbotdError:
            raise  # bad config, socket in use or unusable, …: one line and its exit code
        except OSError as exc:
            raise CliError(f"cannot start: {exc}") from None
        except Exception as exc:
            # start() already stopped the wheels and closed the driver; this is a bug or a device
            # that misbehaves: one line for the operator, the traceback for the journal.
            log.exception("start failed")
            raise CliError(f"cannot start: {type(exc).__name__}: {exc}") from None
        await daemon.run()
    except DaemonCrashed as exc:
        notifier.stopping(f"crashed: {exc}")
        log.error("daemon crashed", error=str(exc))
        return 1
    finally:
        for sig in signals:
            loop.remove_signal_handler(sig)
        notifier.stopping()
        notifier.close()
    return 0
