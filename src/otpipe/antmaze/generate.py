"""D4RL-style AntMaze datasets, collected the way D4RL's `generate_ant_maze_datasets.py` did
(docs/methods.md#antmaze-data-generation).

Each collector episode resets the maze with a start and a goal cell (`AntMazeDataset`:
a fixed start and the play goal cells, or random ones), then for `episode_steps` steps
follows the BFS planner's next waypoint (with waypoint noise, redrawn every step) toward
the episode's goal, acting with the goal-reaching controller plus Gaussian action noise
(std 0.2, clipped to the action bounds). The collector never stops at a goal. Then, as
D4RL v2's files are and as otpipe's importer reads them:

- rewards are relabelled sparse against the maze's *evaluation* goal from the next
  observations, and a terminal is the same test (D4RL's `relabel_antmaze_rewards.py`);
- the transition that reaches the time limit is a timeout (so is the last one, cut by the
  transition budget); an episode of the contract ends at a terminal or a timeout, so one
  collector episode may hold several (the importer splits D4RL's files the same way);
- `goal` is the (x, y) the ant was steering to, the collector episode's goal.

`source` in `dataset.json` records the fraction of collector episodes that reached the
evaluation goal and the fraction that reached their own goal (`goal_reaching`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from otpipe import policies, stopping
from otpipe.antmaze.controller import ENV_ID as CONTROLLER_ENV_ID
from otpipe.antmaze.controller import GOAL_INPUT_NORM, controller_input
from otpipe.antmaze.env import ANTMAZE_SPECS, make_antmaze
from otpipe.antmaze.maze import LARGE_MAZE, MEDIUM_MAZE, U_MAZE, Cell, Maze, next_waypoint
from otpipe.antmaze.rewards import goal_reached, relabel_sparse
from otpipe.data.episodes import episode_ends, ids_and_steps
from otpipe.data.schema import GOAL_COLUMN, Dataset, DatasetMeta, created_by, make_table, write_dataset
from otpipe.envs import env_info
from otpipe.io import check_target
from otpipe.nn.numpy_policy import NumpyPolicy

CONTROLLER = "antmaze-controller"  # the shipped policy's name in `otpipe.policies`
DEFAULT_TRANSITIONS = 1_000_000
# D4RL's generator: `--max_episode_steps` 1000 for every maze (no per-maze value in the script),
# and `np.random.randn(...) * 0.2` action noise under `--noisy`, which every AntMaze file used.
DEFAULT_EPISODE_STEPS = 1000
ACTION_NOISE = 0.2

# The goal cells of D4RL's data-collection maps (`maze_env.py`: U_MAZE, BIG_MAZE, HARDEST_MAZE,
# their `G` cells), in otpipe's (row, col) as drawn; the evaluation goal is one of them only in
# umaze and large.
PLAY_GOAL_CELLS: dict[str, tuple[Cell, ...]] = {
    "umaze": ((3, 1),),
    "medium": ((2, 6), (5, 1), (6, 5)),
    "large": ((1, 6), (3, 5), (3, 10), (5, 2), (7, 4), (7, 6), (7, 9)),
}


@dataclasses.dataclass(frozen=True)
class AntMazeDataset:
    """One of D4RL's AntMaze datasets: where its collector episodes start and head for."""

    name: str  # D4RL's name without its version: antmaze-medium-play
    maze: Maze
    random_goals: bool  # diverse: any free cell; else the play goal cells
    random_starts: bool  # D4RL's `--multi_start`; else the maze's start cell

    @property
    def env_id(self) -> str:
        return next(s.env_id for s in ANTMAZE_SPECS.values() if s.maze is self.maze)

    @property
    def time_limit(self) -> int:
        """The evaluation env's time limit (the collector's episodes are longer)."""
        return ANTMAZE_SPECS[self.env_id].max_episode_steps

    def goal_cells(self) -> tuple[Cell, ...]:
        return tuple(self.maze.free_cells()) if self.random_goals else PLAY_GOAL_CELLS[self.maze.name]

    def start_cells(self) -> tuple[Cell, ...]:
        """D4RL's multistart resets pick any free cell but the map's goal cells
        (`MazeEnv._get_reset_location` counts `G` as a wall)."""
        if not self.random_starts:
            return (self.maze.start_cell,)
        return tuple(c for c in self.maze.free_cells() if c not in PLAY_GOAL_CELLS[self.maze.name])

    def eval_goal(self) -> np.ndarray:
        """The rewards' goal: the centre of the evaluation goal cell, around which the
        evaluation env draws its goal each reset."""
        return self.maze.cell_to_xy(self.maze.goal_cell)


# (multistart, multigoal) as D4RL's file names say (`d4rl/locomotion/__init__.py`): umaze
# (False, False), play (True, False), diverse (True, True).
DATASETS: dict[str, AntMazeDataset] = {
    d.name: d
    for d in (
        AntMazeDataset("antmaze-umaze", U_MAZE, random_goals=False, random_starts=False),
        AntMazeDataset("antmaze-umaze-diverse", U_MAZE, random_goals=True, random_starts=True),
        AntMazeDataset("antmaze-medium-play", MEDIUM_MAZE, random_goals=False, random_starts=True),
        AntMazeDataset("antmaze-medium-diverse", MEDIUM_MAZE, random_goals=True, random_starts=True),
        AntMazeDataset("antmaze-large-play", LARGE_MAZE, random_goals=False, random_starts=True),
        AntMazeDataset("antmaze-large-diverse", LARGE_MAZE, random_goals=True, random_starts=True),
    )
}


def is_antmaze_name(name: str) -> bool:
    return name.startswith("antmaze-")


def dataset_spec(name: str) -> AntMazeDataset:
    try:
        return DATASETS[name]
    except KeyError:
        raise ValueError(f"unknown AntMaze dataset {name!r}; choose one of {', '.join(DATASETS)}") from None


# What the ant does: (29-d maze observation, waypoint (x, y), rng) -> action.
Behaviour = Callable[[np.ndarray, np.ndarray, np.random.Generator], np.ndarray]


def controller_behaviour(
    controller: NumpyPolicy, noise: float = ACTION_NOISE, waypoint_norm: float = GOAL_INPUT_NORM
) -> Behaviour:
    """D4RL's behaviour: the controller's sampled action toward the waypoint (rescaled to
    `waypoint_norm`) plus Gaussian noise. (D4RL ran rlkit's `exploration/policy`, its
    stochastic SAC policy.)"""

    def act(obs, waypoint, rng):
        features = controller_input(obs, waypoint, waypoint_norm)
        return controller.sample(features, rng) + noise * rng.standard_normal(controller.act_dim)

    return act


def load_controller(policy_dir: Path | None = None) -> NumpyPolicy:
    """The shipped controller, or a one-line refusal naming the file and how to make it."""
    path = (policy_dir or policies.POLICY_DIR) / f"{CONTROLLER}.safetensors"
    if not path.is_file():
        raise FileNotFoundError(
            f"no AntMaze controller: {path} is missing; train and ship it with "
            f"`otpipe policy train {CONTROLLER_ENV_ID} --workdir runs/{CONTROLLER} --steps 1000000` then "
            f"`otpipe policy ship runs/{CONTROLLER} --family antmaze --level controller`"
        )
    return checked_controller(policies.load(CONTROLLER, policy_dir), path)


def checked_controller(controller: NumpyPolicy, path: Path | str) -> NumpyPolicy:
    """`controller` (read from `path`) if it was trained in the controller's env."""
    if controller.metadata.get("env_id") != CONTROLLER_ENV_ID:
        raise ValueError(f"{path}: trained in {controller.metadata.get('env_id')!r}, not in {CONTROLLER_ENV_ID!r}")
    return controller


def collect(
    spec: AntMazeDataset,
    behaviour: Behaviour,
    transitions: int,
    seed: int,
    *,
    episode_steps: int = DEFAULT_EPISODE_STEPS,
    env: gym.Env | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Exactly `transitions` steps of D4RL's collector: per row the observation, action, next
    observation, the episode's goal, the collector episode (`rollout`) and whether the
    collector episode ended there (`cut`: the time limit or the budget)."""
    env = env or make_antmaze(spec.env_id, max_episode_steps=episode_steps, terminate_at_goal=False)
    rng = np.random.default_rng(seed)
    goals, starts = spec.goal_cells(), spec.start_cells()
    dims = (env.observation_space.shape[0], env.action_space.shape[0])
    out = {
        "observation": np.empty((transitions, dims[0]), np.float32),
        "action": np.empty((transitions, dims[1]), np.float32),
        "next_observation": np.empty((transitions, dims[0]), np.float32),
        GOAL_COLUMN: np.empty((transitions, 2), np.float32),
        "rollout": np.empty(transitions, np.int64),
        "cut": np.zeros(transitions, bool),
    }
    low, high = env.action_space.low, env.action_space.high
    i, rollout = 0, 0
    while i < transitions:
        goal_cell = goals[rng.integers(len(goals))]
        options = {"goal_cell": goal_cell, "reset_cell": starts[rng.integers(len(starts))]}
        obs, info = env.reset(seed=seed * 1_000_003 + rollout, options=options)
        goal, waypoint = info["goal"], None
        for t in range(episode_steps):
            try:
                waypoint = next_waypoint(spec.maze, obs[:2], goal_cell, goal_xy=goal, rng=rng)
            except ValueError:
                pass  # the torso's centre is over a wall cell (pressed into one): keep the last heading
            if waypoint is None:
                waypoint = goal
            action = np.clip(behaviour(obs, waypoint, rng), low, high)
            next_obs, _, terminated, truncated, _ = env.step(action)
            out["observation"][i], out["action"][i], out["next_observation"][i] = obs, action, next_obs
            out[GOAL_COLUMN][i], out["rollout"][i] = goal, rollout
            i += 1
            obs = next_obs
            if i % 1000 == 0:
                stopping.check(f"generating {spec.env_id}, {i:,} of {transitions:,} transitions (nothing written)")
                if on_progress:
                    on_progress(1000)
            if i == transitions or t == episode_steps - 1 or terminated or truncated:
                out["cut"][i - 1] = True
                break
        rollout += 1
    if on_progress:
        on_progress(transitions % 1000)
    env.close()
    return out


def d4rl_rows(collected: dict[str, np.ndarray], eval_goal, time_limit: int) -> tuple[dict[str, np.ndarray], dict]:
    """The contract's columns from `collect`'s rows, labelled as D4RL v2's files are, and how
    often the collector episodes reached the evaluation goal (at all, and within the
    evaluation's `time_limit` steps, the fraction a policy's success rate compares with:
    D4RL's collector episodes are 1000 steps, its umaze evaluation 700) and their own."""
    next_xy = collected["next_observation"][:, :2]
    reward = relabel_sparse(next_xy, eval_goal)
    terminal = reward > 0
    timeout = collected["cut"] & ~terminal
    ends = episode_ends(collected["observation"], collected["next_observation"], terminal, timeout)
    episode_id, step = ids_and_steps(ends)
    columns = {
        "episode_id": episode_id,
        "step": step,
        "observation": collected["observation"],
        "action": collected["action"],
        "reward": reward,
        "terminal": terminal,
        "timeout": timeout,
        "next_observation": collected["next_observation"],
        "extra": {GOAL_COLUMN: collected[GOAL_COLUMN]},
    }
    rollouts = collected["rollout"]
    own = goal_reached(next_xy, collected[GOAL_COLUMN])
    n = int(rollouts.max()) + 1
    reached_eval = np.bincount(rollouts, weights=terminal, minlength=n) > 0
    _, step_in_rollout = ids_and_steps(collected["cut"])  # a cut ends each collector episode
    in_time = np.bincount(rollouts, weights=terminal & (step_in_rollout < time_limit), minlength=n) > 0
    reached_own = np.bincount(rollouts, weights=own, minlength=n) > 0
    reaching = {
        "collector_episodes": n,
        "reached_eval_goal": float(reached_eval.mean()),
        "time_limit": int(time_limit),
        "reached_eval_goal_in_time": float(in_time.mean()),
        "reached_own_goal": float(reached_own.mean()),
    }
    return columns, reaching


def make_antmaze_dataset(
    name: str,
    out: str | Path,
    *,
    transitions: int | None = None,
    seed: int = 0,
    policy_dir: Path | None = None,
    overwrite: bool = False,
    episodes_per_shard: int = 100,
    episode_steps: int = DEFAULT_EPISODE_STEPS,
    on_progress: Callable[[int], None] | None = None,
) -> Dataset:
    """Generate the AntMaze dataset `name` (e.g. `antmaze-medium-play`) into the folder `out`."""
    spec = dataset_spec(name)
    check_target(out, overwrite)  # fail before minutes of rollouts, not after
    total = DEFAULT_TRANSITIONS if transitions is None else int(transitions)
    if total < 1 or episode_steps < 1:
        raise ValueError(f"transitions and episode_steps must be positive, got {total} and {episode_steps}")
    controller = load_controller(policy_dir)
    collected = collect(
        spec, controller_behaviour(controller), total, seed, episode_steps=episode_steps, on_progress=on_progress
    )
    columns, reaching = d4rl_rows(collected, spec.eval_goal(), spec.time_limit)
    info = env_info(spec.env_id)
    config = {"name": name, "transitions": total, "seed": seed, "episode_steps": episode_steps}
    source = {
        "kind": "generated",
        "policies": {"controller": policies.training_record(CONTROLLER, policy_dir).get("sha256")},
        "seed": seed,
        "d4rl_dataset": name,
        "episode_steps": episode_steps,
        "action_noise": ACTION_NOISE,
        "waypoint_norm": GOAL_INPUT_NORM,
        "eval_goal": [float(v) for v in spec.eval_goal()],
        "goal_reaching": reaching,
    }
    meta = DatasetMeta(
        name=name,
        env_id=info.env_id,
        obs_dim=info.obs_dim,
        act_dim=info.act_dim,
        ref_min_score=info.ref_min_score,
        ref_max_score=info.ref_max_score,
        source=source,
        created_by=created_by(config),
    )
    table = make_table(**columns)
    return write_dataset(out, table, meta, overwrite=overwrite, episodes_per_shard=episodes_per_shard)
