"""One robot's mesh node: PUB/SUB state broadcast, ROUTER/DEALER directed messages, CURVE auth.

Sockets (one ``zmq.asyncio.Context`` per node unless one is passed in; used only from the loop):

- PUB binds at this robot's ``pub`` endpoint and sends ``[b"s", State]`` at ``mesh.rate_hz``
  (latest value, idempotent: a slow joiner simply gets the next one).
- SUB connects to every peer's ``pub`` endpoint listed in ``fleet.toml`` and to those that
  discovery (:mod:`qbotd.mesh.discovery`, ``[discovery] enabled``) announces; an endpoint written
  ``tcp://HOST:*`` binds any free port, and discovery tells the peers which.
- ROUTER binds at ``router`` and answers :class:`Command` with :class:`Ack`; DEALERs to peers are
  made on demand by :meth:`MeshNode.send_command`.

Security (``mesh.security = "curve"``): PUB and ROUTER are CURVE servers with this robot's secret
key; a ZAP handler (``AsyncioAuthenticator``) admits only the fleet's public keys, so a process
without a fleet key can neither listen nor command.  SUB and DEALER are CURVE clients that know
each peer's public key, so they only accept a publisher holding that peer's secret key.  A
command's claimed sender must match the key it was authenticated with (ZAP ``User-Id`` on the
ROUTER).  A SUB socket is a CURVE *client* and gets no ``User-Id`` (libzmq sets it only on the
server side, from the ZAP reply), so in CURVE mode there is one SUB socket per peer endpoint: its
handshake proved the publisher holds that peer's key, and a state on it claiming another robot's
id is dropped (``impersonation``).  ``"plain"`` disables all of this (one shared SUB socket,
nothing to check against) and must be chosen explicitly in the config.

Nothing received can raise out of the node: every frame goes through :class:`Inbox`, which drops
and counts.  ``stop`` closes every socket with linger 0, then terminates an owned context.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zmq
import zmq.asyncio

from qbotd.config.fleet import FleetConfig, is_wildcard
from qbotd.core.errors import ConfigError
from qbotd.core.geometry import wrap_angle
from qbotd.core.logsetup import get_logger
from qbotd.mesh import keys as keyfiles
from qbotd.mesh.beacon import BEACON_VERSION, Beacon, BeaconFilter, Sighting
from qbotd.mesh.discovery import Discovery
from qbotd.mesh.peers import PeerTable
from qbotd.mesh.schema import (
    SHORT_MAX,
    STATE_TOPIC,
    VERSION,
    Ack,
    Command,
    Frame,
    Inbox,
    State,
    TargetReport,
    encode,
)

ZAP_DOMAIN = "qbotd"
HARD_MAX_BYTES = 1 << 16
"""ZMQ_MAXMSGSIZE: beyond this libzmq drops the connection; below it the inbox counts."""
MAX_LINKS_PER_PEER = 3
"""SUB sockets kept per peer while its endpoint moves (see ``_SubLink``)."""
REDIAL_MAX_S = 5.0
"""Longest wait between two re-dials of a silent peer (the first comes after ``peer_timeout_s``)."""


@dataclass(frozen=True, slots=True)
class LocalState:
    """What this robot reports about itself; the node adds id, boot, seq and version."""

    stamp_s: float
    x_m: float
    y_m: float
    theta_rad: float
    linear_mps: float = 0.0
    angular_radps: float = 0.0
    mode: str = "stopped"
    point_ahead_m: float = 0.0
    frame: Frame = "world"
    target: TargetReport | None = None
    estimate: TargetReport | None = None


StateProvider = Callable[[], LocalState | None]
StateListener = Callable[[State, float], None]
CommandHandler = Callable[[Command], Awaitable[Ack] | Ack]


@dataclass(slots=True)
class MeshStats:
    """Counters for status and telemetry."""

    published: int = 0
    received: int = 0
    commands: int = 0
    redials: int = 0
    """Times a silent peer's endpoint was disconnected and dialled again (see ``_redial_silent``)."""
    events: list[tuple[float, str, str]] = field(default_factory=list)


@dataclass(slots=True, eq=False)
class _SubLink:
    """One SUB socket and the peer every state on it must claim to be (``None``: anyone).

    CURVE mode: one per (peer, endpoint), connected with that peer's key as ``curve_serverkey``.
    When discovery announces a new endpoint for a peer, a new link is opened and the old one is
    kept until it has been silent for ``peer_timeout_s`` — so a forged beacon can add a dead
    link but never cut a live one.  Plain mode: one shared link for every endpoint.
    """

    peer: str | None
    sock: zmq.asyncio.Socket
    endpoints: set[str]
    opened_s: float
    heard_s: float = -math.inf
    raw: zmq.Socket[bytes] | None = None
    """A plain view of ``sock`` while the event loop reads it (see ``MeshNode._attach``)."""
    fd: int = -1
    redial: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Endpoint → (when it was last re-dialled, the wait before the next re-dial), loop clock s."""


class _FleetKeys:
    """ZAP credentials provider: admit exactly the fleet's public keys."""

    def __init__(self, allowed: dict[bytes, str]) -> None:
        self.allowed = allowed

    def callback(self, domain: str, key: bytes) -> bool:
        return domain == ZAP_DOMAIN and key in self.allowed


def _make_authenticator(context: zmq.asyncio.Context, by_key: dict[bytes, str]) -> Any:
    from zmq.auth.asyncio import AsyncioAuthenticator

    class FleetAuthenticator(AsyncioAuthenticator):
        def curve_user_id(self, client_public_key: bytes) -> str:
            from zmq.utils import z85

            return by_key.get(z85.encode(client_public_key), "")

    auth = FleetAuthenticator(context)
    auth.start()
    auth.configure_curve_callback(ZAP_DOMAIN, _FleetKeys(by_key))
    return auth


def make_state(local: LocalState, robot_id: str, boot_id: int, seq: int) -> State:
    """The wire message for ``local`` (the one place a :class:`State` is assembled)."""
    return State(
        VERSION, robot_id, boot_id, seq, local.stamp_s, local.frame, local.x_m, local.y_m,
        wrap_angle(local.theta_rad), local.linear_mps, local.angular_radps, local.point_ahead_m, local.mode[:32],
        local.target, local.estimate,
    )


class MeshNode:
    """The mesh component of one daemon: ``start``, ``run`` (until cancelled), ``stop``."""

    def __init__(
        self,
        robot_id: str,
        fleet: FleetConfig,
        *,
        keys_dir: Path | None = None,
        clock: Callable[[], float] | None = None,
        state: StateProvider | None = None,
        on_command: CommandHandler | None = None,
        context: zmq.asyncio.Context | None = None,
        listen_only: bool = False,
    ) -> None:
        self.robot_id = robot_id
        self.fleet = fleet
        self.listen_only = listen_only
        self.member = None if listen_only else fleet.member(robot_id)
        self.curve = fleet.mesh.security == "curve"
        self._keys_dir = keys_dir or Path(fleet.mesh.keys_dir)
        self._clock = clock
        self._state_provider = state
        self._on_command = on_command
        self._own_context = context is None
        self._context = context
        # A listener (``qbotd fleet status``) borrows a robot's key but wants that robot's state too.
        self.inbox = Inbox("" if listen_only else robot_id, fleet.mesh.max_message_bytes)
        self.command_inbox = Inbox(robot_id, fleet.mesh.max_message_bytes)
        self.peers = PeerTable(fleet.mesh.peer_timeout_s)
        self.stats = MeshStats()
        self.listeners: list[StateListener] = []
        self.boot_id = random.SystemRandom().getrandbits(62)
        self._seq = 0
        # Commands are ordered per (sender, boot_id) by this counter: no clock involved, so a
        # sender whose wall clock ran ahead cannot block later commands (a new ``qbotd fleet
        # mode`` process is a new boot and starts a fresh sequence).
        self._cmd_seq = 0
        self._pub: zmq.asyncio.Socket | None = None
        self._router: zmq.asyncio.Socket | None = None
        self._dealers: dict[str, zmq.asyncio.Socket] = {}
        self._links: list[_SubLink] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        """The loop reading the SUB sockets (set while ``run`` is)."""
        self.members: set[str] = {m.id for m in fleet.robots}
        """Robot ids whose states are accepted: the configured ones and those discovered."""
        self.pub_endpoints: dict[str, str] = {}
        """Peer id → its PUB endpoint as last configured or announced."""
        self.router_endpoints: dict[str, str] = {
            m.id: m.router for m in fleet.robots if not is_wildcard(m.router)
        }
        self.pub_endpoint = self.router_endpoint = ""
        """Where this node's PUB and ROUTER really listen (a ``:*`` port resolved)."""
        self.discovery: Discovery | None = None
        self._auth: Any = None
        self._pair: keyfiles.KeyPair | None = None
        self._public: dict[str, bytes] = {}
        self._log = get_logger("mesh")
        self._dealer_lock = asyncio.Lock()

    # -- clocks -------------------------------------------------------------------------------
    def now(self) -> float:
        """The node's local clock (the running loop's), for liveness and rates."""
        return asyncio.get_running_loop().time()

    def stamp(self) -> float:
        """The fleet clock used in message stamps."""
        return self._clock() if self._clock is not None else self.now()

    # -- lifecycle ----------------------------------------------------------------------------
    def _secure(self, sock: zmq.asyncio.Socket, server: bool, server_key: bytes | None = None) -> None:
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.MAXMSGSIZE, HARD_MAX_BYTES)
        if not self.curve:
            return
        assert self._pair is not None
        sock.curve_secretkey = self._pair.secret
        sock.curve_publickey = self._pair.public
        if server:
            sock.zap_domain = ZAP_DOMAIN.encode()
            sock.curve_server = True
        else:
            assert server_key is not None
            sock.curve_serverkey = server_key

    async def start(self) -> None:
        """Load keys, start the ZAP handler, bind PUB/ROUTER, connect SUB to every known peer,
        open the discovery socket (``[discovery] enabled``)."""
        if self._context is None:
            self._context = zmq.asyncio.Context()
        ctx = self._context
        if self.curve:
            self._public = keyfiles.trusted_keys(self.fleet, self._keys_dir)
            self._pair = keyfiles.load_pair(self._keys_dir, self.robot_id)
            self._auth = _make_authenticator(ctx, {k: rid for rid, k in self._public.items()})
        try:
            for member in self.fleet.robots:
                if (member.id == self.robot_id and not self.listen_only) or is_wildcard(member.pub):
                    continue
                self._connect_peer(member.id, member.pub)
            if self.member is not None:
                self._pub = ctx.socket(zmq.PUB)
                self._secure(self._pub, server=True)
                self._pub.bind(self.member.pub)
                self.pub_endpoint = self._pub.getsockopt_string(zmq.LAST_ENDPOINT)
                self._router = ctx.socket(zmq.ROUTER)
                self._secure(self._router, server=True)
                self._router.setsockopt(zmq.ROUTER_HANDOVER, 1)
                self._router.bind(self.member.router)
                self.router_endpoint = self._router.getsockopt_string(zmq.LAST_ENDPOINT)
            if self.fleet.discovery.enabled:
                self.discovery = self._make_discovery()
                await self.discovery.start()
        except (zmq.ZMQError, OSError) as exc:
            await self.stop()
            raise ConfigError(f"mesh: cannot open sockets for {self.robot_id}: {exc}") from None
        self._log.info("mesh_started", security=self.fleet.mesh.security, peers=len(self.pub_endpoints),
                       pub=self.pub_endpoint, router=self.router_endpoint, discovery=self.discovery is not None)

    def _make_discovery(self) -> Discovery:
        settings = self.fleet.discovery
        beacons = BeaconFilter(settings.fleet_name, "" if self.listen_only else self.robot_id,
                               self._public if self.curve else None, settings.max_beacon_bytes)
        public_key = self._pair.public.decode("ascii") if self._pair is not None else ""

        def announce(seq: int) -> Beacon | None:
            if self._pub is None:
                return None
            return Beacon(BEACON_VERSION, settings.fleet_name, self.robot_id, self.boot_id, seq,
                          self.pub_endpoint, self.router_endpoint, public_key)

        return Discovery(settings, beacons, announce, self.on_sighting)

    async def stop(self) -> None:
        """Close every socket (linger 0), stop the authenticator, terminate an owned context."""
        if self.discovery is not None:
            self.discovery.stop()
        for link in self._links:
            self._detach(link)
        for sock in [self._pub, self._router, *(link.sock for link in self._links), *self._dealers.values()]:
            if sock is not None:
                sock.close(linger=0)
        self._pub = self._router = None
        self._links.clear()
        self._dealers.clear()
        if self._auth is not None:
            self._auth.stop()
            self._auth = None
        if self._own_context and self._context is not None:
            self._context.term()
            self._context = None

    async def run(self) -> None:
        """Publish, receive, answer, announce and sweep until cancelled.

        One task group: if one loop fails, the others are cancelled and the failure is raised
        (a node that half runs — publishing while no longer receiving — would mislead its peers)."""
        async with asyncio.TaskGroup() as group:
            group.create_task(self._receive_states(), name="mesh-receive")
            group.create_task(self._sweep(), name="mesh-sweep")
            if self._pub is not None:
                group.create_task(self._publish_loop(), name="mesh-publish")
            if self._router is not None:
                group.create_task(self._serve_commands(), name="mesh-commands")
            if self.discovery is not None:
                group.create_task(self.discovery.run(), name="mesh-discovery")

    # -- peers' endpoints -------------------------------------------------------------------------
    def on_sighting(self, sighting: Sighting) -> None:
        """Discovery heard ``sighting.robot_id`` (trusted key) at new endpoints: connect to them."""
        peer = sighting.robot_id
        self.members.add(peer)
        if self.router_endpoints.get(peer) != sighting.router:
            self.router_endpoints[peer] = sighting.router
            dealer = self._dealers.pop(peer, None)  # it dials the old ROUTER
            if dealer is not None:
                dealer.close(linger=0)
        try:
            self._connect_peer(peer, sighting.pub)
        except zmq.ZMQError as exc:  # e.g. an announced endpoint libzmq cannot parse
            self._log.warning("peer_connect_failed", peer=peer, endpoint=sighting.pub, error=str(exc))

    def _connect_peer(self, peer: str, endpoint: str) -> None:
        """Subscribe to ``peer``'s PUB at ``endpoint`` (its latest known one from now on)."""
        assert self._context is not None
        previous = self.pub_endpoints.get(peer)
        self.pub_endpoints[peer] = endpoint
        now = asyncio.get_running_loop().time()
        if not self.curve:  # one shared socket; plain mode has no key to tell a live endpoint by
            if not self._links:
                self._links.append(self._new_link(None, now))
            shared = self._links[0]
            if previous is not None and previous != endpoint and previous in shared.endpoints:
                shared.sock.disconnect(previous)
                shared.endpoints.discard(previous)
            if endpoint not in shared.endpoints:
                shared.sock.connect(endpoint)
                shared.endpoints.add(endpoint)
            return
        mine = [link for link in self._links if link.peer == peer]
        if any(endpoint in link.endpoints for link in mine):
            return
        if len(mine) >= MAX_LINKS_PER_PEER:
            self._close_link(min(mine, key=lambda link: (link.heard_s, link.opened_s)))  # never heard first
        link = self._new_link(peer, now)
        link.sock.connect(endpoint)
        link.endpoints.add(endpoint)

    def _new_link(self, peer: str | None, now_s: float) -> _SubLink:
        assert self._context is not None
        sock = self._context.socket(zmq.SUB)
        sock.setsockopt(zmq.SUBSCRIBE, b"")
        self._secure(sock, server=False, server_key=None if peer is None else self._public[peer])
        link = _SubLink(peer, sock, set(), now_s)
        self._links.append(link)
        self._attach(link)
        return link

    def _close_link(self, link: _SubLink) -> None:
        self._detach(link)
        link.sock.close(linger=0)
        self._links.remove(link)

    def _prune_links(self, now_s: float) -> None:
        """Close a peer's SUB sockets for endpoints it no longer announces once they went silent."""
        for link in list(self._links):
            if link.peer is None or self.pub_endpoints.get(link.peer) in link.endpoints:
                continue
            if now_s - max(link.heard_s, link.opened_s) > self.peers.timeout_s:
                self._log.info("peer_link_closed", peer=link.peer, endpoints=sorted(link.endpoints))
                self._close_link(link)

    # -- state ---------------------------------------------------------------------------------
    def make_state(self, local: LocalState) -> State:
        self._seq += 1
        return make_state(local, self.robot_id, self.boot_id, self._seq)

    async def publish(self, local: LocalState) -> None:
        """Send one state message now."""
        if self._pub is None:
            return
        await self._pub.send_multipart([STATE_TOPIC, encode(self.make_state(local))])
        self.stats.published += 1

    async def _publish_loop(self) -> None:
        period = 1.0 / self.fleet.mesh.rate_hz
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            local = self._state_provider() if self._state_provider is not None else None
            if local is not None:
                try:
                    await self.publish(local)
                except (zmq.ZMQError, ValueError) as exc:  # a bad local value must not stop the mesh
                    self._log.warning("publish_failed", error=str(exc))
            next_t += period
            now = loop.time()
            if next_t < now:  # fell behind (suspended): skip, don't burst
                next_t = now + period
            await asyncio.sleep(next_t - now)

    def handle_state_frames(self, frames: list[bytes], now_s: float, peer: str | None = None) -> State | None:
        """Process one received SUB message (also the fuzz tests' entry point).

        ``peer``: the robot the socket's CURVE handshake authenticated (a state claiming another
        id is dropped as ``impersonation``); ``None`` (plain mode): any fleet member.
        """
        if len(frames) != 2 or frames[0] != STATE_TOPIC:
            self.inbox.dropped["malformed"] += 1
            return None
        decoded = self.inbox.decode(frames[1])
        if isinstance(decoded, State):  # before the inbox keeps a sequence per sender id
            if peer is not None and decoded.robot_id != peer:
                self.inbox.dropped["impersonation"] += 1
                return None
            if decoded.robot_id not in self.members:
                self.inbox.dropped["unexpected"] += 1
                return None
        message = self.inbox.accept_decoded(decoded, expect=State) if decoded is not None else None
        if not isinstance(message, State):
            return None
        self.stats.received += 1
        event = self.peers.heard(message, now_s)
        if event is not None:
            self.stats.events.append((now_s, message.robot_id, event))
            self._log.info(f"peer_{event}", peer=message.robot_id)
        for listener in self.listeners:
            listener(message, now_s)
        return message

    async def _receive_states(self) -> None:
        """Read every SUB socket from the event loop's reader callbacks until cancelled."""
        self._loop = asyncio.get_running_loop()
        for link in self._links:
            self._attach(link)
        try:
            await self._loop.create_future()
        finally:
            for link in self._links:
                self._detach(link)
            self._loop = None

    def _attach(self, link: _SubLink) -> None:
        """Handle ``link``'s states straight from the loop's reader callback on its FD.

        No future per message (pyzmq's asyncio ``recv`` costs ~3× the handling itself): every
        wake-up drains what is queued with non-blocking reads on a plain view of the socket.
        The FD is edge-triggered (it signals a change of ``EVENTS``), so the drain runs until
        ``EVENTS`` shows nothing more to read.  A no-op until ``run`` has a loop.
        """
        loop = self._loop
        if loop is None or link.raw is not None:
            return
        raw: zmq.Socket[bytes] = zmq.Socket.shadow(link.sock.underlying)
        link.raw, link.fd = raw, int(raw.getsockopt(zmq.FD))
        peer = link.peer

        def drain() -> None:
            while link.raw is not None:
                try:
                    if not int(raw.getsockopt(zmq.EVENTS)) & zmq.POLLIN:
                        return
                    frames = raw.recv_multipart(zmq.NOBLOCK)
                except zmq.ZMQError:  # Again (nothing after all) or closing: wait for the next signal
                    return
                now_s = loop.time()
                if self.handle_state_frames(frames, now_s, peer) is not None:
                    link.heard_s = now_s

        loop.add_reader(link.fd, drain)
        drain()  # anything queued before the reader was registered signals no new edge

    def _detach(self, link: _SubLink) -> None:
        """Stop reading ``link`` (before its socket is closed: the plain view must not outlive it)."""
        if link.raw is None:
            return
        link.raw = None
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.remove_reader(link.fd)

    async def _sweep(self) -> None:
        interval = min(0.1, self.peers.timeout_s / 4)
        while True:
            await asyncio.sleep(interval)
            now = self.now()
            for peer_id in self.peers.sweep(now):
                self.stats.events.append((now, peer_id, "lost"))
                self.inbox.forget(peer_id)
                self._log.warning("peer_lost", peer=peer_id, timeout_s=self.peers.timeout_s)
            self._prune_links(now)
            self._redial_silent(now)

    def _redial_silent(self, now_s: float) -> None:
        """Dial a silent peer's endpoint again.

        libzmq gives up on a connection for good after a protocol error — a frame over
        ``MAXMSGSIZE``, or one byte flipped on the wire so CURVE cannot decrypt it — and never
        reconnects by itself.  So every peer whose endpoint has been silent for
        ``peer_timeout_s`` is disconnected and connected again, then again after a wait that
        doubles up to :data:`REDIAL_MAX_S` for as long as it stays silent (a robot that is off
        costs one reconnect every 5 s).  A re-dial of a healthy but quiet peer costs nothing
        but the handshake.
        """
        for peer, endpoint in list(self.pub_endpoints.items()):
            for link in self._links:
                if endpoint not in link.endpoints or link.peer not in (None, peer):
                    continue
                if link.peer is None:
                    known = self.peers.peers.get(peer)
                    heard = known.heard_s if known is not None else -math.inf
                else:
                    heard = link.heard_s
                last_redial, wait = link.redial.get(endpoint, (-math.inf, self.peers.timeout_s))
                if heard > last_redial:
                    wait = self.peers.timeout_s  # it spoke since: start the backoff afresh
                if now_s - max(heard, link.opened_s, last_redial) <= wait:
                    continue
                try:
                    link.sock.disconnect(endpoint)
                except zmq.ZMQError:
                    pass  # libzmq already forgot the endpoint
                try:
                    link.sock.connect(endpoint)
                except zmq.ZMQError as exc:
                    self._log.warning("peer_redial_failed", peer=peer, endpoint=endpoint, error=str(exc))
                link.redial[endpoint] = (now_s, min(2.0 * wait, REDIAL_MAX_S))
                self.stats.redials += 1
                if wait == self.peers.timeout_s:  # once per silence, not at every retry
                    self._log.info("peer_redial", peer=peer, endpoint=endpoint, silent_s=round(now_s - heard, 3))

    # -- directed messages ----------------------------------------------------------------------
    async def _serve_commands(self) -> None:
        assert self._router is not None
        while True:
            frames = await self._router.recv_multipart(copy=False)
            reply = await self.handle_command_frames(frames)
            if reply is not None:
                with contextlib.suppress(zmq.ZMQError):
                    await self._router.send_multipart([frames[0].bytes, encode(reply)])

    async def handle_command_frames(self, frames: list[zmq.Frame]) -> Ack | None:
        """Process one ROUTER message ``[identity, payload]``; returns the reply, if any."""
        if len(frames) != 2:
            self.command_inbox.dropped["malformed"] += 1
            return None
        decoded = self.command_inbox.decode(frames[1].bytes)
        if self.curve and isinstance(decoded, Command):  # before the inbox records the claimed sender's seq
            try:
                user = str(frames[1].get("User-Id"))
            except zmq.ZMQError:
                user = ""
            if user != decoded.sender:
                self.command_inbox.dropped["unexpected"] += 1
                return Ack(VERSION, self.robot_id, decoded.seq, False, "sender does not match key")
        message = self.command_inbox.accept_decoded(decoded, expect=Command) if decoded is not None else None
        if not isinstance(message, Command):
            return None
        self.stats.commands += 1
        if message.kind == "ping":
            return Ack(VERSION, self.robot_id, message.seq, True, "pong")
        if self._on_command is None:
            return Ack(VERSION, self.robot_id, message.seq, False, "no command handler")
        result = self._on_command(message)
        if not isinstance(result, Ack):
            result = await result
        return result

    async def send_command(
        self, peer_id: str, kind: str, mode: str = "", timeout_s: float = 1.0
    ) -> Ack | None:
        """Send a directed command to ``peer_id`` and wait for its :class:`Ack` (``None`` on timeout)."""
        assert self._context is not None
        if len(mode) > SHORT_MAX:  # the receiver would drop it as malformed, and we would wait for nothing
            raise ConfigError(f"mesh: mode name {mode[:SHORT_MAX]!r}… is longer than {SHORT_MAX} characters")
        router = self.router_endpoints.get(peer_id)
        if router is None:
            raise ConfigError(f"mesh: no ROUTER endpoint known for {peer_id!r} (not in the fleet, or not discovered yet)")
        async with self._dealer_lock:
            dealer = self._dealers.get(peer_id)
            if dealer is None:
                dealer = self._context.socket(zmq.DEALER)
                self._secure(dealer, server=False, server_key=self._public.get(peer_id))
                dealer.connect(router)
                self._dealers[peer_id] = dealer
            self._cmd_seq += 1
            command = Command(VERSION, self.robot_id, self._cmd_seq, self.stamp(), kind, mode, self.boot_id)  # type: ignore[arg-type]
            await dealer.send(encode(command))
            deadline = self.now() + timeout_s
            while (remaining := deadline - self.now()) > 0:
                if not await dealer.poll(remaining * 1000):
                    break
                reply = Inbox(self.robot_id, self.fleet.mesh.max_message_bytes).decode(await dealer.recv())
                if isinstance(reply, Ack) and reply.seq == command.seq:
                    return reply
            # An unanswered DEALER keeps its queue: drop it so the next call starts clean.
            dealer.close(linger=0)
            del self._dealers[peer_id]
            return None
