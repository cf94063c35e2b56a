"""Battery policy on the fake world: low → stop and hold in ``low_battery`` (status says why,
driving modes refused, the mesh sees the mode), critical → stopped, recovery with hysteresis."""

from __future__ import annotations

import math

import pytest

from qbotd.codecs.kobuki import battery_percent
from qbotd.daemon.battery import classify
from qbotd.daemon.control_socket import RequestError
from qbotd.testing.checkout import REPO
from qbotd.testing.daemon import robot_config, start_daemon

SINGLE = REPO / "config" / "scenarios" / "single.toml"


def volts(percent: float) -> float:
    """The pack voltage the Kobuki reports as ``percent``."""
    v = 13.2 + (percent - 5.0) * 3.3 / 95.0
    assert battery_percent(v) == pytest.approx(percent)
    return v


def test_levels_and_hysteresis() -> None:
    assert classify(50.0, False, "ok", 20.0, 8.0, 3.0) == "ok"
    assert classify(20.0, False, "ok", 20.0, 8.0, 3.0) == "low"
    assert classify(22.0, False, "low", 20.0, 8.0, 3.0) == "low"  # not yet above low + hysteresis
    assert classify(23.5, False, "low", 20.0, 8.0, 3.0) == "ok"
    assert classify(7.0, False, "low", 20.0, 8.0, 3.0) == "critical"
    assert classify(7.0, True, "critical", 20.0, 8.0, 3.0) == "ok"  # on the charger


@pytest.mark.looptime
async def test_low_battery_stops_and_holds_then_critical_is_stopped() -> None:
    h = await start_daemon(robot_config(SINGLE))
    try:
        await h.wait_mode("follow", 30.0)
        h.world.set_battery(h.name, volts(18.0))
        await h.wait_mode("low_battery", 3.0)
        cause = h.daemon.machine.cause if h.daemon.machine else ""
        assert cause == "battery low: 18% <= 20%: finishing safely (stopped, left the formation)"
        await h.wait_for(lambda: h.wheel_speeds() == (0.0, 0.0), 2.0)
        status = h.daemon.status()
        assert status["mode"] == "low_battery" and status["power"]["level"] == "low"
        with pytest.raises(RequestError, match=r"cannot enter detection: battery low: 18% <= 20% \(allowed until it recovers: docking, low_battery, manual, stopped\)"):
            h.daemon.request_mode("detect")
        with pytest.raises(RequestError, match="entered by the daemon itself"):
            h.daemon.socket_commands["mode"]({"mode": "low_battery"})
        h.daemon.request_mode("manual")  # a person may still drive it home
        await h.wait_mode("manual", 1.0)
        h.world.set_battery(h.name, volts(6.0))
        await h.wait_for(lambda: h.daemon.power.level == "critical", 3.0)
        h.daemon.request_mode("stop")
        await h.wait_mode("stopped", 1.0)
        with pytest.raises(RequestError, match="battery critical: 6% <= 8%"):
            h.daemon.request_mode("detect")
        h.world.set_battery(h.name, volts(40.0))  # a fresh pack
        await h.wait_for(lambda: h.daemon.power.level == "ok", 3.0)
        assert h.daemon.request_mode("detect") == "detection"
        await h.wait_for(lambda: h.daemon.mode in ("detection", "follow"), 1.0)
    finally:
        await h.stop()


@pytest.mark.looptime
async def test_critical_while_driving_stops() -> None:
    h = await start_daemon(robot_config(SINGLE))
    try:
        await h.wait_mode("detection", 10.0)
        h.world.set_battery(h.name, volts(5.0))
        await h.wait_mode("stopped", 3.0)
        assert h.daemon.machine is not None and h.daemon.machine.cause.startswith("battery critical: 5% <= 8%")
    finally:
        await h.stop()


def test_a_peer_with_a_low_battery_leaves_the_ring_but_is_still_avoided() -> None:
    """The robot publishes ``low_battery`` as its mode; every peer's encircle law then spaces the ring
    without it (its nominal velocity is the one of a ring without that peer)."""
    from qbotd.behaviors.fleet_modes import FleetController, FleetInputs
    from qbotd.core.geometry import Pose2D
    from qbotd.core.views import EstimateView, PeerView

    est = EstimateView(0.0, 0.0, 0.0, last_update_s=0.0)
    pose = Pose2D(1.0, 0.0, math.pi / 2)
    near = PeerView("qbot2", 0.0, 0.05, 1.0, 0.0)  # a quarter turn ahead on the ring
    gone = PeerView("qbot2", 0.0, 0.05, 1.0, 0.0, mode="low_battery")

    def nominal(peers: list[PeerView]) -> tuple[float, float]:
        return FleetController("encircle").step(FleetInputs("qbot1", 0.0, pose, peers, est)).u_nominal

    alone, with_peer, with_leaver = nominal([]), nominal([near]), nominal([gone])
    assert with_peer != pytest.approx(alone, abs=1e-3)  # a member changes the spacing term
    assert with_leaver == pytest.approx(alone, abs=1e-9)  # a leaver does not
