"""The ``fleet.toml`` schema: who is in the fleet, where they listen, how they coordinate."""

from __future__ import annotations

import ipaddress
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from qbotd.behaviors.barrier import SafetyParams
from qbotd.behaviors.settings import EncircleSection, FormationSection
from qbotd.config.robot import RobotConfig, StartPose, _Table
from qbotd.core import defaults
from qbotd.core.errors import ConfigError
from qbotd.core.robot import RobotId
from qbotd.core.toml import load_struct

Positive = Annotated[float, msgspec.Meta(gt=0.0)]
Endpoint = Annotated[str, msgspec.Meta(pattern=r"^(tcp|ipc|inproc)://.+$")]
IPv4 = Annotated[str, msgspec.Meta(pattern=r"^\d{1,3}\.\d{1,3}\.\d{1,3}\.\d{1,3}$")]


def is_wildcard(endpoint: str) -> bool:
    """``tcp://HOST:*``: bind to any free port and announce it by discovery (peers cannot dial it)."""
    return endpoint.startswith("tcp://") and endpoint.endswith(":*")


def tcp_port_problem(endpoint: str, *, allow_any: bool = False) -> str | None:
    """Why the port of a ``tcp://HOST:PORT`` endpoint is unusable, or ``None`` (also for other
    transports and for ``*``).  libzmq takes a port above 65535 modulo 65536 without a word
    (``:99999`` serves on 34463), so it is refused here; ``allow_any`` admits port 0 (any free
    port, reported after binding)."""
    if not endpoint.startswith("tcp://") or is_wildcard(endpoint):
        return None
    _, sep, port = endpoint[len("tcp://"):].rpartition(":")
    if not sep or not port.isdigit():
        return f"{endpoint}: expected tcp://HOST:PORT with a numeric port"
    low = 0 if allow_any else 1
    if not low <= int(port) <= 65535:
        return f"{endpoint}: port {int(port)} is outside {low}–65535"
    return None


class Member(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    id: RobotId
    pub: Endpoint
    """Where this robot's PUB socket binds (its peers connect here)."""
    router: Endpoint
    """Where this robot's ROUTER socket binds for directed messages."""
    public_key: str = ""
    """Z85 CURVE public key (40 characters), or "" when the fleet runs in plain mode."""
    start_pose: StartPose = msgspec.field(default_factory=StartPose)


class MeshSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    rate_hz: Annotated[float, msgspec.Meta(gt=0.0, le=200.0)] = 20.0
    peer_timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=10.0)] = 1.0
    security: Literal["curve", "plain"] = "curve"
    keys_dir: str = "keys"
    """Directory holding ``<id>.key_secret`` and ``<id>.key`` (relative to fleet.toml)."""
    max_message_bytes: Annotated[int, msgspec.Meta(ge=64, le=1_000_000)] = 4096


class DiscoverySection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """UDP beacons that tell the fleet where each robot's PUB and ROUTER listen (docs/mesh-discovery.md).

    ``address`` is a multicast group (224.0.0.0/4: joined on ``interface``) or a broadcast address
    (e.g. 127.255.255.255 on loopback, 192.168.1.255 on a LAN).  Beacons only say where to connect:
    CURVE still authenticates every connection, and only keys the fleet trusts are used.
    """

    enabled: bool = False
    fleet_name: Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_.-]{1,32}$")] = "qbotd"
    """Beacons of another fleet on the same address and port are dropped."""
    address: IPv4 = "239.255.77.77"
    port: Annotated[int, msgspec.Meta(ge=1, le=65535)] = 5690
    interface: IPv4 = "127.0.0.1"
    """Local address of the interface multicast is sent and joined on (0.0.0.0: the default route's)."""
    ttl: Annotated[int, msgspec.Meta(ge=0, le=32)] = 1
    interval_s: Annotated[float, msgspec.Meta(ge=0.05, le=60.0)] = 1.0
    max_beacon_bytes: Annotated[int, msgspec.Meta(ge=128, le=8192)] = 512
    allow_plain: bool = False
    """With ``mesh.security = "plain"`` a beacon makes *any* process a peer: say so explicitly."""


class EstimationSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    joint_odometry: bool = True
    """Estimate every robot's odometry error together with the target (docs/fleet.md, "Estimator")."""
    joint_max_robots: Annotated[int, msgspec.Meta(ge=1, le=64)] = 12
    """The largest fleet estimated jointly (the filter's cost grows with its square); a larger one
    uses the classic filter."""


class FleetConfig(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    robots: list[Member] = msgspec.field(default_factory=list)
    mesh: MeshSection = msgspec.field(default_factory=MeshSection)
    discovery: DiscoverySection = msgspec.field(default_factory=DiscoverySection)
    formation: FormationSection = msgspec.field(default_factory=FormationSection)
    encircle: EncircleSection = msgspec.field(default_factory=EncircleSection)
    estimation: EstimationSection = msgspec.field(default_factory=EstimationSection)

    def member(self, robot_id: str) -> Member:
        for m in self.robots:
            if m.id == robot_id:
                return m
        raise ConfigError(f"fleet: robot {robot_id!r} is not listed in [[robots]]")

    def with_start_pose(self, config: RobotConfig, source: str) -> RobotConfig:
        """``config`` with this robot's ``[[robots]] start_pose`` (``source``: this file's name).

        Hardware has no global localization: the QBot2's odometry starts at ``start_pose`` in the
        fleet's shared frame, and a fleet's poses live in its fleet file.  robot.toml's
        ``[start_pose]`` (or ``--set start_pose.*``) still counts when the fleet entry gives none;
        both given and different is a config error — the robot would not know where it stands.
        A robot the fleet does not list is one too (``member``)."""
        member = self.member(config.robot.id)
        unset = StartPose()
        if member.start_pose == unset or member.start_pose == config.start_pose:
            return config
        if config.start_pose != unset:
            raise ConfigError(
                f"{source}: robots[{self.robots.index(member)}].start_pose: {msgspec.structs.asdict(member.start_pose)} "
                f"differs from the robot config's start_pose {msgspec.structs.asdict(config.start_pose)}; "
                f"give it in one place"
            )
        return msgspec.structs.replace(config, start_pose=member.start_pose)

    def check(self, source: str) -> FleetConfig:
        seen: set[str] = set()
        endpoints: set[str] = set()
        for i, m in enumerate(self.robots):
            if m.id in seen:
                raise ConfigError(f"{source}: robots[{i}].id: duplicate robot id {m.id!r}")
            seen.add(m.id)
            for name in ("pub", "router"):
                ep = getattr(m, name)
                if is_wildcard(ep):
                    if not self.discovery.enabled:
                        raise ConfigError(
                            f"{source}: robots[{i}].{name}: {ep} binds a random port that only "
                            f"discovery can tell peers: set [discovery] enabled = true or give a port"
                        )
                    continue
                problem = tcp_port_problem(ep)
                if problem is not None:
                    raise ConfigError(f"{source}: robots[{i}].{name}: {problem}")
                if ep in endpoints:
                    raise ConfigError(f"{source}: robots[{i}].{name}: endpoint {ep} used twice")
                endpoints.add(ep)
            if self.mesh.security == "curve" and m.public_key and len(m.public_key) != 40:
                raise ConfigError(
                    f"{source}: robots[{i}].public_key: expected a 40-character Z85 key, "
                    f"got {len(m.public_key)} characters"
                )
        for name in ("address", "interface"):
            try:
                ipaddress.IPv4Address(getattr(self.discovery, name))
            except ValueError as exc:
                raise ConfigError(f"{source}: discovery.{name}: {exc}") from None
        if self.discovery.enabled and self.mesh.security == "plain" and not self.discovery.allow_plain:
            raise ConfigError(
                f"{source}: discovery.enabled with mesh.security = \"plain\": any process that sends a "
                f"beacon would become a peer; set discovery.allow_plain = true to accept that"
            )
        return self.check_ring(source, len(self.robots))

    def check_ring(self, source: str, robots: int) -> FleetConfig:
        """Refuse an encirclement ring too small for ``robots``; returns self.

        Ring neighbours' chord must hold the barrier's pair distance: the safety distance plus
        both robots' point-ahead offsets and a margin (behaviors/barrier.py, docs/fleet.md).
        """
        needed_m = SafetyParams(safety_distance_m=self.encircle.safety_distance_m).pair_distance_m
        chord_m = self.encircle.radius_m * 2 * math.sin(math.pi / max(robots, 2))
        if robots > 1 and chord_m < needed_m:
            raise ConfigError(
                f"{source}: encircle.radius_m: {self.encircle.radius_m} m is too small for "
                f"{robots} robots: neighbours would be {chord_m:.2f} m apart, "
                f"need {needed_m:.2f} m (safety distance + point-ahead offsets + margin)"
            )
        return self


def default_fleet_config_path() -> Path:
    """The fleet file used when none is named (``load_fleet_config()``, ``qbotd fleet``, ``qbotd keys``):
    ``$QBOTD_FLEET``, ``/etc/qbotd/fleet.toml`` or the packaged ``fleet.toml``, in that order."""
    return defaults.fleet_config_path()


def load_fleet_config(
    path: Path | str | None = None, overrides: Iterable[tuple[str, Any]] = ()
) -> FleetConfig:
    """Load and validate a fleet config; ``None`` means :func:`default_fleet_config_path`."""
    path = Path(path) if path is not None else default_fleet_config_path()
    return load_struct(path, FleetConfig, overrides).check(str(path))
