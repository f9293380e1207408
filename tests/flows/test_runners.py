"""The label shards on a real Dask cluster (two worker processes) give the local labels."""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from otpipe.config import RunnerConfig
from otpipe.labelling.label import Labeller

OT = Labeller.of("ot", {"epsilon": 0.01, "threshold": 1e-5})


def labels_of(folders) -> np.ndarray:
    return np.concatenate([pq.read_table(Path(p) / "labels.parquet").column("reward").to_numpy() for p in folders])


def test_dask_local_cluster_labels_equal_local_labels(prefect_harness, make_dataset, isolated_home):
    distributed = pytest.importorskip("distributed")
    from flows.runners import task_runner
    from flows.steps import label_shards

    # Lengths of one padding bucket (17..32): each process compiles one shape only.
    dataset = make_dataset(lengths=(30, 18, 25, 32, 20, 27), seed=1, name="logs", episodes_per_shard=2)
    experts = make_dataset(lengths=(24,), seed=2, name="expert")

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        runner = task_runner(RunnerConfig(kind="dask", address=cluster.scheduler_address))
        on_dask = label_shards.with_options(task_runner=runner)(dataset, experts, OT)
        with distributed.Client(cluster) as client:
            # The scheduler saw one task per shard, run by its worker processes.
            keys = client.run_on_scheduler(
                lambda dask_scheduler: sorted({str(t[0]) for t in dask_scheduler.transition_log})
            )
    assert sum("label-shard" in k or "label_shard" in k for k in keys) == 3, keys
    dask_labels = labels_of(on_dask)

    # Forget the artifacts, so that the local run computes every shard again.
    import shutil

    shutil.rmtree(isolated_home / "artifacts" / "label_shard")
    local = label_shards.with_options(task_runner=task_runner(RunnerConfig()))(dataset, experts, OT)
    assert len(local) == 3 and sorted(local) == sorted(on_dask)
    # Equal up to float32 rounding (a process with more host devices may sum in another order).
    np.testing.assert_allclose(labels_of(local), dask_labels, rtol=1e-6)
    assert dask_labels.shape == (152,) and np.all(dask_labels > 0)


def test_runner_config():
    from prefect.task_runners import ThreadPoolTaskRunner
    from prefect_dask import DaskTaskRunner

    from flows.runners import task_runner

    assert isinstance(task_runner(RunnerConfig()), ThreadPoolTaskRunner)
    local_cluster = task_runner(RunnerConfig(kind="dask", workers=3))
    assert isinstance(local_cluster, DaskTaskRunner) and local_cluster.cluster_kwargs["n_workers"] == 3
    assert task_runner(RunnerConfig(kind="dask", address="tcp://127.0.0.1:8786")).address == "tcp://127.0.0.1:8786"
    with pytest.raises(ValueError):
        RunnerConfig(kind="spark")
