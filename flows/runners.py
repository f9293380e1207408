"""Where mapped tasks run: this process's threads, or a Dask cluster.

The label shards are independent and CPU-bound, so they are what a cluster helps
with.  `task_runner(config)` gives the Prefect task runner for `RunnerConfig`:

- `local`: a thread pool of `workers` threads (default: one per core) in this process;
- `dask` with an `address`: an existing cluster (`tcp://host:8786`); its workers
  must have otpipe installed (it installs the `tasks` package they import) and the
  workspace (`$OTPIPE_HOME`) on a shared filesystem, since tasks exchange paths;
- `dask` without an address: a `distributed.LocalCluster` of `workers`
  single-threaded worker processes on this machine, started for the run and
  stopped after it.
"""

from __future__ import annotations

from prefect.task_runners import TaskRunner, ThreadPoolTaskRunner

from otpipe.config import RunnerConfig
from otpipe.devices import cpu_cores


def task_runner(config: RunnerConfig) -> TaskRunner:
    if config.kind == "local":
        # As many at a time as there are cores: each training or solve keeps about one busy.
        return ThreadPoolTaskRunner(max_workers=config.workers or cpu_cores())
    from prefect_dask import DaskTaskRunner

    if config.address:
        return DaskTaskRunner(address=config.address)
    # One thread per worker process: XLA already spreads one solve over the cores it has.
    return DaskTaskRunner(
        cluster_kwargs={
            "n_workers": config.workers or 2,
            "threads_per_worker": 1,
            "processes": True,
            "dashboard_address": None,
        }
    )
