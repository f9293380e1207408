"""AntMaze episodes score their success, so the normalized score is the success rate x 100."""

from __future__ import annotations

import numpy as np
import pytest

from otpipe import evaluation
from otpipe.antmaze.env import make_antmaze
from otpipe.evaluation import default_eval_episodes, evaluate
from tests.helpers import teleport_ant

UMAZE = "AntMaze_UMaze-v5"
HORIZON = 12


class ScriptedVisit:
    """A policy that stands still, and in the episodes it is told to, carries the ant
    onto the goal at step 3 and off it again at step 5 (the score must see a success
    the episode's last step does not)."""

    def __init__(self, env, visit_in_episode):
        self.env, self.visit_in_episode = env, visit_in_episode
        self.episode, self.step = -1, 0

    def __call__(self, obs):
        if self.step == 0:
            self.episode += 1
        if self.visit_in_episode[self.episode]:
            goal = self.env.unwrapped.goal
            if self.step == 3:
                teleport_ant(self.env, goal)
            elif self.step == 5:
                teleport_ant(self.env, goal + (3.0, 0.0))
        self.step = (self.step + 1) % HORIZON
        return np.zeros(8, np.float32)


@pytest.fixture
def tiny_horizon_env(monkeypatch):
    """The evaluation's env, on a short horizon and kept going at the goal, handed to the policy."""
    env = make_antmaze(UMAZE, max_episode_steps=HORIZON, terminate_at_goal=False)
    monkeypatch.setattr(evaluation, "make_env", lambda env_id: env)
    return env


def test_score_is_the_success_rate_times_100(tiny_horizon_env):
    visits = [True, False, True, True, False]
    result = evaluate(UMAZE, ScriptedVisit(tiny_horizon_env, visits), episodes=len(visits))
    assert result.returns == (1.0, 0.0, 1.0, 1.0, 0.0)  # not the 2 steps of reward each visit earned
    assert result.lengths == (HORIZON,) * len(visits)
    assert result.normalized_score == pytest.approx(60.0)
    assert result.as_dict()["normalized_score"] == pytest.approx(60.0)


def test_standing_still_far_from_the_goal_scores_zero(tiny_horizon_env):
    result = evaluate(UMAZE, ScriptedVisit(tiny_horizon_env, [False] * 3), episodes=3)
    assert result.returns == (0.0, 0.0, 0.0)
    assert result.normalized_score == 0.0


def test_an_evaluation_episode_ends_at_the_goal():
    env = make_antmaze(UMAZE)  # evaluation's own env: D4RL's eval episodes end on success
    policy = ScriptedVisit(env, [True])
    obs, _ = env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated) and steps < 10:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        steps += 1
    assert (steps, reward, terminated, info["success"]) == (4, 1.0, True, True)


def test_default_evaluation_episodes_per_family():
    assert default_eval_episodes(UMAZE) == 100
    assert default_eval_episodes("AntMaze_Large-v5") == 100
    assert default_eval_episodes("Hopper-v5") == 10
    assert default_eval_episodes("Ant-v5") == 10


@pytest.mark.parametrize(("env_id", "asked", "rolled"), [(UMAZE, None, 100), ("Hopper-v5", None, 10), (UMAZE, 3, 3)])
def test_evaluating_a_run_defaults_to_its_familys_episodes(monkeypatch, env_id, asked, rolled):
    import types

    from otpipe.agents import train

    seen = {}
    policy = types.SimpleNamespace(metadata={"env_id": env_id}, mean_action=lambda obs: obs)
    monkeypatch.setattr(train, "load_policy", lambda run: policy)
    monkeypatch.setattr(train, "evaluate", lambda env, act, episodes, seed: seen.setdefault("episodes", episodes))
    train.evaluate_run("a-run", episodes=asked)
    assert seen["episodes"] == rolled
