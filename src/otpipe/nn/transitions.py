"""A dataset as the row arrays learners train on: float32 columns, masks, scaled rewards.

`labelled_transitions` is what the reward-learning learners (IQL, TD3+BC) read;
`state_actions` what behaviour cloning reads; `episode_starts` the first state of
every episode (DemoDICE's initial-state distribution).
"""

from __future__ import annotations

import numpy as np

# "locomotion": r * 1000 / (max - min episode return); "antmaze": r - 1; "none": r as it is.
REWARD_SCALINGS = ("locomotion", "antmaze", "none")


def check_reward_scaling(reward_scaling: str) -> None:
    if reward_scaling not in REWARD_SCALINGS:
        raise ValueError(f"reward_scaling={reward_scaling!r}; expected one of {REWARD_SCALINGS}")


def locomotion_reward_scale(dataset) -> float:
    """IQL's locomotion factor 1000 / (max - min episode return)."""
    returns = dataset.episode_returns()["return"].to_numpy()
    spread = float(returns.max() - returns.min())
    if not np.isfinite(spread) or spread <= 0:
        raise ValueError(
            f"{dataset.path}: every episode has the same return ({float(returns[0])}), so the locomotion "
            "reward scaling 1000 / (max - min return) is undefined; use reward_scaling='none'"
        )
    return 1000.0 / spread


def labelled_transitions(
    dataset, reward_scaling: str, action_clip: float, reward_bias: float = 0.0, centre: bool = False
) -> dict[str, np.ndarray]:
    """Rewards scaled, then (with `centre`) less their mean over the rows, then shifted by
    `reward_bias`; `mask = 1 - terminal`; actions clipped to +-`action_clip`.  (OTR on
    AntMaze: its labels scaled as locomotion rewards are, then shifted by -2:
    docs/methods.md#antmaze-settings.)

    Centring is for labels with a large constant part: TD3+BC's lambda = alpha / mean |Q|
    shrinks with it, and its actor with it to a copy of the data's actions
    (docs/methods.md#td3bc).

    Timeouts keep `mask = 1`: a time limit is no end of the MDP, so its value bootstraps.
    """
    if not dataset.labelled:
        raise ValueError(f"{dataset.path}: dataset is unlabelled; label it first")
    check_reward_scaling(reward_scaling)
    reward = dataset.column("reward").astype(np.float32)
    if reward_scaling == "locomotion":
        reward = reward * np.float32(locomotion_reward_scale(dataset))
    elif reward_scaling == "antmaze":
        reward = reward - np.float32(1.0)
    if centre:
        reward = reward - np.float32(reward.mean(dtype=np.float64))
    reward = reward + np.float32(reward_bias)
    return {
        "observation": dataset.column("observation").astype(np.float32),
        "action": np.clip(dataset.column("action"), -action_clip, action_clip).astype(np.float32),
        "reward": reward.astype(np.float32),
        "mask": 1.0 - dataset.column("terminal").astype(np.float32),
        "next_observation": dataset.column("next_observation").astype(np.float32),
    }


def configured_transitions(dataset, cfg) -> dict[str, np.ndarray]:
    """`labelled_transitions` with a reward learner's config's settings (IQL's, TD3+BC's):
    the one place their reward fields are read."""
    return labelled_transitions(
        dataset, cfg.reward_scaling, cfg.action_clip, cfg.reward_bias, centre=cfg.centre_rewards
    )


def state_actions(dataset) -> dict[str, np.ndarray]:
    return {key: dataset.column(key).astype(np.float32) for key in ("observation", "action")}


def episode_starts(dataset) -> np.ndarray:
    _, starts, _ = dataset.episode_bounds()
    return dataset.column("observation")[starts]
