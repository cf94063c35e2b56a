"""Faults and a bad network in the fast engine: a stalled robot stays on the floor as an
obstacle the others keep clear of, a deaf one is cut off but keeps driving and then holds, a
partition heals, an impaired run repeats itself for a seed, --jobs changes nothing, and the CLI
refuses bad specs clearly."""

from __future__ import annotations

import json
import math

import pytest

from qbotd.mesh.impairment import Impairment, Partition
from qbotd.sim.fleet import Fault, FleetSim, SimOptions
from qbotd.sim.sweep import sweep
from qbotd.testing.cli import run_qbotd
from qbotd.testing.fleet import configured_fleet_settings

FIVE = dict(robots=5, duration_s=36.0, settle_s=20.0, seed=2)


def _run(**kw: object) -> FleetSim:
    sim = FleetSim(SimOptions(**{**FIVE, **kw}), configured_fleet_settings())  # type: ignore[arg-type]
    sim.run()
    return sim


@pytest.mark.slow
def test_a_stalled_robot_stays_where_it_stopped_and_the_others_keep_clear() -> None:
    sim = _run(faults=(Fault("stall", "qbot2", 22.0),))
    r = sim.result
    assert sim.world.present("qbot2")  # still on the floor (a --kill lifts it off)
    speed = sim.world.odometry("qbot2").linear_mps
    assert abs(speed) < 1e-3  # braked to a stop
    published_before = r.messages
    assert not sim.agents["qbot2"].alive and published_before > 0
    assert r.min_separation_to_faulty_m >= 0.30
    assert r.collisions - r.collisions_of_dead == 0


@pytest.mark.slow
def test_a_deaf_robot_is_cut_off_keeps_its_own_law_then_holds() -> None:
    sim = _run(faults=(Fault("deaf", "qbot2", 22.0, 30.0),))
    r = sim.result
    assert r.messages_lost > 0  # everything to and from qbot2 in [22, 30)
    assert r.hold_steps > 0  # it holds after hearing nobody for hold_after_silence_s
    assert r.collisions == 0 and r.min_separation_to_faulty_m >= 0.30
    assert math.isfinite(r.spacing_recovery_s)  # the ring re-forms after it hears again


def test_impaired_runs_repeat_for_a_seed_and_differ_across_seeds() -> None:
    kw = dict(robots=3, duration_s=8.0, settle_s=4.0, net=Impairment(loss=0.3, burst_s=0.5, delay_s=0.1, jitter_s=0.05),
              partitions=(Partition("qbot2", 3.0, 5.0),))
    a = _run(**kw, seed=4).result.as_dict()
    b = _run(**kw, seed=4).result.as_dict()
    c = _run(**kw, seed=5).result.as_dict()
    for d in (a, b, c):
        d.pop("wall_s"), d.pop("realtime_factor")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["messages_lost"] > 0 and json.dumps(a, sort_keys=True) != json.dumps(c, sort_keys=True)


def test_sweep_results_do_not_depend_on_jobs() -> None:
    runs = [SimOptions(robots=3, duration_s=4.0, settle_s=2.0, seed=s, net=Impairment(loss=0.2)) for s in (0, 1, 2)]
    settings = configured_fleet_settings()

    def strip(rs: list[dict[str, object]]) -> list[str]:  # as JSON text: NaN == NaN there
        return [json.dumps({k: v for k, v in r.items() if k not in ("wall_s", "realtime_factor")}, sort_keys=True)
                for r in rs]

    serial = strip(list(sweep(runs, settings, jobs=1)))
    parallel = strip(list(sweep(runs, settings, jobs=2)))
    assert serial == parallel
    assert [json.loads(r)["seed"] for r in parallel] == [0, 1, 2]


def test_cli_runs_an_impaired_sweep_and_refuses_bad_specs() -> None:
    ok = run_qbotd(["sim", "encircle", "--fast", "--duration", "3", "--settle", "1", "--runs", "2", "--jobs", "2",
                    "--net", "loss=0.2,delay_s=0.1,jitter_s=0.05", "--partition", "qbot2@1:2",
                    "--fault", "stall:qbot3@2", "--json"], timeout=120)
    assert ok.returncode == 0, ok.stderr
    out = json.loads(ok.stdout)
    assert out["runs"] == 2 and out["messages_lost"] > 0
    for args, message in [
        (["--net", "loss=2"], "probability"),
        (["--fault", "stall:qbot1@2"], "needs --fast"),
        (["--fast", "--fault", "stall:qbot9@3"], "no such robot"),
        (["--fast", "--fault", "melt:qbot1@3"], "stall:ROBOT@T"),
        (["--fast", "--partition", "qbot1@5:2"], "end after"),
        (["--jobs", "2"], "--jobs needs --fast"),
    ]:
        bad = run_qbotd(["sim", "encircle", "--duration", "3", "--settle", "1", *args])
        assert bad.returncode == 2, (args, bad.stderr)
        assert message in bad.stderr, (args, bad.stderr)
