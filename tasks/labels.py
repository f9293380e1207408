"""Labels: one task per episode shard, then the merge into the labelled dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tasks.caching import cached_step

LABELS_FILE = "labels.parquet"


@cached_step("label_shard")
def label_shard(out: Path, dataset: Path, shard: Path | None, experts: Path, labeller: Any) -> str:
    """The labels of one shard's rows (every row for `shard=None`): `out/labels.parquet`."""
    from otpipe.data.schema import read_dataset
    from otpipe.labelling.label import label_shard as label
    from otpipe.labelling.label import write_label_table

    if not (out / LABELS_FILE).exists():
        write_label_table(label(dataset, shard, read_dataset(experts), labeller), out / LABELS_FILE)
    return str(out)


@cached_step("merge_labels")
def merge_labels(out: Path, dataset: Path, labels: list[Path], experts: Path, labeller: Any, experts_info: dict) -> str:
    """The labelled dataset: `dataset`'s rows with `reward` = the labels (+ `true_reward`)."""
    import pyarrow.parquet as pq

    from otpipe.labelling.label import merge_labels as merge

    if not out.exists():
        merge(
            dataset,
            [pq.read_table(Path(p) / LABELS_FILE) for p in labels],
            out,
            labeller,
            {**experts_info, "dataset": str(experts)},
        )
    return str(out)
