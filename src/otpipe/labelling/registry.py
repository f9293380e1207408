"""Every labeller behind one call: rewards for the rows of a dataset (shard).

A labeller maps `(dataset, experts, params) -> Labels`: one float32 reward per row
in table order, plus a JSON-able `info` record (e.g. OT's convergence report).
Labellers that work per episode or per row (OT, PWIL, SEABO, UDS) label any shard
independently, which is what lets the flow map them over episode shards.  ORIL does
not: its discriminator is trained on the unlabeled states it is given, so each shard
would get a discriminator of its own.

Each labeller lives in its own module (`uds`, `oril`, `pwil`, `seabo`, with a pure
function on arrays and the adapter registered here); they are imported on first use.
"""

from __future__ import annotations

import dataclasses
import importlib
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


def config_from_params(method: str, config_class: type, params: Mapping[str, Any]):
    """`config_class(**params)`, refusing keys that are not its fields by name."""
    known = {f.name for f in dataclasses.fields(config_class)}
    unknown = set(params) - known
    if unknown:
        raise ValueError(f"labeller {method!r}: unknown parameters {sorted(unknown)}; known: {sorted(known)}")
    return config_class(**params)


def true_rewards(dataset: Dataset, experts: Dataset, params: Mapping[str, Any]) -> Labels:
    """The ground-truth baseline: the dataset's own rewards."""
    if params:
        raise ValueError(f"labeller 'true' takes no parameters, got {sorted(params)}")
    if not dataset.labelled:
        raise DatasetError(dataset.path or dataset.meta.name, "labeller 'true' needs a dataset with rewards")
    return Labels(dataset.column("reward").astype(np.float32))


def ot_labeller(dataset: Dataset, experts: Dataset, params: Mapping[str, Any]) -> Labels:
    from otpipe.labelling.ot import OTConfig, ot_label_dataset

    result = ot_label_dataset(dataset, experts, config_from_params("ot", OTConfig, params))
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


def _imported_on_call(module: str, name: str) -> Labeller:
    """`otpipe.labelling.<module>.<name>`, imported when first called (the modules import
    `Labels` from here, so importing them at the top would be circular)."""

    def labeller(dataset: Dataset, experts: Dataset, params: Mapping[str, Any]) -> Labels:
        return getattr(importlib.import_module(f"otpipe.labelling.{module}"), name)(dataset, experts, params)

    labeller.__name__ = labeller.__qualname__ = name
    return labeller


LABELLERS: dict[str, Labeller] = {
    "true": true_rewards,
    "ot": ot_labeller,
    "uds": _imported_on_call("uds", "uds_labeller"),
    "oril": _imported_on_call("oril", "oril_labeller"),
    "pwil": _imported_on_call("pwil", "pwil_labeller"),
    "seabo": _imported_on_call("seabo", "seabo_labeller"),
}


# Labellers that must see the whole dataset at once (they fit a model to it).
WHOLE_DATASET = frozenset({"oril"})


def labels_per_shard(name: str) -> bool:
    """Whether `name` labels any episode shard on its own (so shards can be mapped)."""
    get_labeller(name)
    return name not in WHOLE_DATASET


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
