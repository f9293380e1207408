"""The expert demonstrations a method is labelled against: top-K episodes, or a demo dataset."""

from __future__ import annotations

from pathlib import Path

from tasks.caching import cached_step


@cached_step("select_experts")
def select_experts(out: Path, dataset: Path, top_k: int | None, demo: Path | None, rank_by: str) -> str:
    """The expert demos as a dataset: the top-K episodes of `dataset`, or the `demo` dataset."""
    from otpipe.data.experts import ExpertSpec
    from otpipe.data.experts import select_experts as select
    from otpipe.data.schema import read_dataset, write_dataset

    if not out.exists():
        experts = select(
            read_dataset(dataset), ExpertSpec(top_k=None if demo else top_k, demo_path=demo, rank_by=rank_by)
        )
        write_dataset(out, experts.table, experts.meta)
    return str(out)
