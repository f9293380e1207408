"""Summary statistics of a dataset, for `otpipe data info`.

Returns and normalized scores are the true rewards' only: for a dataset labelled by
a labeller, those are in `true_reward` and the labels' returns are reported apart
(`labels`), never run through the environment's normalisation.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from otpipe.data.schema import Dataset, read_dataset, read_meta, read_parquet, shard_paths
from otpipe.envs import env_family, normalized_score


def dataset_info(path: str | Path) -> dict:
    dataset = read_dataset(path)
    meta = dataset.meta
    lengths = dataset.episode_bounds()[2]
    info = {
        "path": str(Path(path)),
        "name": meta.name,
        "env_id": meta.env_id,
        "episodes": meta.episodes,
        "transitions": meta.transitions,
        "obs_dim": meta.obs_dim,
        "act_dim": meta.act_dim,
        "labelled": dataset.labelled,
        "episode_length": {"mean": float(lengths.mean()), "min": int(lengths.min()), "max": int(lengths.max())},
        "terminals": int(dataset.column("terminal").sum()),
        "timeouts": int(dataset.column("timeout").sum()),
        "returns": None,
        "normalized_returns": None,
        "labels": None,
        # generated AntMaze data: how often its collector episodes reached the goals
        "goal_reaching": meta.source.get("goal_reaching"),
    }
    true_column = _true_reward_column(dataset)
    if true_column is not None:
        stats = _stats(dataset.episode_returns(true_column)["return"].to_numpy())
        info["returns"] = stats
        if meta.ref_min_score is not None and meta.ref_max_score is not None:
            info["normalized_returns"] = {
                k: float(normalized_score(v, meta.ref_min_score, meta.ref_max_score))
                for k, v in stats.items()
                if k != "std"
            }
    if meta.labeller and dataset.labelled:
        info["labels"] = {
            "labeller": meta.labeller.get("method"),
            "return": _stats(dataset.episode_returns()["return"].to_numpy()),
            "step_correlation": (meta.extra.get("label_quality") or {}).get("step_correlation"),
            "return_correlation": (meta.extra.get("label_quality") or {}).get("return_correlation"),
        }
    return info


def _stats(returns) -> dict:
    return {
        "mean": float(returns.mean()),
        "min": float(returns.min()),
        "max": float(returns.max()),
        "std": float(returns.std()),
    }


def _true_reward_column(dataset: Dataset) -> str | None:
    """Where the true rewards are: `true_reward` beside labels, else `reward` unless a
    labeller wrote it; None where every reward is missing."""
    if dataset.meta.labeller:
        column = "true_reward" if "true_reward" in dataset.table.column_names else None
    else:
        column = "reward" if dataset.labelled else None
    if column is None or dataset.table.column(column).null_count:
        return None
    return column


def behaviour_score(path: str | Path) -> float | None:
    """The dataset's own score on the scale its policies are scored on: the mean normalized
    episode return, or for a goal-reaching dataset (AntMaze) its success rate x 100; None
    without rewards or the environment's reference scores.

    A goal-reaching dataset's success rate is the fraction of its collector episodes that
    reached the evaluation goal within the evaluation's time limit, which generated data
    records (`goal_reaching`; data made before it was recorded: within the collector's
    longer episodes). Its
    contract episodes cannot give it: they end at every goal-reaching step (D4RL's
    terminals), so most of them are one step at the goal, and their mean return is near 1
    whatever the collector did. Without the record (an imported file) it is None.

    Reads the two columns it needs, not the dataset: the flow asks on every run,
    cached or not, of a dataset its preparing task has validated already.
    """
    meta = read_meta(path)
    if meta.ref_min_score is None or meta.ref_max_score is None:
        return None
    if env_family(meta.env_id) == "antmaze":  # scored by success (custom envs are locomotion's)
        reaching = meta.source.get("goal_reaching") or {}
        rate = reaching.get("reached_eval_goal_in_time", reaching.get("reached_eval_goal"))
        return None if rate is None else 100.0 * rate
    column = "true_reward" if meta.labeller else "reward"
    shards = shard_paths(path)
    if column not in pq.read_schema(shards[0]).names:
        return None
    table = pa.concat_tables([read_parquet(f, ["episode_id", column]) for f in shards])
    if table.column(column).null_count:
        return None
    table = table.rename_columns(["episode_id", "reward"])
    mean_return = float(Dataset(meta, table, Path(path)).episode_returns()["return"].to_numpy().mean())
    return float(normalized_score(mean_return, meta.ref_min_score, meta.ref_max_score))
