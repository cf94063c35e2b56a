"""A seeded model of a bad network between robots: loss (independent or bursty), delay and
jitter, reordering, duplicates, one-way links and partitions in time windows.

Pure and deterministic: :meth:`NetworkModel.deliveries` says, for one message from ``sender`` to
``receiver`` sent at ``t_s``, after which delays it arrives (``()`` = lost; two delays = a
duplicate).  Every directed link has its own random stream, seeded from the run's seed and the
two robot ids, so a link's fate does not depend on how many messages other links carried: the
same seed gives the same run in the fast simulator (which calls it per receiver), in the daemon
engine and between real daemon processes (where :class:`~qbotd.mesh.node.MeshNode` calls it on
every received state, before decoding).

Loss:

- ``burst_s == 0``: each message is lost with probability ``loss``, independently.
- ``burst_s > 0``: a two-state Gilbert–Elliott channel in continuous time per link.  In the bad
  state every message is lost, in the good state none; the bad state lasts an exponential time of
  mean ``burst_s`` and the good one of mean ``burst_s·(1 − loss)/loss``, so the channel is bad a
  fraction ``loss`` of the time (the long-run loss rate) and losses come in bursts of mean
  ``burst_s``.  WiFi in a lab loses in such bursts (interference, roaming), which is what makes a
  peer go silent for seconds rather than for one message.

Delay: ``delay_s`` plus a uniform jitter in ``[−jitter_s, +jitter_s]`` (never below zero), drawn
per message: with a jitter larger than the publishing period, messages overtake each other —
the receiver's inbox then drops the older ones as out of order, as it does on a real network.
``reorder`` adds an extra ``reorder_s`` to that fraction of messages (explicit reordering);
``duplicate`` delivers that fraction twice (the copy ``dup_gap_s`` later).

Partitions (:class:`Partition`): a robot cut off from every other robot (both directions)
between two times.  One-way links: a :class:`LinkRule` for ``sender>receiver`` overrides the
default impairment for that direction only (``loss=1`` makes a link one-way).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from qbotd.core.errors import QbotdError


class ImpairmentError(QbotdError, ValueError):
    """An impairment spec that cannot be parsed or is out of range (exit 2: bad input)."""

    exit_code = 2


@dataclass(frozen=True, slots=True)
class Impairment:
    """How one directed link behaves (SI units; probabilities in [0, 1])."""

    loss: float = 0.0
    burst_s: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0
    reorder_s: float = 0.1
    duplicate: float = 0.0
    dup_gap_s: float = 0.005

    def __post_init__(self) -> None:
        for name in ("loss", "reorder", "duplicate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ImpairmentError(f"{name}={value:g}: a probability must be in [0, 1]")
        for name in ("burst_s", "delay_s", "jitter_s", "reorder_s", "dup_gap_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 60.0):
                raise ImpairmentError(f"{name}={value:g}: must be in [0, 60] s")

    @property
    def perfect(self) -> bool:
        return self.loss == 0.0 and self.delay_s == 0.0 and self.jitter_s == 0.0 and self.reorder == 0.0 and self.duplicate == 0.0


@dataclass(frozen=True, slots=True)
class Partition:
    """``robot`` hears nobody and nobody hears it in ``[start_s, end_s)``."""

    robot: str
    start_s: float
    end_s: float = math.inf

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s


@dataclass(frozen=True, slots=True)
class LinkRule:
    """The impairment of messages from ``sender`` to ``receiver`` (one direction)."""

    sender: str
    receiver: str
    impairment: Impairment


_KEYS = {f for f in Impairment.__dataclass_fields__}


def parse_impairment(text: str, base: Impairment = Impairment()) -> Impairment:
    """``loss=0.2,burst_s=1,delay_s=0.1,jitter_s=0.05`` → :class:`Impairment` (keys as the fields)."""
    values: dict[str, float] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq or key not in _KEYS:
            raise ImpairmentError(f"{item!r}: expected KEY=VALUE with KEY one of {', '.join(sorted(_KEYS))}")
        try:
            values[key] = float(raw)
        except ValueError:
            raise ImpairmentError(f"{item!r}: {raw!r} is not a number") from None
    return replace(base, **values)


def parse_partition(text: str) -> Partition:
    """``ROBOT@T1:T2`` (cut off from T1 to T2 s) or ``ROBOT@T1`` (from T1 on)."""
    robot, at, times = text.partition("@")
    start, _, end = times.partition(":")
    try:
        if not robot or not at:
            raise ValueError
        p = Partition(robot, float(start), float(end) if end else math.inf)
    except ValueError:
        raise ImpairmentError(f"expected ROBOT@T1:T2 or ROBOT@T1, got {text!r}") from None
    if not (p.start_s >= 0.0 and p.end_s > p.start_s):
        raise ImpairmentError(f"{text!r}: the window must start at ≥ 0 s and end after it starts")
    return p


def parse_link(text: str) -> LinkRule:
    """``SENDER>RECEIVER:loss=1`` (a one-way link: SENDER's messages never reach RECEIVER)."""
    pair, colon, spec = text.partition(":")
    sender, gt, receiver = pair.partition(">")
    if not (gt and colon and sender and receiver):
        raise ImpairmentError(f"expected SENDER>RECEIVER:KEY=VALUE,…, got {text!r}")
    return LinkRule(sender.strip(), receiver.strip(), parse_impairment(spec))


def _link_seed(seed: int, sender: str, receiver: str) -> list[int]:
    return [seed, zlib.crc32(sender.encode()), zlib.crc32(receiver.encode()), 0x1E7]


@dataclass(slots=True)
class _Link:
    impairment: Impairment
    rng: np.random.Generator
    bad: bool = False
    switch_s: float = -1.0
    """When the Gilbert–Elliott state next changes (< 0: not started)."""
    sent: int = 0
    lost: int = 0
    buffer: list[float] = field(default_factory=list)
    """Uniforms drawn 64 at a time (a Generator call costs far more than a draw)."""

    def uniform(self) -> float:
        if not self.buffer:
            self.buffer = self.rng.random(64).tolist()[::-1]
        return self.buffer.pop()

    def _holding_s(self) -> float:
        imp = self.impairment
        mean = imp.burst_s if self.bad else imp.burst_s * (1.0 - imp.loss) / max(imp.loss, 1e-12)
        return -mean * math.log(1.0 - self.uniform())

    def lost_at(self, t_s: float) -> bool:
        imp = self.impairment
        if imp.loss <= 0.0:
            return False
        if imp.loss >= 1.0:
            return True
        if imp.burst_s <= 0.0:
            return self.uniform() < imp.loss
        if self.switch_s < 0.0:  # start in the stationary distribution
            self.bad = self.uniform() < imp.loss
            self.switch_s = t_s + self._holding_s()
        while t_s >= self.switch_s:
            self.bad = not self.bad
            self.switch_s += self._holding_s()
        return self.bad


class NetworkModel:
    """The fleet's network: a default :class:`Impairment`, per-link rules, partitions; seeded."""

    def __init__(
        self,
        default: Impairment = Impairment(),
        *,
        links: Iterable[LinkRule] = (),
        partitions: Iterable[Partition] = (),
        seed: int = 0,
    ) -> None:
        self.default = default
        self.rules = {(r.sender, r.receiver): r.impairment for r in links}
        self.partitions = tuple(partitions)
        self.seed = seed
        self._links: dict[tuple[str, str], _Link] = {}

    @property
    def perfect(self) -> bool:
        """No impairment at all (callers keep their unimpaired fast path)."""
        return self.default.perfect and not self.rules and not self.partitions

    def cut(self, sender: str, receiver: str, t_s: float) -> bool:
        """Whether a partition separates the two robots at ``t_s``."""
        return any(p.active(t_s) and p.robot in (sender, receiver) for p in self.partitions)

    def _link(self, sender: str, receiver: str) -> _Link:
        link = self._links.get((sender, receiver))
        if link is None:
            imp = self.rules.get((sender, receiver), self.default)
            link = _Link(imp, np.random.default_rng(_link_seed(self.seed, sender, receiver)))
            self._links[(sender, receiver)] = link
        return link

    def deliveries(self, sender: str, receiver: str, t_s: float) -> tuple[float, ...]:
        """The delays (s) after which a message sent at ``t_s`` arrives; ``()`` = lost."""
        link = self._link(sender, receiver)
        link.sent += 1
        if self.cut(sender, receiver, t_s) or link.lost_at(t_s):
            link.lost += 1
            return ()
        imp = link.impairment
        delay = imp.delay_s
        if imp.jitter_s > 0.0:
            delay = max(0.0, delay + imp.jitter_s * (2.0 * link.uniform() - 1.0))
        if imp.reorder > 0.0 and link.uniform() < imp.reorder:
            delay += imp.reorder_s
        if imp.duplicate > 0.0 and link.uniform() < imp.duplicate:
            return (delay, delay + imp.dup_gap_s)
        return (delay,)

    def counters(self) -> dict[str, int]:
        """Messages offered to and lost on every link so far."""
        return {
            "sent": sum(link.sent for link in self._links.values()),
            "lost": sum(link.lost for link in self._links.values()),
        }
