"""Every labeller behind one call: rewards for the rows of a dataset (shard).

A labeller maps `(dataset, experts, params) -> Labels`: one float32 reward per row
in table order, plus a JSON-able `info` record (e.g. OT's convergence report).  Labellers that work per episode (OT, PWIL, SEABO) label any shard
independently, which is what lets the flow map them over episode shards.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import pyarrow as pa

from otpipe.data.schema import Dataset, DatasetError



@dataclasses.dataclass(frozen=True)
class Labels:
    rewards: np.ndarray
    info: dict = dataclasses.field(default_factory=dict)


Labeller = Callable[[Dataset, Dataset, Mapping[str, Any]], Labels]


def true_rewards(dataset: Dataset, experts: Dataset, params: Mapping[str, Any]) -> Labels:
    """The ground-truth baseline: the dataset's own rewards."""
    if params:
        raise ValueError(f"labeller 'true' takes no parameters, got {sorted(params)}")
    if not dataset.labelled:
        raise DatasetError(dataset.path or dataset.meta.name, "labeller 'true' needs a dataset with rewards")
    return Labels(dataset.column("reward").astype(np.float32))


def ot_labeller(dataset: Dataset, experts: Dataset, params: Mapping[str, Any]) -> Labels:
    from otpipe.labelling.ot import OTConfig, ot_label_dataset

    known = {f.name for f in dataclasses.fields(OTConfig)}
    unknown = set(params) - known
    if unknown:
        raise ValueError(f"labeller 'ot': unknown parameters {sorted(unknown)}; known: {sorted(known)}")
    result = ot_label_dataset(dataset, experts, OTConfig(**params))
    result.warn_if_not_converged()
    ids = dataset.episode_bounds()[0]
    info = {
        "episodes": len(ids),
        "not_converged_episodes": [int(ids[i]) for i in np.atleast_1d(result.not_converged)],
        "max_iterations_used": int(np.max(result.iterations)),
        "max_marginal_error": float(np.max(result.marginal_error)),
        "chosen_expert_counts": np.bincount(result.chosen_expert).tolist(),
    }
    return Labels(result.flat_rewards(), info)


LABELLERS: dict[str, Labeller] = {"true": true_rewards, "ot": ot_labeller}


def get_labeller(name: str) -> Labeller:
    if name not in LABELLERS:
        raise KeyError(f"unknown labeller {name!r}; choose one of {sorted(LABELLERS)}")
    return LABELLERS[name]


def labelled_table(dataset: Dataset, rewards: np.ndarray) -> pa.Table:
    """The dataset's table with `reward` replaced by the labels and the original kept
    as `true_reward` where the source had rewards."""
    rewards = np.asarray(rewards, np.float32)
    if rewards.shape != (dataset.table.num_rows,):
        raise ValueError(f"expected {dataset.table.num_rows} rewards, got shape {rewards.shape}")
    if not np.isfinite(rewards).all():
        raise ValueError("labels contain NaN or inf")
    table = dataset.table
    index = table.schema.get_field_index("reward")
    if dataset.labelled and "true_reward" not in table.column_names:
        table = table.append_column(pa.field("true_reward", pa.float32()), table.column("reward"))
    return table.set_column(index, pa.field("reward", pa.float32(), nullable=True), pa.array(rewards))
