"""Peer liveness: who has spoken recently, who went silent, who came back.

Pure bookkeeping on the caller's clock (seconds): ``heard`` on every accepted state, ``sweep``
periodically.  A peer silent for longer than ``timeout_s`` is *lost*; it rejoins the moment it
speaks again.  Events are returned, not logged, so the caller decides what to report.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from qbotd.mesh.schema import State

PeerEvent = Literal["joined", "rejoined", "lost"]


@dataclass(slots=True)
class Peer:
    """The latest word from one peer and when (local clock) it arrived."""

    robot_id: str
    state: State
    heard_s: float
    alive: bool = True
    lost_count: int = 0


class PeerTable:
    """The liveness table of one robot's mesh node."""

    def __init__(self, timeout_s: float = 1.0) -> None:
        self.timeout_s = timeout_s
        self.peers: dict[str, Peer] = {}

    def heard(self, state: State, now_s: float) -> PeerEvent | None:
        """Record ``state`` received at ``now_s``; returns ``joined``/``rejoined`` on a change."""
        peer = self.peers.get(state.robot_id)
        if peer is None:
            self.peers[state.robot_id] = Peer(state.robot_id, state, now_s)
            return "joined"
        peer.state = state
        peer.heard_s = now_s
        if not peer.alive:
            peer.alive = True
            return "rejoined"
        return None

    def sweep(self, now_s: float) -> list[str]:
        """Mark peers silent for more than ``timeout_s`` as lost; returns the newly lost ids."""
        lost = []
        for peer in self.peers.values():
            if peer.alive and now_s - peer.heard_s > self.timeout_s:
                peer.alive = False
                peer.lost_count += 1
                lost.append(peer.robot_id)
        return lost

    def alive(self, now_s: float) -> list[Peer]:
        """Peers heard within ``timeout_s`` of ``now_s`` (sorted by id)."""
        return sorted(
            (p for p in self.peers.values() if p.alive and now_s - p.heard_s <= self.timeout_s),
            key=lambda p: p.robot_id,
        )

    def snapshot(self, now_s: float) -> list[dict[str, object]]:
        """JSON-able status rows: id, alive, mode, last-seen age, pose."""
        rows: list[dict[str, object]] = []
        for peer in sorted(self.peers.values(), key=lambda p: p.robot_id):
            s = peer.state
            rows.append(
                {
                    "id": peer.robot_id,
                    "alive": peer.alive and now_s - peer.heard_s <= self.timeout_s,
                    "mode": s.mode,
                    "age_s": now_s - peer.heard_s,
                    "pose": {"x_m": s.x_m, "y_m": s.y_m, "theta_rad": s.theta_rad, "frame": s.frame},
                    "seq": s.seq,
                }
            )
        return rows
