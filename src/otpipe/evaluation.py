"""Roll a policy out in its gymnasium env and score it in D4RL's normalised units.

A locomotion episode scores its return; an AntMaze episode (and one of the AntMaze
controller's training env) scores 1 if the ant reached the goal at any step, else 0, so
that with D4RL's AntMaze references (0 and 1) the normalized score is the success rate
x 100 and `EvalResult` is one shape for both."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from otpipe.envs import env_family, env_info, make_env, normalized_score
from otpipe.families import SETTINGS

# An action function maps one observation (obs_dim,) to one action (act_dim,).
ActionFn = Callable[[np.ndarray], np.ndarray]

EVAL_SEED_OFFSET = 1_000_000  # evaluation seeds never coincide with data-collection seeds


def default_eval_episodes(env_id: str) -> int:
    """Episodes per evaluation where the caller names none: the IQL paper's 10 for
    locomotion, 100 for AntMaze, whose 0/1 episode scores need more episodes for the
    same precision (`otpipe.families`)."""
    return SETTINGS[env_family(env_id)].eval_episodes


@dataclasses.dataclass(frozen=True)
class EvalResult:
    env_id: str
    returns: tuple[float, ...]
    lengths: tuple[int, ...]
    ref_min_score: float
    ref_max_score: float

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std_return(self) -> float:
        return float(np.std(self.returns))

    @property
    def normalized_score(self) -> float:
        return float(normalized_score(self.mean_return, self.ref_min_score, self.ref_max_score))

    @property
    def normalized_std(self) -> float:
        return float(100.0 * self.std_return / (self.ref_max_score - self.ref_min_score))

    def as_dict(self) -> dict:
        return {
            "env_id": self.env_id,
            "episodes": len(self.returns),
            "mean_return": self.mean_return,
            "std_return": self.std_return,
            "normalized_score": self.normalized_score,
            "normalized_std": self.normalized_std,
            "returns": list(self.returns),
            "lengths": list(self.lengths),
        }


def rollout_returns(
    env_id: str, policy: ActionFn, episodes: int, seed: int = 0, starter: ActionFn | None = None, start_steps: int = 0
):
    """Each episode's score (the return, or for AntMaze and the ant controller the success) and length.

    With a `starter`, it acts the first `start_steps` steps of every episode and `policy`
    the rest: whether a policy fails from the reset state or later (`benchmarks.handover`)."""
    scored_by_success = env_info(env_id).scored_by_success
    env = make_env(env_id)
    returns, lengths = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * 10_000 + i)
        total, steps, done, reached = 0.0, 0, False, False
        while not done:
            acting = starter if starter is not None and steps < start_steps else policy
            action = np.clip(np.asarray(acting(obs.astype(np.float32))), -1.0, 1.0)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            reached = reached or bool(info.get("success", False))
            steps += 1
            done = terminated or truncated
        returns.append(float(reached) if scored_by_success else total)
        lengths.append(steps)
    env.close()
    return returns, lengths


def evaluate(
    env_id: str,
    policy: ActionFn,
    episodes: int = 10,
    seed: int = 0,
    starter: ActionFn | None = None,
    start_steps: int = 0,
) -> EvalResult:
    """`episodes` rollouts of `policy` (after `starter`'s first `start_steps` steps, if
    given: `rollout_returns`); their returns must be finite (a score never is NaN)."""
    if int(episodes) < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    info = env_info(env_id)
    returns, lengths = rollout_returns(info.env_id, policy, episodes, seed, starter, start_steps)
    if not np.all(np.isfinite(returns)):
        raise ValueError(f"{env_id}: a rollout's return is not finite ({returns}); the policy's actions are not usable")
    return EvalResult(info.env_id, tuple(returns), tuple(lengths), info.ref_min_score, info.ref_max_score)
