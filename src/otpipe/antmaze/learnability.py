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
action, and its data's expected action reaches 12.5 % of umaze's goals (docs/benchmarks.md).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from otpipe.antmaze import generate
from otpipe.antmaze.controller import controller_input
from otpipe.nn.numpy_policy import NumpyPolicy

EXPECTED = "expected action"
SAMPLES = 16  # draws per expected action


def expected_action(controller: NumpyPolicy, samples: int = SAMPLES) -> generate.Behaviour:
    """The collector's action averaged over `samples` draws of the controller's noise."""

    def act(obs, waypoint, rng):
        mean, log_std = controller.mean_and_log_std(controller_input(obs, waypoint))
        eps = rng.standard_normal((samples, *mean.shape))
        return np.clip(np.tanh(mean + np.exp(log_std) * eps), -1.0, 1.0).mean(axis=0)

    return act


def ways_of_acting(controller: NumpyPolicy, samples: int = SAMPLES) -> dict[str, generate.Behaviour]:
    return {
        "collector": generate.controller_behaviour(controller),
        "mean action": lambda obs, waypoint, rng: controller.mean_action(controller_input(obs, waypoint)),
        EXPECTED: expected_action(controller, samples),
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
