"""Seeded sweeps of the fast simulator, in parallel processes (``qbotd sim --runs K --jobs N``).

Each run is a pure function of its :class:`~qbotd.sim.fleet.SimOptions` and settings (the engine
draws every random number from streams seeded by the run's seed), so a run gives the same
result in any process; results come back in seed order, so the sweep's output is the same for
any ``jobs``.  Processes, not threads: the simulator is pure Python and holds the GIL.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from qbotd.behaviors.fleet_modes import FleetSettings
from qbotd.sim.fleet import FleetSim, SimOptions


def run_one(opts: SimOptions, settings: FleetSettings) -> dict[str, Any]:
    """One fast-engine run's metrics (what ``qbotd sim --fast --json`` prints)."""
    return FleetSim(opts, settings).run().as_dict()


def sweep(runs: Sequence[SimOptions], settings: FleetSettings, jobs: int = 1) -> Iterator[dict[str, Any]]:
    """Every run's metrics, in the order of ``runs``; ``jobs`` > 1 runs them in that many processes."""
    if jobs <= 1 or len(runs) <= 1:
        for opts in runs:
            yield run_one(opts, settings)
        return
    # "spawn" would re-import everything per worker; fork shares the loaded modules and is safe
    # here (no threads or event loop exist yet in a CLI process that reaches this point).
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=min(jobs, len(runs)), mp_context=context) as pool:
        futures = [pool.submit(run_one, opts, settings) for opts in runs]
        for future in futures:
            yield future.result()
