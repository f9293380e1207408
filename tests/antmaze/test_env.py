"""The AntMaze wrapper: D4RL's flat observation, its fixed goal, sparse reward, success
and time limits, over gymnasium-robotics' AntMaze."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from otpipe.antmaze.env import ANTMAZE_SPECS, OBS_DIM, make_antmaze, register_gymnasium_robotics
from tests.helpers import teleport_ant

UMAZE = "AntMaze_UMaze-v5"


def raw_antmaze(env_id):
    """gymnasium-robotics' own env, as the wrapper configures it, for side-by-side checks."""
    register_gymnasium_robotics()
    return gym.make(env_id, include_cfrc_ext_in_observation=False, continuing_task=True, reset_target=False)


def test_observation_is_torso_xy_then_gymnasium_robotics_observation():
    env, raw = make_antmaze(UMAZE), raw_antmaze(UMAZE)
    maze = ANTMAZE_SPECS[UMAZE].maze
    cells = {"goal_cell": maze.goal_cell, "reset_cell": maze.start_cell}
    obs, info = env.reset(seed=5)
    raw_obs, _ = raw.reset(seed=5, options=cells)
    rng = np.random.default_rng(0)
    for _ in range(60):
        assert obs.shape == (OBS_DIM,) == env.observation_space.shape
        data = env.unwrapped.data
        np.testing.assert_array_equal(obs[:2], data.qpos[:2])  # the torso's x, y
        np.testing.assert_array_equal(obs[2:15], data.qpos[2:15])
        np.testing.assert_array_equal(obs[15:], data.qvel[:14])
        np.testing.assert_array_equal(obs[2:], raw_obs["observation"])
        np.testing.assert_array_equal(info["goal"], raw_obs["desired_goal"])
        action = rng.uniform(-1, 1, 8)
        obs, _, _, _, info = env.step(action)
        raw_obs, *_ = raw.step(action)
    assert abs(obs[0] - maze.cell_to_xy(maze.start_cell)[0]) + abs(obs[2] - 0.75) > 0.01  # the ant did move


@pytest.mark.parametrize("env_id", sorted(ANTMAZE_SPECS))
def test_reset_puts_the_ant_at_the_start_and_the_goal_in_the_evaluation_cell(env_id):
    env, maze = make_antmaze(env_id), ANTMAZE_SPECS[env_id].maze
    goals = []
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        assert maze.xy_to_cell(obs[:2]) == maze.start_cell
        assert maze.xy_to_cell(info["goal"]) == maze.goal_cell
        assert not info["success"]
        goals.append(info["goal"])
    assert len({tuple(g) for g in goals}) == 3  # gymnasium-robotics' goal noise, per reset
    obs, info = env.reset(seed=0, options={"goal_cell": maze.start_cell})
    assert maze.xy_to_cell(info["goal"]) == maze.start_cell  # a caller's cells win


@pytest.mark.parametrize(
    "env_id, limit", [("AntMaze_UMaze-v5", 700), ("AntMaze_Medium-v5", 1000), ("AntMaze_Large-v5", 1000)]
)
def test_time_limits_are_d4rls(env_id, limit):
    env = make_antmaze(env_id)
    assert env.spec.max_episode_steps == limit
    assert gym.spec(env_id).max_episode_steps == limit  # gymnasium-robotics registers the same


def test_an_episode_is_truncated_at_its_limit_without_reward():
    env = make_antmaze(UMAZE, max_episode_steps=5)
    env.reset(seed=0)
    outcomes = [env.step(np.zeros(8))[1:4] for _ in range(5)]
    assert outcomes[:4] == [(0.0, False, False)] * 4
    assert outcomes[4] == (0.0, False, True)


def test_reward_and_success_within_half_a_metre_of_the_goal():
    env, maze = make_antmaze(UMAZE), ANTMAZE_SPECS[UMAZE].maze
    far = maze.cell_to_xy(maze.start_cell)
    # 0.47 from the goal is inside D4RL's radius (0.5) and outside gymnasium-robotics' (0.45).
    for where, reached in (("goal", True), ((0.47, 0.0), True), ((0.0, -0.53), False), ("start", False)):
        _, info = env.reset(seed=2)
        target = far if where == "start" else info["goal"] + (0.0 if where == "goal" else np.array(where))
        teleport_ant(env, target)
        obs, reward, terminated, truncated, info = env.step(np.zeros(8))
        np.testing.assert_allclose(obs[:2], target, atol=1e-3)  # one step at rest moves the torso by nothing
        assert (reward, info["success"], terminated, truncated) == (float(reached), reached, reached, False)


def test_without_termination_the_episode_goes_on_at_the_goal():
    env = make_antmaze(UMAZE, terminate_at_goal=False)
    _, info = env.reset(seed=0)
    teleport_ant(env, info["goal"])
    for _ in range(3):
        _, reward, terminated, _, info = env.step(np.zeros(8))
        assert (reward, terminated, info["success"]) == (1.0, False, True)


def test_unknown_antmaze_ids_are_refused():
    with pytest.raises(ValueError, match="AntMaze_UMaze-v5"):
        make_antmaze("AntMaze_Open-v5")


def test_making_an_env_leaves_no_maze_file_in_the_temporary_folder(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where gymnasium-robotics writes its MJCF
    env = make_antmaze("AntMaze_UMaze-v5")
    env.reset(seed=0)
    env.step(env.action_space.sample())  # the model was loaded before its file went
    assert list(tmp_path.iterdir()) == []
