"""The goal-reaching ant controller: the env it is trained in and the input it reads.

D4RL's AntMaze data came from a goal-reaching SAC ant policy steered through the maze by
waypoints (docs/methods.md#antmaze-data-generation). otpipe trains its own in
`AntGoalReaching-v0`, registered here with gymnasium so that `otpipe policy train
AntGoalReaching-v0` trains it with the project's SAC like any other env:

- the body is gymnasium's Ant-v5, the same model gymnasium-robotics' AntMaze v5 puts in the
  maze (no walls here: open ground);
- a target is drawn around the ant in D4RL's disk (`goal_reaching_env.disk_goal_sampler`:
  uniform angle, radius uniform up to 10), here from 1 m out so that no target counts as
  reached where the ant stands;
- the observation (29 values) is the ant's 27-d state (qpos[2:15], qvel[:14]: no x, y) and
  the target relative to the torso, turned into the torso's heading frame (x ahead, y to
  its left). D4RL's goal-reaching env gave it in the world frame, which asks the policy to
  work out its own heading from the torso's quaternion; in its own frame "the target is
  ahead" is one gait whichever way the ant faces. (What made SAC walk was the reward's
  weight, below: with weight 1 it stood still with either frame; weight 5 was run with
  this frame only.);
- the reward is Ant-v5's own with its forward velocity replaced by the velocity toward the
  target (progress, m/s) weighted by `PROGRESS_WEIGHT` (5), plus its healthy reward and
  control and contact costs. D4RL's was
  the negative distance; with Ant-v5's unhealthy termination an all-negative reward makes
  falling over the quickest way to stop losing reward, and the generator always asks for a
  target at a fixed distance (`controller_input`), i.e. for a heading to walk at speed,
  which is what progress rewards;
- within 0.5 of the target (`info["success"]`) a new target is drawn around the ant, so an
  episode teaches turning toward new headings, as waypoints demand; 1000 steps, D4RL's
  generator's episode length; Ant-v5 ends it early when the ant is unhealthy (flipped).

Its evaluation scores an episode 1 when the ant reached at least one target
(`EnvInfo.scored_by_success`), so the normalized score is a success rate in percent.

No policy is loaded here (this module sits below the data layer); the generator loads the
shipped controller and feeds it `controller_input(maze_observation, waypoint)`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from otpipe.antmaze.rewards import goal_reached

ENV_ID = "AntGoalReaching-v0"
OBS_DIM, ACT_DIM = 29, 8  # the ant's 27-d state + the relative target; Ant's 8 torques
MAX_EPISODE_STEPS = 1000  # D4RL's generator's `--max_episode_steps` default
TARGET_RADIUS = (1.0, 10.0)  # D4RL's disk of radius 10, without the innermost metre
# The progress term's weight in the reward. Ant-v5's forward reward has 1, and with 1 here
# SAC kept to standing (the healthy reward, little control cost): walking at 1 m/s pays
# about what its control cost takes. With 5 it walked to its targets: 0.06 m/s toward them
# and a first success rate of 20 % at 125k steps, where weight 1 had 0.016 m/s and none at
# 225k (docs/methods.md#antmaze-data-generation).
PROGRESS_WEIGHT = 5.0
# The length the relative waypoint is rescaled to before the controller sees it. D4RL's
# generator rescaled to 10 ("normalize the norm of the relative goals to in-distribution
# values") for its controller. This one was trained on targets 1-10 m out, each walked to
# within 0.5 m, so it mostly saw near ones: the median distance over its open-ground steps
# is 3.2 m by its mean action (`learnability.target_distances`; 3.3 m at a constant speed),
# and 10 m is the edge of what it saw. Fed 10, its deterministic action stalls in the maze
# (stands still mid-corridor for hundreds of steps); fed the in-distribution median it
# walks, and that deterministic action is what an offline learner fits
# (docs/benchmarks.md#antmaze-how-learnable-the-generated-data-is).
GOAL_INPUT_NORM = 3.0


def heading(quaternion) -> np.ndarray:
    """The yaw (radians about the vertical) of MuJoCo quaternions (w, x, y, z) on the last axis."""
    w, x, y, z = np.moveaxis(np.asarray(quaternion, np.float64), -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def to_heading_frame(vector, yaw) -> np.ndarray:
    """World-frame planar vectors (x, y on the last axis) as seen by a body turned by `yaw`."""
    vector = np.asarray(vector, np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * vector[..., 0] + s * vector[..., 1], c * vector[..., 1] - s * vector[..., 0]], axis=-1)


def controller_input(maze_observation: np.ndarray, waypoint, norm: float = GOAL_INPUT_NORM) -> np.ndarray:
    """The controller's 29 inputs from an AntMaze observation (D4RL's 29-d layout: torso x, y,
    then qpos[2:] with the torso's quaternion at 3:7, then qvel) and the waypoint (x, y) it
    should head for: the ant's state without x, y, then the waypoint relative to the torso
    scaled to `norm` (as D4RL's generator did, to its own value) in the torso's heading frame."""
    obs = np.asarray(maze_observation, np.float32)
    if obs.shape[-1] != OBS_DIM:
        raise ValueError(f"an AntMaze observation has {OBS_DIM} values, got shape {obs.shape}")
    relative = np.asarray(waypoint, np.float32) - obs[..., :2]
    length = np.linalg.norm(relative, axis=-1, keepdims=True)
    # A waypoint exactly under the torso has no direction: it is passed on unscaled (zero).
    scaled = np.where(length > 0, relative / np.maximum(length, 1e-12) * norm, relative)
    ahead = to_heading_frame(scaled, heading(obs[..., 3:7]))
    return np.concatenate([obs[..., 2:], ahead.astype(np.float32)], axis=-1)


def progress_reward(xy_before, xy_after, target, dt: float) -> float:
    """How fast the torso closed on the target during the step (m/s; negative moving away)."""
    before = np.linalg.norm(np.asarray(target) - np.asarray(xy_before))
    after = np.linalg.norm(np.asarray(target) - np.asarray(xy_after))
    return float((before - after) / dt)


class GoalReachingAnt(gym.Env):
    """Ant-v5 on open ground rewarded for walking to a target drawn around it (see the module)."""

    metadata = {"render_modes": []}

    def __init__(self, progress_weight: float = PROGRESS_WEIGHT, **ant_kwargs):
        from gymnasium.envs.mujoco.ant_v5 import AntEnv  # MuJoCo only when the env is made

        self.ant = AntEnv(
            exclude_current_positions_from_observation=False,  # the torso x, y, to aim from
            include_cfrc_ext_in_observation=False,  # D4RL's ant state has no contact forces
            **ant_kwargs,
        )
        self.action_space = self.ant.action_space
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        self.target = np.zeros(2)
        self.progress_weight = float(progress_weight)

    @property
    def xy(self) -> np.ndarray:
        return self.ant.data.qpos[:2].copy()

    def _draw_target(self) -> np.ndarray:
        angle = self.np_random.uniform(0.0, 2 * np.pi)
        radius = self.np_random.uniform(*TARGET_RADIUS)
        return self.xy + radius * np.array([np.cos(angle), np.sin(angle)])

    def _observation(self, ant_obs: np.ndarray) -> np.ndarray:
        # ant_obs is qpos (x, y, z, the torso's quaternion, 8 joints) then qvel
        return np.concatenate([ant_obs[2:], to_heading_frame(self.target - ant_obs[:2], heading(ant_obs[3:7]))])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        ant_obs, info = self.ant.reset(seed=seed)
        self.target = self._draw_target()
        return self._observation(ant_obs), {**info, "success": False, "target": self.target.copy()}

    def step(self, action):
        xy_before = self.xy
        ant_obs, _, terminated, _, info = self.ant.step(action)
        progress = progress_reward(xy_before, ant_obs[:2], self.target, self.ant.dt)
        reward = self.progress_weight * progress + info["reward_survive"] + info["reward_ctrl"] + info["reward_contact"]
        success = bool(goal_reached(ant_obs[:2], self.target))
        info = {**info, "reward_progress": progress, "success": success, "target": self.target.copy()}
        if success:
            self.target = self._draw_target()
        return self._observation(ant_obs), float(reward), bool(terminated), False, info

    def close(self):
        self.ant.close()


def register() -> None:
    """Make `AntGoalReaching-v0` known to gymnasium (idempotent; no MuJoCo import)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point=f"{__name__}:GoalReachingAnt", max_episode_steps=MAX_EPISODE_STEPS)
