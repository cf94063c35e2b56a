"""The network impairment model: seeded, per-link streams, the loss statistics it promises
(independent and Gilbert–Elliott bursts), delay/jitter/reorder/duplicates, partitions and
one-way links, and clear errors on bad specs."""

from __future__ import annotations

import math

import pytest

from qbotd.mesh.impairment import (
    Impairment,
    ImpairmentError,
    LinkRule,
    NetworkModel,
    Partition,
    parse_impairment,
    parse_link,
    parse_partition,
)

PERIOD_S = 0.05  # the mesh's 20 Hz


def _fates(model: NetworkModel, sender: str, receiver: str, n: int, t0: float = 0.0) -> list[tuple[float, ...]]:
    return [model.deliveries(sender, receiver, t0 + i * PERIOD_S) for i in range(n)]


def test_same_seed_same_fates_and_links_do_not_disturb_each_other() -> None:
    imp = Impairment(loss=0.3, burst_s=1.0, delay_s=0.1, jitter_s=0.05, duplicate=0.05)
    a = NetworkModel(imp, seed=7)
    b = NetworkModel(imp, seed=7)
    # b carries traffic on another link in between: a link's stream is its own
    ab_a = []
    ab_b = []
    for i in range(2000):
        t = i * PERIOD_S
        ab_a.append(a.deliveries("qbot1", "qbot2", t))
        b.deliveries("qbot3", "qbot2", t)
        ab_b.append(b.deliveries("qbot1", "qbot2", t))
    assert ab_a == ab_b
    other = _fates(NetworkModel(imp, seed=8), "qbot1", "qbot2", 2000)
    assert other != ab_a


def test_independent_loss_rate() -> None:
    fates = _fates(NetworkModel(Impairment(loss=0.2), seed=1), "a", "b", 20000)
    lost = sum(1 for f in fates if not f) / len(fates)
    assert lost == pytest.approx(0.2, abs=0.015)
    # independent: a loss says nothing about the next message
    after_loss = [not fates[i + 1] for i in range(len(fates) - 1) if not fates[i]]
    assert sum(after_loss) / len(after_loss) == pytest.approx(0.2, abs=0.03)


def test_gilbert_elliott_loss_rate_and_burst_length() -> None:
    fates = _fates(NetworkModel(Impairment(loss=0.3, burst_s=1.0), seed=2), "a", "b", 200_000)
    lost = [not f for f in fates]
    assert sum(lost) / len(lost) == pytest.approx(0.3, abs=0.03)
    bursts: list[int] = []
    run = 0
    for x in lost:
        if x:
            run += 1
        elif run:
            bursts.append(run)
            run = 0
    mean_burst_s = sum(bursts) / len(bursts) * PERIOD_S
    assert mean_burst_s == pytest.approx(1.0, rel=0.15)  # bursts, not single drops
    after_loss = [lost[i + 1] for i in range(len(lost) - 1) if lost[i]]
    assert sum(after_loss) / len(after_loss) > 0.9


def test_delay_jitter_reorder_and_duplicates() -> None:
    model = NetworkModel(Impairment(delay_s=0.1, jitter_s=0.05, duplicate=0.1), seed=3)
    fates = _fates(model, "a", "b", 5000)
    delays = [f[0] for f in fates]
    assert min(delays) >= 0.05 - 1e-12 and max(delays) <= 0.15 + 1e-12
    assert sum(delays) / len(delays) == pytest.approx(0.1, abs=0.005)
    dups = [f for f in fates if len(f) == 2]
    assert len(dups) / len(fates) == pytest.approx(0.1, abs=0.02)
    assert all(f[1] > f[0] for f in dups)
    # jitter (±50 ms) larger than the 50 ms period: some messages arrive before earlier ones
    arrivals = [i * PERIOD_S + d for i, d in enumerate(delays)]
    assert any(later < earlier for earlier, later in zip(arrivals, arrivals[1:]))
    explicit = NetworkModel(Impairment(reorder=1.0, reorder_s=0.2), seed=3)
    assert explicit.deliveries("a", "b", 0.0) == (0.2,)


def test_partition_window_and_one_way_link() -> None:
    model = NetworkModel(
        partitions=[Partition("qbot2", 20.0, 35.0)],
        links=[LinkRule("qbot1", "qbot3", Impairment(loss=1.0))],
        seed=0,
    )
    assert not model.perfect
    assert model.deliveries("qbot2", "qbot1", 19.99) == (0.0,)
    assert model.deliveries("qbot2", "qbot1", 20.0) == ()
    assert model.deliveries("qbot1", "qbot2", 34.9) == ()
    assert model.deliveries("qbot1", "qbot2", 35.0) == (0.0,)
    assert model.deliveries("qbot1", "qbot3", 1.0) == ()  # one way ...
    assert model.deliveries("qbot3", "qbot1", 1.0) == (0.0,)  # ... only
    assert model.counters() == {"sent": 6, "lost": 3}
    assert NetworkModel().perfect


def test_parsers_and_errors() -> None:
    imp = parse_impairment("loss=0.2,burst_s=1,delay_s=0.1,jitter_s=0.05")
    assert (imp.loss, imp.burst_s, imp.delay_s, imp.jitter_s) == (0.2, 1.0, 0.1, 0.05)
    assert parse_partition("qbot2@20:35") == Partition("qbot2", 20.0, 35.0)
    assert parse_partition("qbot2@20").end_s == math.inf
    assert parse_link("qbot1>qbot2:loss=1") == LinkRule("qbot1", "qbot2", Impairment(loss=1.0))
    for bad, match in [
        ("loss=2", "probability"),
        ("los=0.1", "KEY=VALUE"),
        ("loss=abc", "not a number"),
        ("delay_s=-1", r"\[0, 60\]"),
        ("jitter_s=nan", r"\[0, 60\]"),
    ]:
        with pytest.raises(ImpairmentError, match=match):
            parse_impairment(bad)
    for bad in ("qbot2", "qbot2@x:3", "@1:2", "qbot2@5:3"):
        with pytest.raises(ImpairmentError):
            parse_partition(bad)
    with pytest.raises(ImpairmentError, match="SENDER>RECEIVER"):
        parse_link("qbot1:loss=1")
