"""otpipe's AntMaze envs: gymnasium-robotics' AntMaze v5 set up as D4RL's evaluation envs.

| otpipe env id       | maze (D4RL's name)     | time limit | the D4RL datasets it stands for                 |
|---------------------|------------------------|------------|-------------------------------------------------|
| `AntMaze_UMaze-v5`  | umaze (U_MAZE)         | 700        | antmaze-umaze-v0/v2, antmaze-umaze-diverse-v0/v2 |
| `AntMaze_Medium-v5` | medium (BIG_MAZE)      | 1000       | antmaze-medium-play-v0/v2, -medium-diverse-v0/v2 |
| `AntMaze_Large-v5`  | large (HARDEST_MAZE)   | 1000       | antmaze-large-play-v0/v2, -large-diverse-v0/v2   |

D4RL's play and diverse datasets of one maze share one evaluation env (its `*_TEST` map:
the ant starts in the top-left cell, the goal is one fixed cell), so one id stands for
both; gymnasium-robotics' `_Diverse_G`/`_Diverse_GR` maps sample goals and starts, which
is how data is collected, not how D4RL evaluates.

What the wrapper makes of gymnasium-robotics' env (docs/methods.md#antmaze):

- the observation is D4RL's flat 29 values: the torso's x, y (`achieved_goal`), then
  gymnasium-robotics' 27-d `observation` (the rest of qpos and all of qvel, without
  contact forces); the goal is not in it, as in D4RL's evaluation envs;
- each reset puts the goal in the maze's evaluation goal cell and the ant in its start
  cell (gymnasium-robotics moves both by up to a quarter cell, 1 m, in x and y); a caller's
  `options` (`goal_cell`, `reset_cell`) override them;
- the reward is D4RL's sparse 1.0 within 0.5 of the goal (gymnasium-robotics uses 0.45),
  `info["success"]` says the same, and the episode ends there as D4RL's evaluation
  episodes do (`terminate_at_goal=False` keeps it going, for data collection);
- `info["goal"]` is the episode's goal (x, y).

The ant itself is gymnasium's Ant-v5 (MuJoCo 0.05 s a step), not D4RL's mujoco-py ant
(0.1 s a step, other actuator gains): scores are comparable in kind, not step for step.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
from pathlib import Path

import gymnasium as gym
import numpy as np

from otpipe.antmaze.maze import LARGE_MAZE, MEDIUM_MAZE, U_MAZE, Maze
from otpipe.antmaze.rewards import goal_reached

OBS_DIM = 29  # torso x, y + qpos[2:15] + qvel[:14]
ACT_DIM = 8


@dataclasses.dataclass(frozen=True)
class AntMazeSpec:
    env_id: str  # gymnasium-robotics' id
    maze: Maze
    max_episode_steps: int  # D4RL's eval envs' limits, which gymnasium-robotics registers too
    d4rl_datasets: tuple[str, ...]

    @property
    def family(self) -> str:
        """The D4RL name's prefix (`antmaze-umaze`), as otpipe's locomotion families are named."""
        return f"antmaze-{self.maze.name}"


ANTMAZE_SPECS: dict[str, AntMazeSpec] = {
    s.env_id: s
    for s in (
        AntMazeSpec("AntMaze_UMaze-v5", U_MAZE, 700, ("antmaze-umaze", "antmaze-umaze-diverse")),
        AntMazeSpec("AntMaze_Medium-v5", MEDIUM_MAZE, 1000, ("antmaze-medium-play", "antmaze-medium-diverse")),
        AntMazeSpec("AntMaze_Large-v5", LARGE_MAZE, 1000, ("antmaze-large-play", "antmaze-large-diverse")),
    )
}


@functools.cache
def register_gymnasium_robotics() -> None:
    """Register gymnasium-robotics' envs with gymnasium (its import does it). The import
    prints a notice about its Adroit envs on stderr, which would land in every command's
    output; nothing otpipe uses is concerned, so it is swallowed."""
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics
    gym.register_envs(gymnasium_robotics)


def antmaze_spec(env_id: str) -> AntMazeSpec:
    try:
        return ANTMAZE_SPECS[env_id]
    except KeyError:
        raise ValueError(f"unknown AntMaze env id {env_id!r}; otpipe's are {sorted(ANTMAZE_SPECS)}") from None


class FlatAntMaze(gym.Wrapper):
    """gymnasium-robotics' dict-observation AntMaze as D4RL's flat, fixed-goal eval env."""

    def __init__(self, env: gym.Env, maze: Maze, terminate_at_goal: bool = True):
        super().__init__(env)
        self.maze = maze
        self.terminate_at_goal = terminate_at_goal
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)

    def reset(self, *, seed=None, options=None):
        cells = {"goal_cell": self.maze.goal_cell, "reset_cell": self.maze.start_cell} | dict(options or {})
        obs, info = self.env.reset(seed=seed, options=cells)
        return self._flat(obs), self._info(info, obs)

    def step(self, action):
        # The inner reward and success use gymnasium-robotics' radius; D4RL's replace them.
        obs, _, terminated, truncated, info = self.env.step(action)
        info = self._info(info, obs)
        terminated = bool(terminated or (self.terminate_at_goal and info["success"]))
        return self._flat(obs), float(info["success"]), terminated, truncated, info

    @staticmethod
    def _flat(obs: dict) -> np.ndarray:
        return np.concatenate([obs["achieved_goal"], obs["observation"]])

    @staticmethod
    def _info(info: dict, obs: dict) -> dict:
        success = bool(goal_reached(obs["achieved_goal"], obs["desired_goal"]))
        return {**info, "success": success, "goal": obs["desired_goal"].copy()}


def make_antmaze(env_id: str, *, max_episode_steps: int | None = None, terminate_at_goal: bool = True) -> gym.Env:
    """One of otpipe's AntMaze envs (`ANTMAZE_SPECS`), with its time limit unless
    `max_episode_steps` says otherwise."""
    spec = antmaze_spec(env_id)
    register_gymnasium_robotics()
    inner = gym.make(
        env_id,
        max_episode_steps=max_episode_steps or spec.max_episode_steps,
        include_cfrc_ext_in_observation=False,  # D4RL's ant observation has no contact forces
        continuing_task=True,  # the wrapper decides when an episode ends at the goal
        reset_target=False,  # one goal per episode, as D4RL evaluates
    )
    # gymnasium-robotics writes the maze's MJCF to the temporary folder and never removes
    # it (a file per env: a grid leaves thousands); the model is loaded from it already.
    Path(inner.unwrapped.tmp_xml_file_path).unlink(missing_ok=True)
    return FlatAntMaze(inner, spec.maze, terminate_at_goal)
