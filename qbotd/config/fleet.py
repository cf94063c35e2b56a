"""The ``fleet.toml`` schema: who is in the fleet, where they listen, how they coordinate."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from qbotd.behaviors.barrier import SafetyParams
from qbotd.config.loader import ConfigError, load_struct
from qbotd.config.robot import DEFAULT_CONFIG_DIR, RobotId, StartPose, _Table

Positive = Annotated[float, msgspec.Meta(gt=0.0)]
Endpoint = Annotated[str, msgspec.Meta(pattern=r"^(tcp|ipc|inproc)://.+$")]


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
    peer_timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=60.0)] = 1.0
    security: Literal["curve", "plain"] = "curve"
    keys_dir: str = "keys"
    """Directory holding ``<id>.key_secret`` and ``<id>.key`` (relative to fleet.toml)."""
    max_message_bytes: Annotated[int, msgspec.Meta(ge=64, le=1_000_000)] = 4096


class FormationSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    shape: Literal["line", "triangle", "circle"] = "circle"
    spacing_m: Annotated[float, msgspec.Meta(gt=0.0, le=10.0)] = 0.8
    gain: Positive = 0.8


class EncircleSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    radius_m: Annotated[float, msgspec.Meta(gt=0.2, le=10.0)] = 1.0
    angular_speed_radps: Annotated[float, msgspec.Meta(ge=-1.0, le=1.0)] = 0.0
    radial_gain: Positive = 1.0
    spacing_gain: Positive = 0.8
    safety_distance_m: Annotated[float, msgspec.Meta(gt=0.0, le=5.0)] = 0.45
    target_clearance_m: Annotated[float, msgspec.Meta(gt=0.0, le=5.0)] = 0.45


class FleetConfig(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    robots: list[Member] = msgspec.field(default_factory=list)
    mesh: MeshSection = msgspec.field(default_factory=MeshSection)
    formation: FormationSection = msgspec.field(default_factory=FormationSection)
    encircle: EncircleSection = msgspec.field(default_factory=EncircleSection)

    def member(self, robot_id: str) -> Member:
        for m in self.robots:
            if m.id == robot_id:
                return m
        raise ConfigError(f"fleet: robot {robot_id!r} is not listed in [[robots]]")

    def check(self, source: str) -> FleetConfig:
        seen: set[str] = set()
        endpoints: set[str] = set()
        for i, m in enumerate(self.robots):
            if m.id in seen:
                raise ConfigError(f"{source}: robots[{i}].id: duplicate robot id {m.id!r}")
            seen.add(m.id)
            for name in ("pub", "router"):
                ep = getattr(m, name)
                if ep in endpoints:
                    raise ConfigError(f"{source}: robots[{i}].{name}: endpoint {ep} used twice")
                endpoints.add(ep)
            if self.mesh.security == "curve" and m.public_key and len(m.public_key) != 40:
                raise ConfigError(
                    f"{source}: robots[{i}].public_key: expected a 40-character Z85 key, "
                    f"got {len(m.public_key)} characters"
                )
        # Ring neighbours' chord must hold the barrier's pair distance: the safety distance plus
        # both robots' point-ahead offsets and a margin (behaviors/barrier.py, docs/fleet.md).
        needed_m = SafetyParams(safety_distance_m=self.encircle.safety_distance_m).pair_distance_m
        chord_m = self.encircle.radius_m * 2 * math.sin(math.pi / max(len(self.robots), 2))
        if len(self.robots) > 1 and chord_m < needed_m:
            raise ConfigError(
                f"{source}: encircle.radius_m: {self.encircle.radius_m} m is too small for "
                f"{len(self.robots)} robots: neighbours would be {chord_m:.2f} m apart, "
                f"need {needed_m:.2f} m (safety distance + point-ahead offsets + margin)"
            )
        return self


def load_fleet_config(
    path: Path | str | None = None, overrides: Iterable[tuple[str, Any]] = ()
) -> FleetConfig:
    path = Path(path) if path is not None else DEFAULT_CONFIG_DIR / "fleet.toml"
    return load_struct(path, FleetConfig, overrides).check(str(path))
