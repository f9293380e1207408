"""Labelling a dataset: per shard, then one merge.  `otpipe label`, the flows and relabel all go this way.

1. `label_shard`: a labeller's rewards for one episode shard's rows (or every row,
   for a labeller that fits to the whole dataset), as a small table
   (episode_id, step, reward) with the labeller's report in its metadata;
2. `merge_labels`: the source dataset with `reward` = the labels (and the old
   rewards as `true_reward`), the labeller's record and the labels' statistics in
   `dataset.json`, written atomically.

`label_dataset` runs the two in one process, shard after shard (what one solve
holds in memory is bounded by a shard); the flow maps (1) over shards as cached
tasks and then runs (2).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from otpipe import stopping
from otpipe.data.experts import ExpertSpec, select_experts
from otpipe.data.quality import label_statistics
from otpipe.data.schema import Dataset, read_dataset, read_shard, shard_paths, write_dataset
from otpipe.devices import release_compiled_programs
from otpipe.io import atomic_path, check_target
from otpipe.labelling.registry import get_labeller, labelled_table, labeller_config
from otpipe.params import config_fields

INFO_KEY = b"otpipe.labels.info"


@dataclasses.dataclass(frozen=True)
class Labeller:
    """A labeller with its typed config (`labeller_config(method, params)`)."""

    method: str
    config: Any = None

    @classmethod
    def of(cls, method: str, params: dict | None = None) -> Labeller:
        return cls(method, labeller_config(method, params))

    def record(self, experts: Any, source: str | Path, report: dict) -> dict:
        """What a labelled dataset's `dataset.json` says about how it was labelled."""
        return {
            "method": self.method,
            "params": config_fields(self.config),
            "experts": experts,
            "source_dataset": str(source),
            "report": report,
        }


def label_shard(dataset: str | Path, shard: str | Path | None, experts: Dataset, labeller: Labeller) -> pa.Table:
    """Rewards for the rows of `shard` of `dataset` (every row for `shard=None`)."""
    # A stop request (Ctrl-C, SIGTERM) ends a labelling between shards: the shards still
    # queued in a flow's thread pool fail at once instead of running to the end.
    stopping.check(f"labelling {shard or dataset} ({labeller.method}, nothing written)")
    part = read_dataset(dataset) if shard is None else read_shard(dataset, shard)
    labels = get_labeller(labeller.method)(part, experts, labeller.config)
    rewards = np.asarray(labels.rewards, np.float32)
    if rewards.shape != (part.table.num_rows,) or not np.isfinite(rewards).all():
        bad = int((~np.isfinite(rewards)).sum()) if rewards.shape == (part.table.num_rows,) else "shape"
        raise ValueError(f"{shard or dataset}: labeller {labeller.method!r} gave invalid rewards ({bad} not finite)")
    table = pa.table(
        {"episode_id": part.table.column("episode_id"), "step": part.table.column("step"), "reward": rewards}
    )
    release_compiled_programs()  # a process labelling shard after shard would run out of mappings
    # The report rides in the table's metadata, so a shard's one file is complete or absent.
    return table.replace_schema_metadata({INFO_KEY: json.dumps(labels.info)})


def write_label_table(table: pa.Table, path: str | Path) -> Path:
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def merge_labels(
    dataset: str | Path,
    parts: Sequence[pa.Table],
    out: str | Path,
    labeller: Labeller,
    experts: Any,
    overwrite: bool = False,
) -> Dataset:
    """The labelled dataset at `out`: `dataset`'s rows with the labels of `parts` (in row order)."""
    source = read_dataset(dataset)
    labels = pa.concat_tables([t.replace_schema_metadata(None) for t in parts])
    for key in ("episode_id", "step"):
        if not np.array_equal(labels.column(key).to_numpy(), source.table.column(key).to_numpy()):
            raise ValueError(f"{dataset}: the labels do not line up with the dataset's rows ({key})")
    rewards = labels.column("reward").to_numpy()
    reports = [json.loads((t.schema.metadata or {}).get(INFO_KEY, b"{}")) for t in parts]
    true = source.column("reward").astype(np.float64) if source.labelled else None
    meta = dataclasses.replace(
        source.meta,
        labeller=labeller.record(experts, dataset, merge_reports(reports)),
        extra={**source.meta.extra, "label_quality": label_statistics(rewards, source.column("episode_id"), true)},
    )
    return write_dataset(out, labelled_table(source, rewards), meta, overwrite=overwrite)


def label_dataset(
    dataset: str | Path,
    out: str | Path,
    *,
    method: str = "ot",
    experts: str | int = 1,
    params: dict | None = None,
    rank_by: str = "return",
    overwrite: bool = False,
    on_shard: Callable[[int, int], None] | None = None,
) -> Dataset:
    """Label `dataset` against `experts` (K for its top-K episodes, or a demo folder) into
    `out`; `on_shard(done, total)` after each shard."""
    check_target(out, overwrite)  # before the slow part: a refusal costs nothing
    labeller = Labeller.of(method, params)  # a bad param fails before anything is read
    spec = ExpertSpec.parse(experts, rank_by)
    expert_data = select_experts(read_dataset(dataset), spec)
    shards = shard_paths(dataset) if get_labeller(method).per_shard else [None]
    parts = []
    for shard in shards:
        parts.append(label_shard(dataset, shard, expert_data, labeller))
        if on_shard is not None:
            on_shard(len(parts), len(shards))
    return merge_labels(dataset, parts, out, labeller, spec.describe(), overwrite=overwrite)


def merge_reports(reports: list[dict]) -> dict:
    """Shard reports combined: counts add up, lists concatenate, maxima take the max."""
    merged: dict = {}
    for report in reports:
        for key, value in report.items():
            if key not in merged:
                merged[key] = value
            elif key.startswith("max_"):
                merged[key] = max(merged[key], value)
            elif isinstance(value, list) and key.endswith("_counts"):
                longest = max(len(merged[key]), len(value))
                merged[key] = [sum(v[i] if i < len(v) else 0 for v in (merged[key], value)) for i in range(longest)]
            elif isinstance(value, list):
                merged[key] = merged[key] + value
            elif isinstance(value, (int, float)) and not isinstance(value, bool):
                merged[key] = merged[key] + value
    return merged
