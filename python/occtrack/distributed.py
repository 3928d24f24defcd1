"""A sweep's shards on a ``dask.distributed`` cluster.

Each task runs one shard of the sweep (``occtrack.sweep(..., shard=(k, n))``) into its own
folder, ``OUT-shards/K-of-N``, on a file system the workers share; the shards are then merged with
``occtrack sweep --merge`` semantics (:func:`merge`), so the tables equal the single-machine
sweep's byte for byte when ``timing`` is off. A shard re-run after a lost worker resumes from
its journal, so no finished run is lost or counted twice.

Locally, on loopback only::

    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=None, processes=True) as cluster, Client(cluster) as client:
        occtrack.dask_sweep(client, occtrack.Scenario(), "results/fov",
                            settings=[("sensor.fov_x_deg", [30, 40, 50])], runs=10)

Against a real scheduler, ``Client("tcp://scheduler:8786")`` instead (the output folder must
then be on a file system every worker sees).
"""

from __future__ import annotations

import os
from typing import Any, Optional, Sequence, Tuple


def _shard(scenario_toml: str, out: str, settings, planners, runs: int, shard: Tuple[int, int], timing: bool):
    from . import Scenario, sweep

    return sweep(Scenario.from_toml(scenario_toml), out, settings=settings, planners=planners, runs=runs,
                 shard=shard, timing=timing, jobs=1)


def dask_sweep(client: Any, scenario, out: str, settings: Optional[Sequence[Tuple[str, Sequence[Any]]]] = None,
               planners: Optional[Sequence[str]] = None, runs: int = 10, shards: Optional[int] = None,
               timing: bool = False) -> dict:
    """Runs a sweep as ``shards`` tasks on ``client`` (default: one per worker thread), then
    merges them into ``out``. Returns the merge's summary (runs, and the table paths)."""
    from ._occtrack import sweep as _sweep  # noqa: F401  (the extension must import on the client)
    from . import _merge

    if shards is None:
        shards = max(1, sum(client.nthreads().values()))
    out = os.path.abspath(out)
    parts = [os.path.join(out + "-shards", f"{k}-of-{shards}") for k in range(1, shards + 1)]
    text = scenario.to_toml()
    futures = [
        client.submit(_shard, text, part, list(settings or []), list(planners or ["robust"]), runs, (k, shards),
                      timing, pure=False)
        for k, part in enumerate(parts, start=1)
    ]
    client.gather(futures)
    return _merge(parts, out)
