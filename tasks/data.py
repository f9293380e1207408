"""Dataset and expert steps."""

from __future__ import annotations

from pathlib import Path

from prefect import task

from otpipe.data.experts import ExpertSpec, select_experts
from otpipe.data.generate import make_dataset
from otpipe.data.schema import read_dataset, write_dataset
from tasks.caching import CACHED, artifact_dir, remember_sources


@task(name="prepare-dataset", **CACHED)
def prepare_dataset(make: str, transitions: int | None, seed: int, episodes_per_shard: int) -> str:
    """Generate the named dataset (once per name, size and seed) and return its folder."""
    out = artifact_dir(prepare_dataset, dict(make=make, transitions=transitions, seed=seed, episodes_per_shard=episodes_per_shard))
    if not out.exists():
        make_dataset(make, out, transitions=transitions, seed=seed, episodes_per_shard=episodes_per_shard)
    return str(out)


@task(name="reshard-dataset", **CACHED)
def reshard_dataset(dataset: Path, episodes_per_shard: int) -> str:
    """Copy a user's dataset into the workspace, sharded the way labelling maps over it."""
    out = artifact_dir(reshard_dataset, dict(dataset=dataset, episodes_per_shard=episodes_per_shard))
    if not out.exists():
        ds = read_dataset(dataset)
        write_dataset(out, ds.table, ds.meta, episodes_per_shard=episodes_per_shard)
    return str(out)


@task(name="select-experts", **CACHED)
def select_experts_task(dataset: Path, top_k: int | None, demo: Path | None, rank_by: str) -> str:
    out = artifact_dir(select_experts_task, dict(dataset=dataset, top_k=top_k, demo=demo, rank_by=rank_by))
    if not out.exists():
        experts = select_experts(read_dataset(dataset), ExpertSpec(top_k=top_k, demo_path=demo, rank_by=rank_by))
        write_dataset(out, experts.table, experts.meta)
    return str(out)


remember_sources(prepare_dataset, reshard_dataset, select_experts_task)
