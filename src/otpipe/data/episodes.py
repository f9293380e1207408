"""Where episodes begin and end in flat transition arrays (the D4RL convention)."""

from __future__ import annotations

import numpy as np

JUMP_TOLERANCE = 1e-6


def episode_ends(
    observations: np.ndarray,
    next_observations: np.ndarray | None,
    terminals: np.ndarray,
    timeouts: np.ndarray,
) -> np.ndarray:
    """Boolean mask of the last transition of each episode.

    An episode ends at a terminal, at a timeout, at the last row, or where the next
    row does not continue this one (`|obs[i+1] - next_obs[i]| > 1e-6`), which is how
    D4RL files that dropped some timeouts still split correctly.
    """
    n = len(observations)
    ends = np.asarray(terminals, bool) | np.asarray(timeouts, bool)
    if next_observations is not None and n > 1:
        jump = np.abs(observations[1:] - next_observations[:-1]).max(axis=1) > JUMP_TOLERANCE
        ends[:-1] |= jump
    if n:
        ends[-1] = True
    return ends


def ids_and_steps(ends: np.ndarray, first_id: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """`episode_id` (int64) and `step` (int32) columns from an episode-end mask."""
    ends = np.asarray(ends, bool)
    starts = np.concatenate([[True], ends[:-1]]) if len(ends) else np.zeros(0, bool)
    episode_id = np.cumsum(starts) - 1 + first_id
    start_index = np.flatnonzero(starts)
    step = np.arange(len(ends)) - np.repeat(start_index, np.diff(np.append(start_index, len(ends))))
    return episode_id.astype(np.int64), step.astype(np.int32)
