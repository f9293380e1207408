"""How a weighted fit's weights spread over its rows: how many rows it learns from.

IQL's actor and DemoDICE's both fit the data's actions weighted by an exponential of an
advantage; `spread` measures weights of either (`benchmarks.iql_weights`,
`benchmarks.demodice_weights`). DemoDICE divides its weights by their batch's mean, so a
row's pull on the fit is not its weight over the whole data's: `batch_normalised` gives
the share each row has of the fit over many batches.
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


def batch_normalised(weights: np.ndarray, batch_size: int, batches: int = 2000, seed: int = 0) -> dict:
    """What a fit that divides each batch's weights by their sum learns from, batches drawn
    uniformly with replacement: every row's expected share of the fit,
    `p_i ~ w_i E[1 / (w_i + S)]` with `S` the sum of `batch_size - 1` other draws (a row
    that outweighs the rest carries its own batches, not the whole fit), and the median
    over batches of a batch's effective sample as a fraction of the batch.

    `E` is estimated from `batches` sampled batches (seeded), evaluated on a log grid of
    the weights' range and interpolated (it is smooth and decreasing in `w_i`)."""
    w = np.asarray(weights, np.float64)
    positive = w > 0  # exp(A - max A) underflows to 0 far below the max: those rows weigh nothing
    if not (np.all(np.isfinite(w)) and np.all(w >= 0) and positive.any()):
        raise ValueError("batch_normalised: weights must be finite and non-negative, and one of them positive")
    drawn = w[np.random.default_rng(seed).integers(0, w.size, (batches, batch_size))]
    others = drawn[:, 1:].sum(1)
    grid = np.geomspace(w[positive].min(), w.max(), 257)
    expected = (1.0 / (grid[:, None] + others[None, :])).mean(1)
    shares = np.zeros_like(w)
    shares[positive] = w[positive] * np.interp(np.log(w[positive]), np.log(grid), expected)
    sums = drawn.sum(1)
    batch_ess = sums[sums > 0] ** 2 / (drawn[sums > 0] ** 2).sum(1) / batch_size  # a batch of zeros fits nothing
    return {"shares": shares / shares.sum(), "batch_effective_fraction": float(np.median(batch_ess))}
