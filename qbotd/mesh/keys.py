"""CURVE key handling: one key pair per robot, in ZeroMQ's certificate files.

``<keys_dir>/<id>.key`` holds the public key, ``<id>.key_secret`` both (mode 0600).  A fleet's
trusted public keys are those written in ``fleet.toml`` (``public_key``) or, when that field is
empty, read from ``<keys_dir>/<id>.key`` — the directory is the distribution channel, so
``qbotd keys generate`` followed by copying the public files is the whole workflow.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from qbotd.config.fleet import FleetConfig
from qbotd.core.errors import ConfigError
from qbotd.core.robot import ROBOT_ID_PATTERN


@dataclass(frozen=True, slots=True)
class KeyPair:
    """Z85-encoded CURVE keys (40 ASCII bytes each)."""

    public: bytes
    secret: bytes


def generate(keys_dir: Path, robot_ids: list[str], force: bool = False) -> list[Path]:
    """Write one key pair per robot; refuses to overwrite unless ``force``.  Returns the paths."""
    import zmq.auth

    keys_dir.mkdir(parents=True, exist_ok=True)
    existing = [keys_dir / f"{rid}.key_secret" for rid in robot_ids if (keys_dir / f"{rid}.key_secret").exists()]
    if existing and not force:
        raise ConfigError(f"{existing[0]}: key exists (use --force to replace every key)")
    written: list[Path] = []
    for rid in robot_ids:
        public, secret = zmq.auth.create_certificates(str(keys_dir), rid)
        os.chmod(secret, 0o600)
        written += [Path(public), Path(secret)]
    return written


def _load(path: Path) -> tuple[bytes, bytes | None]:
    import zmq.auth

    try:
        return zmq.auth.load_certificate(str(path))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read CURVE key ({exc})") from None


def load_pair(keys_dir: Path, robot_id: str) -> KeyPair:
    """This robot's own key pair (its ``.key_secret`` file)."""
    public, secret = _load(keys_dir / f"{robot_id}.key_secret")
    if secret is None:
        raise ConfigError(f"{keys_dir / (robot_id + '.key_secret')}: no secret key in file")
    return KeyPair(public, secret)


def fleet_public_keys(fleet: FleetConfig, keys_dir: Path) -> dict[str, bytes]:
    """Robot id → Z85 public key for every fleet member (config first, then the key files)."""
    keys: dict[str, bytes] = {}
    for member in fleet.robots:
        if member.public_key:
            keys[member.id] = member.public_key.encode("ascii")
        else:
            keys[member.id] = _load(keys_dir / f"{member.id}.key")[0]
    return keys


_ROBOT_ID = re.compile(ROBOT_ID_PATTERN)


def trusted_keys(fleet: FleetConfig, keys_dir: Path) -> dict[str, bytes]:
    """Every key this node admits: the members' (:func:`fleet_public_keys`) and, with discovery on,
    every other ``<id>.key`` in ``keys_dir`` — robots not listed in ``[[robots]]`` that discovery may
    find.  Refuses one key under two ids (the key → id map of the ROUTER/SUB sender checks)."""
    keys = fleet_public_keys(fleet, keys_dir)
    if fleet.discovery.enabled and keys_dir.is_dir():
        for path in sorted(keys_dir.glob("*.key")):
            if path.stem not in keys and _ROBOT_ID.match(path.stem):
                keys[path.stem] = _load(path)[0]
    owners: dict[bytes, str] = {}
    for rid, key in keys.items():
        if key in owners:
            raise ConfigError(f"{keys_dir}: robots {owners[key]!r} and {rid!r} have the same public key")
        owners[key] = rid
    return keys


def resolve_keys_dir(fleet_path: Path | None, fleet: FleetConfig) -> Path:
    """``mesh.keys_dir`` relative to the fleet file's directory (absolute paths kept)."""
    path = Path(fleet.mesh.keys_dir)
    if path.is_absolute() or fleet_path is None:
        return path
    return fleet_path.parent / path
