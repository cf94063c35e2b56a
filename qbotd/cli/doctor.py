"""``qbotd doctor``: is everything a run needs on this robot?  One table (or ``--json``).

Each check says ok / warn / fail / skip, what it found and, when it is not ok, how to fix it.  The
exit code is 0 only when no *required* check failed (a check is required when the configured run
needs it: the serial port and firmware for the ``qbot2`` driver, the Kinect for
``camera.kind = "kinect"``, keys and peers' clocks for ``--fleet``).

Checks: config file valid; fleet file valid; serial device present and readable/writable by the
service user (by the file's owner, group and mode against that user's groups, so it is right when
run as root too); the Kobuki firmware answering (a running daemon on the robot's socket is asked
instead, since it holds the port exclusively); the Kinect on USB; the robot's CURVE keys present
with safe permissions; the clock offset against each peer (a peer's published state stamps,
against this machine's wall clock); disk space for recordings; the systemd unit (and, for the
Kobuki, the udev rule) installed.
"""

from __future__ import annotations

import argparse
import asyncio
import grp
import math
import os
import pwd
import shutil
import stat
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from qbotd.cli.common import add_config_options, print_json

Status = Literal["ok", "warn", "fail", "skip"]
KINECT_USB = ("045e", "02ae")
"""USB vendor/product of the Kinect v1's camera device (Xbox NUI Camera)."""
MAX_CLOCK_OFFSET_S = 0.05
"""Peers' clocks must agree better than this: the fleet fuses sightings by their stamps (docs/fleet.md)."""


@dataclass(frozen=True, slots=True)
class Check:
    name: str
    status: Status
    detail: str
    fix: str = ""
    required: bool = True

    @property
    def blocking(self) -> bool:
        return self.required and self.status == "fail"


def register(sub: Any) -> None:
    p = sub.add_parser("doctor", help="check this robot's setup before a run (serial, firmware, Kinect, config, keys, clock, disk, systemd)")
    add_config_options(p)
    p.add_argument("--fleet", type=Path, default=None, metavar="FILE", help="fleet.toml: also check the keys and the peers' clocks")
    p.add_argument("--robot-id", help="override robot.id")
    p.add_argument("--service-user", default="", metavar="USER", help="the account the daemon runs as (default: qbotd if it exists, else you)")
    p.add_argument("--record-dir", type=Path, default=None, metavar="DIR", help="where recordings go (default: /var/lib/qbotd, else the current directory)")
    p.add_argument("--min-free-gb", type=float, default=1.0, metavar="GB", help="free space recordings need (default 1 GB)")
    p.add_argument("--systemd-dir", type=Path, default=Path("/etc/systemd/system"), metavar="DIR", help=argparse.SUPPRESS)
    p.add_argument("--udev-dir", type=Path, default=Path("/etc/udev/rules.d"), metavar="DIR", help=argparse.SUPPRESS)
    p.add_argument("--sysfs-usb", type=Path, default=Path("/sys/bus/usb/devices"), metavar="DIR", help=argparse.SUPPRESS)
    p.add_argument("--socket", metavar="PATH", help="the daemon's control socket (default from the robot config)")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="how long the firmware and the peers get to answer (default 2 s)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=doctor_command)


# -- the checks -------------------------------------------------------------------------------


def check_config(args: argparse.Namespace) -> tuple[Check, Any]:
    from qbotd.core.errors import ConfigError
    from qbotd.core.toml import parse_override
    from qbotd.config.robot import default_robot_config_path, load_robot_config

    path = args.config or default_robot_config_path()
    try:
        overrides = [parse_override(t) for t in args.overrides]
        if args.robot_id:
            overrides.append(("robot.id", args.robot_id))
        config = load_robot_config(path, overrides)
    except ConfigError as exc:
        return Check("config", "fail", str(exc), f"fix {path} (qbotd config show --config {path} checks it)"), None
    return Check("config", "ok", f"{path}: robot {config.robot.id}, driver {config.robot.driver}, camera {config.camera.kind}"), config


def check_fleet(args: argparse.Namespace) -> tuple[Check, Any]:
    from qbotd.config.fleet import load_fleet_config
    from qbotd.core.errors import ConfigError

    if args.fleet is None:
        return Check("fleet file", "skip", "no --fleet: a single robot", required=False), None
    try:
        fleet = load_fleet_config(args.fleet)
    except ConfigError as exc:
        return Check("fleet file", "fail", str(exc), f"fix {args.fleet}"), None
    return Check("fleet file", "ok", f"{args.fleet}: {len(fleet.robots)} robots, security {fleet.mesh.security}"), fleet


def service_user(name: str) -> pwd.struct_passwd:
    if name:
        return pwd.getpwnam(name)
    try:
        return pwd.getpwnam("qbotd")
    except KeyError:
        return pwd.getpwuid(os.getuid())


def user_groups(user: pwd.struct_passwd) -> set[int]:
    return {user.pw_gid, *(g.gr_gid for g in grp.getgrall() if user.pw_name in g.gr_mem)}


def may_access(st: os.stat_result, user: pwd.struct_passwd, want: int) -> bool:
    """Whether ``user`` has ``want`` (4 read, 2 write, 6 both) on a file with ``st``, by mode bits."""
    if user.pw_uid == 0:
        return True
    if st.st_uid == user.pw_uid:
        bits = (st.st_mode >> 6) & 7
    elif st.st_gid in user_groups(user):
        bits = (st.st_mode >> 3) & 7
    else:
        bits = st.st_mode & 7
    return bits & want == want


def serial_device(config: Any) -> str:
    from qbotd.drivers.qbot2.driver import QBot2Settings

    device: str = config.driver_settings("qbot2", QBot2Settings).device
    if device:
        return device
    if Path("/dev/kobuki").exists():
        return "/dev/kobuki"
    found = sorted(str(p) for p in Path("/dev").glob("ttyUSB*"))
    return found[0] if found else "/dev/kobuki"


def check_serial(config: Any, user: pwd.struct_passwd) -> Check:
    if config.robot.driver != "qbot2":
        return Check("serial device", "skip", f"driver {config.robot.driver}: no serial port", required=False)
    device = serial_device(config)
    hint_rule = "install the udev rule (docs/hardware.md: 60-kobuki.rules names it /dev/kobuki, group dialout, mode 0660)"
    try:
        st = os.stat(device)
    except FileNotFoundError:
        return Check("serial device", "fail", f"{device}: not present", f"plug in the Kobuki's USB cable and switch it on; {hint_rule}")
    except PermissionError:
        return Check("serial device", "fail", f"{device}: cannot be inspected", hint_rule)
    if not stat.S_ISCHR(st.st_mode):
        return Check("serial device", "fail", f"{device}: not a character device", "set qbot2.device to the Kobuki's tty")
    owner = _name(pwd.getpwuid, st.st_uid)
    group = _name(grp.getgrgid, st.st_gid)
    where = f"{device} ({owner}:{group} {stat.filemode(st.st_mode)})"
    if not may_access(st, user, 6):
        return Check(
            "serial device", "fail", f"{where}: not readable and writable by {user.pw_name}",
            f"add {user.pw_name} to group {group} (usermod -aG {group} {user.pw_name}) or {hint_rule}",
        )
    return Check("serial device", "ok", f"{where}: read/write for {user.pw_name}")


def _name(lookup: Callable[[int], Any], ident: int) -> str:
    try:
        return str(lookup(ident)[0])
    except KeyError:
        return str(ident)


def check_firmware(config: Any, args: argparse.Namespace, serial: Check) -> Check:
    if config.robot.driver != "qbot2":
        return Check("kobuki firmware", "skip", f"driver {config.robot.driver}", required=False)
    socket_path = Path(args.socket) if args.socket else config.socket_path()
    running = _daemon_base(socket_path)
    if running is not None:
        fw = running.get("firmware_version") or "?"
        link = running.get("link", "?")
        status: Status = "ok" if link == "up" else "fail"
        return Check("kobuki firmware", status, f"via the running daemon ({socket_path}): firmware {fw}, link {link}",
                     "" if status == "ok" else "check the cable and the power switch; qbotd status shows the link")
    if serial.status == "fail":
        return Check("kobuki firmware", "fail", "not tried: the serial device check failed", serial.fix)
    return asyncio.run(_ask_firmware(serial_device(config), config, args.timeout))


def _daemon_base(socket_path: Path) -> dict[str, Any] | None:
    from qbotd.daemon.control_socket import DaemonNotRunning, request

    try:
        reply = request(socket_path, {"cmd": "status"})
    except (DaemonNotRunning, OSError, ValueError):
        return None
    base = reply.get("result", {}).get("base") if reply.get("ok") else None
    return base if isinstance(base, dict) else {}


async def _ask_firmware(device: str, config: Any, timeout_s: float) -> Check:
    from qbotd.drivers.qbot2.base import KobukiBase

    base = KobukiBase(device, config.limits, startup_timeout_s=timeout_s)
    try:
        await base.start()
    except Exception as exc:  # noqa: BLE001 - every failure here is the finding
        return Check("kobuki firmware", "fail", str(exc), "switch the base on; check the cable; nothing else may hold the port (qbotd run?)")
    try:
        deadline = asyncio.get_running_loop().time() + timeout_s + 1.0
        while not base.info().get("firmware_version") and asyncio.get_running_loop().time() < deadline:
            await asyncio.sleep(0.05)
        info = base.info()
    finally:
        await base.close()
    fw, hw = info.get("firmware_version") or "", info.get("hardware_version") or ""
    if not fw:
        return Check("kobuki firmware", "warn", f"{device}: feedback streams but no version answer", "update the Kobuki firmware (kobuki_ftdi tools)")
    return Check("kobuki firmware", "ok", f"{device}: firmware {fw}, hardware {hw}, unique id {info.get('unique_id') or '?'}")


def check_kinect(config: Any, sysfs: Path) -> Check:
    if config.camera.kind != "kinect":
        return Check("kinect", "skip", f"camera.kind = {config.camera.kind}", required=False)
    found = []
    for dev in sorted(sysfs.glob("*")):
        try:
            ids = ((dev / "idVendor").read_text().strip(), (dev / "idProduct").read_text().strip())
        except OSError:
            continue
        if ids == KINECT_USB:
            found.append(dev.name)
    if not found:
        return Check("kinect", "fail", "no Kinect camera (USB 045e:02ae) on the bus",
                     "plug in the Kinect's USB and its 12 V supply; or run with --camera none")
    try:
        import freenect  # noqa: F401
    except ImportError:
        return Check("kinect", "fail", f"Kinect on USB {', '.join(found)}, but no libfreenect binding",
                     "apt-get install libfreenect-dev libusb-1.0-0-dev; pip install 'qbotd[kinect]'")
    return Check("kinect", "ok", f"Kinect camera on USB {', '.join(found)}, binding importable")


def check_keys(config: Any, fleet: Any, args: argparse.Namespace, user: pwd.struct_passwd) -> Check:
    if fleet is None:
        return Check("keys", "skip", "no fleet", required=False)
    if fleet.mesh.security != "curve":
        return Check("keys", "warn", "mesh.security = plain: anyone on the network can command the fleet",
                     "qbotd keys generate and mesh.security = curve", required=False)
    from qbotd.mesh.keys import resolve_keys_dir

    keys_dir = resolve_keys_dir(args.fleet, fleet)
    rid = config.robot.id
    secret = keys_dir / f"{rid}.key_secret"
    if not secret.is_file():
        return Check("keys", "fail", f"{secret}: missing", f"qbotd keys generate --fleet {args.fleet} (or copy this robot's pair into {keys_dir})")
    st = secret.stat()
    if st.st_mode & 0o077:
        return Check("keys", "fail", f"{secret}: mode {stat.filemode(st.st_mode)} lets others read the secret key", f"chmod 600 {secret}")
    if not may_access(st, user, 4):
        return Check("keys", "fail", f"{secret}: not readable by {user.pw_name}", f"chown {user.pw_name} {secret}")
    missing = [m.id for m in fleet.robots if m.id != rid and not m.public_key and not (keys_dir / f"{m.id}.key").is_file()]
    if missing:
        return Check("keys", "fail", f"no public key for {', '.join(missing)} in {keys_dir}", f"copy their <id>.key files into {keys_dir}")
    return Check("keys", "ok", f"{secret} (0600) and {len(fleet.robots) - 1} peers' public keys")


def check_clock(config: Any, fleet: Any, args: argparse.Namespace) -> Check:
    if fleet is None:
        return Check("clock", "skip", "no fleet", required=False)
    if config.robot.driver != "qbot2":
        return Check("clock", "skip", "fake driver: the fleet clock is the simulated world's", required=False)
    offsets = asyncio.run(peer_clock_offsets(config, fleet, args.fleet, args.timeout))
    if not offsets:
        return Check("clock", "warn", f"no peer answered within {args.timeout:g} s", "start the peers, then run doctor again", required=False)
    worst = max(offsets.items(), key=lambda kv: abs(kv[1]))
    text = ", ".join(f"{peer} {off * 1000:+.1f} ms" for peer, off in sorted(offsets.items()))
    if abs(worst[1]) > MAX_CLOCK_OFFSET_S:
        return Check("clock", "fail", f"offsets against peers: {text}", "run chrony on every robot against one server (docs/fleet.md, Fleet clock)")
    return Check("clock", "ok", f"offsets against peers: {text} (within ±{MAX_CLOCK_OFFSET_S * 1000:.0f} ms)")


async def peer_clock_offsets(config: Any, fleet: Any, fleet_path: Path, timeout_s: float) -> dict[str, float]:
    """Each peer's published state stamp minus this machine's wall clock on arrival, s (the
    first state from each peer; the mesh's own latency, ~1 ms, is included)."""
    import zmq
    import zmq.asyncio

    from qbotd.mesh.keys import load_pair, resolve_keys_dir, trusted_keys
    from qbotd.mesh.schema import Inbox, State

    ctx = zmq.asyncio.Context()
    inbox = Inbox(config.robot.id, fleet.mesh.max_message_bytes)
    offsets: dict[str, float] = {}
    socks: list[Any] = []
    try:
        keys_dir = resolve_keys_dir(fleet_path, fleet)
        pair = load_pair(keys_dir, config.robot.id) if fleet.mesh.security == "curve" else None
        public = trusted_keys(fleet, keys_dir) if pair is not None else {}
        for member in fleet.robots:
            if member.id == config.robot.id:
                continue
            sock = ctx.socket(zmq.SUB)
            sock.setsockopt(zmq.LINGER, 0)
            if pair is not None:
                sock.curve_secretkey, sock.curve_publickey = pair.secret, pair.public
                sock.curve_serverkey = public[member.id]
            sock.setsockopt(zmq.SUBSCRIBE, b"")
            sock.connect(member.pub.replace("*", "127.0.0.1"))
            socks.append((member.id, sock))

        async def first(peer: str, sock: Any) -> None:
            while True:
                frames = await sock.recv_multipart()
                arrival = time.time()
                msg = inbox.decode(frames[-1])
                if isinstance(msg, State) and msg.robot_id == peer and math.isfinite(msg.stamp_s):
                    offsets[peer] = msg.stamp_s - arrival
                    return

        tasks = [asyncio.ensure_future(first(peer, sock)) for peer, sock in socks]
        if tasks:
            await asyncio.wait(tasks, timeout=timeout_s)
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    finally:
        for _, sock in socks:
            sock.close(0)
        ctx.term()
    return offsets


def check_disk(args: argparse.Namespace) -> Check:
    target = args.record_dir or (Path("/var/lib/qbotd") if Path("/var/lib/qbotd").is_dir() else Path.cwd())
    probe = target
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    free_gb = shutil.disk_usage(probe).free / 1e9
    detail = f"{target}: {free_gb:.1f} GB free (recordings need {args.min_free_gb:g} GB)"
    if free_gb < args.min_free_gb:
        return Check("disk", "fail", detail, f"free space on {probe} or record elsewhere (--record DIR)")
    if not os.access(probe, os.W_OK):
        return Check("disk", "fail", f"{target}: not writable", "create it writable for the service user (StateDirectory=qbotd does)")
    return Check("disk", "ok", detail)


def check_systemd(config: Any, args: argparse.Namespace) -> Check:
    unit = args.systemd_dir / "qbotd@.service"
    missing = []
    if not unit.is_file() and not Path("/lib/systemd/system/qbotd@.service").is_file():
        missing.append(str(unit))
    if config.robot.driver == "qbot2" and not (args.udev_dir / "60-kobuki.rules").is_file():
        missing.append(str(args.udev_dir / "60-kobuki.rules"))
    if missing:
        return Check("systemd", "warn", f"not installed: {', '.join(missing)}",
                     "README 'On a real robot': copy the unit and rule from <venv>/share/qbotd/systemd, systemctl enable --now qbotd@<id>",
                     required=False)
    return Check("systemd", "ok", f"{unit} installed")


def run_checks(args: argparse.Namespace) -> list[Check]:
    config_check, config = check_config(args)
    fleet_check, fleet = check_fleet(args)
    checks = [config_check, fleet_check]
    if config is None:
        return checks
    try:
        user = service_user(args.service_user)
    except KeyError:
        return [*checks, Check("service user", "fail", f"no user {args.service_user!r}", "systemd-sysusers creates qbotd (systemd/qbotd.sysusers.conf)")]
    serial = check_serial(config, user)
    checks += [
        serial,
        check_firmware(config, args, serial),
        check_kinect(config, args.sysfs_usb),
        check_keys(config, fleet, args, user),
        check_clock(config, fleet, args) if fleet_check.status != "fail" else Check("clock", "skip", "fleet file invalid", required=False),
        check_disk(args),
        check_systemd(config, args),
    ]
    return checks


def format_table(checks: list[Check]) -> str:
    width = max(len(c.name) for c in checks)
    lines = []
    for c in checks:
        mark = {"ok": "ok  ", "warn": "warn", "fail": "FAIL", "skip": "skip"}[c.status]
        lines.append(f"{mark}  {c.name:<{width}}  {c.detail}")
        if c.fix and c.status in ("fail", "warn"):
            lines.append(f"      {'':<{width}}  fix: {c.fix}")
    blocking = [c.name for c in checks if c.blocking]
    lines.append("ready to run" if not blocking else f"not ready: {', '.join(blocking)}")
    return "\n".join(lines)


def doctor_command(args: argparse.Namespace) -> int:
    import sys

    from qbotd.core.logsetup import configure

    configure("doctor", "error", stream=sys.stderr)  # stdout is the table (or the JSON)
    checks = run_checks(args)
    ready = not any(c.blocking for c in checks)
    if args.json:
        print_json({"ready": ready, "checks": [asdict(c) for c in checks]})
    else:
        print(format_table(checks))
    return 0 if ready else 1



