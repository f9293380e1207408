"""How well labels track the true rewards, where a dataset has them."""

from __future__ import annotations

import numpy as np
import polars as pl


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    if len(a) < 2 or np.std(a) == 0 or np.std(b) == 0:
        return None  # undefined, not zero
    return float(np.corrcoef(a, b)[0, 1])


def label_quality(labels: np.ndarray, true: np.ndarray, episode_id: np.ndarray) -> dict:
    """Pearson correlation of labels with true rewards per step and per episode return."""
    frame = pl.DataFrame({"episode_id": episode_id, "label": labels, "true": true})
    returns = frame.group_by("episode_id").agg(pl.col("label").sum(), pl.col("true").sum())
    return {
        "step_correlation": _corr(np.asarray(labels, float), np.asarray(true, float)),
        "return_correlation": _corr(returns["label"].to_numpy(), returns["true"].to_numpy()),
        "label_mean": float(np.mean(labels)),
        "label_std": float(np.std(labels)),
        "label_min": float(np.min(labels)),
        "label_max": float(np.max(labels)),
    }
