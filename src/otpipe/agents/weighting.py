"""How a weighted fit's weights spread over its rows: how many rows it learns from.

IQL's actor and DemoDICE's both fit the data's actions weighted by an exponential of an
advantage; `spread` measures weights of either (`benchmarks.iql_weights`,
`benchmarks.demodice_weights`).
"""

from __future__ import annotations

import numpy as np


def spread(weights: np.ndarray, top: float = 0.05) -> dict[str, float]:
    """The effective sample size as a fraction of the rows ((sum w)^2 / sum w^2 / n: 1 when
    all weigh the same, 1/n when one row carries all) and the share of the weight that the
    heaviest `top` fraction of rows carries."""
    w = np.asarray(weights, np.float64)
    heaviest = np.sort(w)[::-1][: max(1, int(round(top * w.size)))]
    return {
        "effective_fraction": float(w.sum() ** 2 / (w**2).sum() / w.size),
        "top_share": float(heaviest.sum() / w.sum()),
    }
