"""Labelling steps: one task per episode shard, then a merge into a labelled dataset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from prefect import task

from otpipe.data.schema import read_dataset, read_shard
from otpipe.io import atomic_path
from otpipe.labelling.label import merge_reports, write_labelled
from otpipe.labelling.registry import get_labeller
from tasks.caching import CACHED, artifact_dir, remember_sources


@task(name="label-shard", **CACHED)
def label_shard(dataset: Path, shard: Path | None, experts: Path, method: str, params: dict) -> str:
    """Rewards for one shard's rows (every row for `shard=None`), as a Parquet file of
    (episode_id, step, reward)."""
    out = artifact_dir(label_shard, dict(dataset=dataset, shard=shard, experts=experts, method=method, params=params))
    if not (out / "labels.parquet").exists():
        part = read_dataset(dataset) if shard is None else read_shard(dataset, shard)
        labels = get_labeller(method)(part, read_dataset(experts), params)
        table = pa.table({
            "episode_id": part.table.column("episode_id"),
            "step": part.table.column("step"),
            "reward": pa.array(np.asarray(labels.rewards, np.float32)),
        })
        # The labeller's report rides along in the Parquet metadata, so the shard's
        # one file is complete or absent.
        table = table.replace_schema_metadata({"otpipe.labels.info": json.dumps(labels.info)})
        out.mkdir(parents=True, exist_ok=True)
        with atomic_path(out / "labels.parquet") as tmp:
            pq.write_table(table, tmp)
    return str(out / "labels.parquet")


@task(name="merge-labels", **CACHED)
def merge_labels(dataset: Path, labels: list[Path], experts: Path, method: str, params: dict) -> str:
    """The labelled dataset: the source's rows with `reward` = labels (+ `true_reward`)."""
    out = artifact_dir(merge_labels, dict(dataset=dataset, labels=labels, experts=experts, method=method, params=params))
    if out.exists():
        return str(out)
    source = read_dataset(dataset)
    tables = [pq.read_table(p) for p in labels]
    parts = pa.concat_tables([t.replace_schema_metadata(None) for t in tables])
    reports = [json.loads((t.schema.metadata or {}).get(b"otpipe.labels.info", b"{}")) for t in tables]
    for key in ("episode_id", "step"):
        if not np.array_equal(parts.column(key).to_numpy(), source.table.column(key).to_numpy()):
            raise ValueError(f"{dataset}: label shards do not line up with the dataset's rows ({key})")
    info = {"method": method, "params": params, "experts": str(experts), "source_dataset": str(dataset), "report": merge_reports(reports)}
    write_labelled(source, parts.column("reward").to_numpy(), out, info)
    return str(out)


remember_sources(label_shard, merge_labels)
