"""UDP beacon discovery: announce this robot's endpoints, hear the fleet's (docs/mesh-discovery.md).

One UDP socket per node, bound to ``discovery.address:port`` with ``SO_REUSEADDR`` and
``SO_REUSEPORT`` so several processes on one machine share the port; every one of them gets a
copy of each multicast or broadcast datagram (Linux delivers multicast/broadcast to every socket
bound to the port — unicast would go to only one, so unicast is not an option):

- multicast (``address`` in 224.0.0.0/4): bind to the group, join it on ``interface``
  (``IP_ADD_MEMBERSHIP``), send through ``IP_MULTICAST_IF = interface`` with
  ``IP_MULTICAST_LOOP = 1`` (so processes on the same host hear each other) and
  ``IP_MULTICAST_TTL = ttl``.  With ``interface = 127.0.0.1`` this works on ``lo`` although
  ``lo`` has no MULTICAST flag: the interface is chosen by the socket option, not by a route.
- broadcast (any other address, e.g. 127.255.255.255 or a LAN's x.y.z.255): ``SO_BROADCAST``,
  bind to the broadcast address itself (only broadcasts to it arrive, no stray unicast).

:class:`Discovery` sends a beacon every ``interval_s`` (±10 % jitter, so a fleet started together
does not stay in lock-step) and once more at once when it hears a robot that is new or moved, so
a restarted robot learns its peers within a few milliseconds instead of an interval.  Received
datagrams go through :class:`~qbotd.mesh.beacon.BeaconFilter`; only its sightings reach the node.
"""

from __future__ import annotations

import asyncio
import ipaddress
import random
import socket
from collections.abc import Callable
from typing import Any

from qbotd.config.fleet import DiscoverySection
from qbotd.core.logsetup import get_logger
from qbotd.mesh.beacon import Beacon, BeaconFilter, Sighting, encode_beacon

REPLY_GAP_S = 0.2
"""Least time between two beacons sent because somebody new was heard (bounds what a flood of
forged newcomers can make us send)."""


def open_beacon_socket(settings: DiscoverySection) -> socket.socket:
    """The non-blocking UDP socket for ``settings`` (raises ``OSError`` when it cannot be opened)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if hasattr(socket, "SO_REUSEPORT"):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        if ipaddress.IPv4Address(settings.address).is_multicast:
            sock.bind((settings.address, settings.port))
            group, iface = socket.inet_aton(settings.address), socket.inet_aton(settings.interface)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, group + iface)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, iface)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, settings.ttl)
        else:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
            limited = settings.address == "255.255.255.255"
            sock.bind(("" if limited else settings.address, settings.port))
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self, owner: Discovery) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.owner.handle_datagram(data, str(addr[0]))

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP errors for a send: not fatal
        self.owner.send_errors += 1


class Discovery:
    """Beacon sender and listener of one node: ``start`` (open the socket), ``run``, ``stop``.

    ``announce()`` gives the beacon to send (``None``: a listener, announces nothing; ``seq`` is
    filled in here); ``on_sighting`` is called from the event loop for every new or moved robot.
    """

    def __init__(
        self,
        settings: DiscoverySection,
        beacons: BeaconFilter,
        announce: Callable[[int], Beacon | None],
        on_sighting: Callable[[Sighting], None],
    ) -> None:
        self.settings = settings
        self.filter = beacons
        self._announce = announce
        self._on_sighting = on_sighting
        self.sent = 0
        self.send_errors = 0
        self._seq = 0
        self._transport: asyncio.DatagramTransport | None = None
        self._wake = asyncio.Event()
        self._log = get_logger("discovery")

    async def start(self) -> None:
        """Open and register the UDP socket (``OSError`` when the address/port cannot be used)."""
        sock = open_beacon_socket(self.settings)
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(lambda: _Receiver(self), sock=sock)
        self._transport = transport
        self._log.info("discovery_started", address=self.settings.address, port=self.settings.port)

    def stop(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def handle_datagram(self, data: bytes, source_host: str) -> None:
        """One received datagram (also the fuzz tests' entry point); never raises."""
        sighting = self.filter.accept(data, source_host)
        if sighting is None:
            return
        self._log.info("peer_discovered" if sighting.new else "peer_moved", peer=sighting.robot_id,
                       pub=sighting.pub, router=sighting.router)
        self._on_sighting(sighting)
        self._wake.set()  # tell the newcomer about us now rather than within an interval

    def send(self) -> bool:
        """Send one beacon now (``False`` for a listener, or when the socket refused it)."""
        if self._transport is None:
            return False
        self._seq += 1
        beacon = self._announce(self._seq)
        if beacon is None:
            return False
        try:
            self._transport.sendto(encode_beacon(beacon), (self.settings.address, self.settings.port))
        except OSError:
            self.send_errors += 1
            return False
        self.sent += 1
        return True

    async def run(self) -> None:
        """Announce every ``interval_s`` (jittered) and soon after hearing a newcomer; until cancelled."""
        loop = asyncio.get_running_loop()
        rng = random.Random()
        while True:
            self.send()
            sent_s = loop.time()
            self._wake.clear()
            try:
                await asyncio.wait_for(self._wake.wait(), self.settings.interval_s * rng.uniform(0.9, 1.1))
            except TimeoutError:
                continue
            await asyncio.sleep(max(0.0, sent_s + REPLY_GAP_S - loop.time()))
