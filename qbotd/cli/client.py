"""Client commands that talk to a running daemon over its control socket.

``qbotd status [--json]``, ``qbotd mode detect|follow|recalibrate|manual|stop`` and
``qbotd drive --linear M_S --angular RAD_S [--duration S]``.  The socket is ``--socket PATH`` or
the robot config's ``socket_path()`` (``--config``/``--set``/``--robot-id`` pick the robot).  A
daemon that is not running is one clear line and exit 1.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

from qbotd.cli.common import (
    CliError,
    add_config_options,
    finite_float,
    positive_float,
    print_json,
    robot_config_from_args,
)

MODE_CHOICES = ["detect", "follow", "recalibrate", "manual", "stop"]
REFRESH_S = 0.2
"""``drive --duration`` re-sends the command this often (well inside the 0.5 s expiry)."""


def _add_common(p: argparse.ArgumentParser) -> None:
    add_config_options(p)
    p.add_argument("--socket", metavar="PATH", help="the daemon's control socket (default from the robot config)")
    p.add_argument("--robot-id", help="which robot's default socket to use")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def register(sub: Any) -> None:
    p = sub.add_parser("status", help="show a running daemon's mode, pose, target, loop and safety")
    _add_common(p)
    p.set_defaults(handler=status_command)

    p = sub.add_parser("mode", help="switch a running daemon's mode")
    p.add_argument("mode", help=f"one of {', '.join(MODE_CHOICES)} (or a mode an extension added)")
    _add_common(p)
    p.set_defaults(handler=mode_command)

    p = sub.add_parser("drive", help="drive a daemon in manual mode (commands expire after 0.5 s)")
    p.add_argument("--linear", type=finite_float, required=True, metavar="M_S", help="forward speed, m/s")
    p.add_argument("--angular", type=finite_float, default=0.0, metavar="RAD_S", help="yaw rate, rad/s (CCW > 0)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S", help="keep driving this long, then stop")
    _add_common(p)
    p.set_defaults(handler=drive_command)


def socket_path(args: argparse.Namespace) -> Path:
    if args.socket:
        return Path(args.socket)
    extra = [("robot.id", args.robot_id)] if args.robot_id else []
    return robot_config_from_args(args, extra).socket_path()


def call(path: Path, payload: dict[str, Any]) -> dict[str, Any]:
    """Send one request to the daemon on ``path``; raise ``CliError`` on no daemon or an error reply."""
    from qbotd.daemon.control_socket import request

    reply = request(path, payload)  # DaemonNotRunning: one line, exit 1
    if not reply.get("ok"):
        raise CliError(str(reply.get("error", "the daemon refused the request")))
    result: dict[str, Any] = reply.get("result", {})
    return result


def _num(value: Any, fmt: str = ".2f", unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:{fmt}}{unit}"


def format_status(s: dict[str, Any]) -> str:
    lines = [f"{s['robot_id']}  mode {s['mode']} for {_num(s['mode_since_s'], '.1f', ' s')} ({s.get('mode_cause', '')})"]
    if s.get("fault"):
        lines.append(f"  fault:   {s['fault']}")
    pose = s.get("pose")
    if pose:
        lines.append(
            f"  pose:    x {_num(pose['x_m'], '.2f')} m  y {_num(pose['y_m'], '.2f')} m  "
            f"θ {_num(math.degrees(pose['theta_rad']), '.1f')}°  ({s.get('pose_frame')})"
        )
    t = s.get("target")
    if t and t.get("detected"):
        lines.append(
            f"  target:  bearing {_num(math.degrees(t['bearing_rad']) if t['bearing_rad'] is not None else None, '.1f')}°  "
            f"range {_num(t['range_m'], '.2f', ' m')}  confidence {_num(t['confidence'], '.2f')}"
        )
    else:
        reason = t.get("reason", "") if t else "no frame processed yet"
        lines.append(f"  target:  not seen ({reason}); last seen {_num(s.get('last_seen_age_s'), '.1f', ' s ago')}")
    lp = s["loop"]
    lines.append(
        f"  loop:    {_num(lp['measured_rate_hz'], '.1f')}/{_num(lp['rate_hz'], '.0f')} Hz  "
        f"deadline misses {lp['deadline_misses']}  latency p99 {_num(lp['latency_ms_p99'], '.2f', ' ms')}  "
        f"jitter p99 {_num(lp['jitter_ms_p99'], '.2f', ' ms')}"
    )
    cam = s["camera"]
    lines.append(
        f"  camera:  {cam['kind']}  frames {cam['frames']}  dropped {cam['dropped_frames']}  "
        f"bad {cam['frame_errors']}  {'STALLED' if cam['stalled'] else 'ok'}"
    )
    base = s.get("base") or {}
    if base:
        link = f"  link {base['link']}" if "link" in base else ""
        losses = f"  losses {base['link_losses']}" if "link_losses" in base else ""
        lines.append(f"  base:    {base.get('model', '?')}{link}{losses}")
    b = s.get("battery")
    lines.append(f"  battery: {_num(b['voltage_v'], '.1f', ' V')} {_num(b['percent'], '.0f', ' %')}" if b else "  battery: -")
    safety = s["safety"]
    lines.append(f"  safety:  {', '.join(safety['active']) if safety['triggered'] else 'clear'}")
    peers = s.get("peers") or []
    lines.append(f"  peers:   {len(peers)}")
    return "\n".join(lines)


def status_command(args: argparse.Namespace) -> int:
    status = call(socket_path(args), {"cmd": "status"})
    if args.json:
        print_json(status)
    else:
        print(format_status(status))
    return 0


def mode_command(args: argparse.Namespace) -> int:
    result = call(socket_path(args), {"cmd": "mode", "mode": args.mode})
    if args.json:
        print_json(result)
    else:
        print(f"mode {result['mode']} requested (was {result['previous']})")
    return 0


def drive_command(args: argparse.Namespace) -> int:
    path = socket_path(args)  # once: the refresh loop must not re-read robot.toml every 0.2 s
    payload = {"cmd": "drive", "linear_mps": args.linear, "angular_radps": args.angular}
    result = call(path, payload)
    sent = 1
    if args.duration is not None:
        end = time.monotonic() + args.duration
        try:
            while True:
                remaining = end - time.monotonic()
                if remaining <= 0:
                    break
                time.sleep(min(REFRESH_S, remaining))
                result = call(path, payload)
                sent += 1
        finally:
            # Do not leave it to the expiry: stop as soon as the duration is over (or on Ctrl-C).
            try:
                call(path, {"cmd": "drive", "linear_mps": 0.0, "angular_radps": 0.0})
            except CliError:
                pass
    result = {**result, "commands_sent": sent}
    if args.json:
        print_json(result)
    else:
        note = " (limited)" if result.get("limited") else ""
        print(f"driving {result['linear_mps']:.3f} m/s, {result['angular_radps']:.3f} rad/s{note}; {sent} command(s) sent")
    return 0
