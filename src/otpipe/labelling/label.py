"""Label a whole dataset and write the result: what `otpipe label` does.

The flow does the same in pieces (one task per shard, then `write_labelled`), so
both paths write identical labelled datasets.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from otpipe.data.experts import ExpertSpec, select_experts
from otpipe.data.schema import Dataset, read_dataset, write_dataset
from otpipe.labelling.quality import label_quality
from otpipe.labelling.registry import get_labeller, labelled_table


def write_labelled(source: Dataset, rewards: np.ndarray, out: str | Path, labeller: Mapping[str, Any], overwrite: bool = False) -> Dataset:
    """`source` with its rewards replaced by `rewards`; records the labeller and,
    where the source had rewards, how well the labels correlate with them."""
    table = labelled_table(source, rewards)
    meta = source.meta
    meta.labeller = dict(labeller)
    if source.labelled:
        meta.extra["label_quality"] = label_quality(rewards, source.column("reward"), source.column("episode_id"))
    return write_dataset(out, table, meta, overwrite=overwrite)


def label_dataset(
    dataset: str | Path,
    out: str | Path,
    *,
    method: str = "ot",
    experts: str | int = 1,
    params: Mapping[str, Any] | None = None,
    rank_by: str = "return",
    overwrite: bool = False,
) -> Dataset:
    if Path(out).exists() and not overwrite:
        raise FileExistsError(f"{out}: already exists (pass overwrite to replace it)")
    source = read_dataset(dataset)
    labeller = get_labeller(method)
    spec = ExpertSpec.parse(experts, rank_by)
    expert_data = select_experts(source, spec)
    labels = labeller(source, expert_data, dict(params or {}))
    info = {"method": method, "params": dict(params or {}), "experts": spec.describe(), "source_dataset": str(dataset), "report": labels.info}
    return write_labelled(source, labels.rewards, out, info, overwrite=overwrite)
