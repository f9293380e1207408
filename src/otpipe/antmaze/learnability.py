"""How learnable an AntMaze controller's data is: its success rate in the evaluation env
when it acts three ways, from the dataset's start cells to its goal with D4RL's waypoint
planner, within the evaluation's time limit (700 steps on umaze).

- `collector`: what the data records, the controller's sampled action plus D4RL's action
  noise (`generate.controller_behaviour`);
- `mean action`: the controller's deterministic action, tanh of its mean;
- `expected action`: the collector's expected action given the state and the waypoint,
  E[clip(tanh(mean + std * eps))] over `samples` draws (the action noise has mean 0).
  A deterministic offline policy that fits the data's actions (BC, or IQL's
  advantage-weighted regression at a flat advantage) converges to this, without even
  knowing the waypoint, so it bounds what such a policy can score on the data.

The controller's own training env (open ground, one target at a time) says none of this:
in 90 % of its open-ground episodes the shipped controller reaches a target by its mean
action. What it does say is how far away its targets were (`target_distances`), the
waypoint length the generator should feed it (`controller.GOAL_INPUT_NORM`): fed D4RL's 10,
the shipped controller's expected action reached 12.5 % of umaze's goals in 40 episodes;
fed its own median distance, 3 m, 57.5 % (docs/benchmarks.md#antmaze-how-learnable-the-generated-data-is).
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from otpipe.antmaze import generate
from otpipe.antmaze.controller import ENV_ID, GOAL_INPUT_NORM, controller_input, register
from otpipe.antmaze.maze import next_waypoint
from otpipe.data.schema import GOAL_COLUMN, Dataset
from otpipe.nn.numpy_policy import NumpyPolicy

EXPECTED = "expected action"
SAMPLES = 16  # draws per expected action


def expected_action(
    controller: NumpyPolicy, samples: int = SAMPLES, waypoint_norm: float = GOAL_INPUT_NORM
) -> generate.Behaviour:
    """The collector's action averaged over `samples` draws of the controller's noise."""

    def act(obs, waypoint, rng):
        mean, log_std = controller.mean_and_log_std(controller_input(obs, waypoint, waypoint_norm))
        eps = rng.standard_normal((samples, *mean.shape))
        return np.clip(np.tanh(mean + np.exp(log_std) * eps), -1.0, 1.0).mean(axis=0)

    return act


def ways_of_acting(
    controller: NumpyPolicy, samples: int = SAMPLES, waypoint_norm: float = GOAL_INPUT_NORM
) -> dict[str, generate.Behaviour]:
    return {
        "collector": generate.controller_behaviour(controller, waypoint_norm=waypoint_norm),
        "mean action": lambda obs, waypoint, rng: controller.mean_action(
            controller_input(obs, waypoint, waypoint_norm)
        ),
        EXPECTED: expected_action(controller, samples, waypoint_norm),
    }


def success_rates(
    name: str, acting: dict[str, generate.Behaviour], episodes: int, seed: int = 0, env_factory: Callable | None = None
) -> dict[str, dict]:
    """Per way of acting, `d4rl_rows`' goal-reaching record of `episodes` episodes of the
    evaluation's time limit, each way from the same seed (so the same starts)."""
    spec = generate.dataset_spec(name)
    out = {}
    for label, behaviour in acting.items():
        env = env_factory() if env_factory else None
        rows = generate.collect(
            spec, behaviour, episodes * spec.time_limit, seed, episode_steps=spec.time_limit, env=env
        )
        out[label] = generate.d4rl_rows(rows, spec.eval_goal(), spec.time_limit)[1]
    return out


def target_distances(controller: NumpyPolicy, episodes: int, seed: int = 0, steps: int | None = None) -> np.ndarray:
    """The distance from the torso to the target at every step of `episodes` open-ground
    episodes of the controller's training env (`AntGoalReaching-v0`) by its mean action:
    the distances its training saw, which the maze's rescaled waypoint should look like."""
    register()
    env = gym.make(ENV_ID, max_episode_steps=steps) if steps else gym.make(ENV_ID)
    distances = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed * 1_000_003 + episode)
        done = False
        while not done:
            distances.append(float(np.linalg.norm(obs[-2:])))  # the target in the heading frame
            obs, _, terminated, truncated, _ = env.step(controller.mean_action(np.asarray(obs, np.float32)))
            done = terminated or truncated
    env.close()
    return np.asarray(distances)


def policy_fit(
    policy: NumpyPolicy, controller: NumpyPolicy, dataset: Dataset, rows: int = 5000, seed: int = 0
) -> dict[str, float]:
    """How closely a learnt policy's deterministic action follows the collector's expected
    action on `rows` of the dataset's states drawn at random. The waypoint is the planner's
    (without its noise) toward each row's collector goal (`goal` column): what the collector
    aimed for there. Returns the mean |difference| per joint, their correlation, and the mean
    |action| of each (a learnt policy that only shrinks the expected action still walks; one
    that is off by as much as the data's noise need not)."""
    spec = generate.dataset_spec(dataset.meta.name)
    rng = np.random.default_rng(seed)
    picked = rng.choice(dataset.meta.transitions, size=min(rows, dataset.meta.transitions), replace=False)
    observations = dataset.column("observation")[picked].astype(np.float32)
    goals = dataset.column(GOAL_COLUMN)[picked]
    expected = expected_action(controller)

    def waypoint(obs, goal):
        try:
            return next_waypoint(spec.maze, obs[:2], spec.maze.xy_to_cell(goal), goal_xy=goal)
        except ValueError:  # the torso over a wall cell: head for the goal itself
            return goal

    target = np.stack([expected(obs, waypoint(obs, goal), rng) for obs, goal in zip(observations, goals)])
    learnt = np.stack([policy.mean_action(obs) for obs in observations])
    return {
        "rows": int(picked.size),
        "mean_abs_difference": float(np.abs(learnt - target).mean()),
        "correlation": float(np.corrcoef(learnt.ravel(), target.ravel())[0, 1]),
        "mean_abs_policy": float(np.abs(learnt).mean()),
        "mean_abs_expected": float(np.abs(target).mean()),
    }
