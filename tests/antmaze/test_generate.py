import json

import numpy as np
import pytest
from typer.testing import CliRunner

from otpipe import policies
from otpipe.antmaze import generate
from otpipe.antmaze.controller import GOAL_INPUT_NORM
from otpipe.antmaze.env import make_antmaze
from otpipe.antmaze.maze import U_MAZE
from otpipe.antmaze.rewards import GOAL_RADIUS
from otpipe.cli import app
from otpipe.data.generate import default_transitions, make_dataset
from otpipe.data.schema import read_dataset
from tests.helpers import write_random_policy

UMAZE_PATH = [(1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 2), (3, 1)]  # start to evaluation goal


def exact_umaze(max_episode_steps: int):
    """The umaze collector env with gymnasium-robotics' start and goal jitter off: the ant
    starts on the start cell's centre and the evaluation goal is the goal cell's centre."""
    env = make_antmaze("AntMaze_UMaze-v5", max_episode_steps=max_episode_steps, terminate_at_goal=False)
    env.unwrapped.position_noise_range = 0.0
    return env


def teleporter(env, stride: float = 0.6):
    """A 'perfect' controller: it moves the torso `stride` metres toward the waypoint each
    step (and stills the ant), then steps with zero torques."""
    ant = env.unwrapped.ant_env

    def act(obs, waypoint, rng):
        qpos, qvel = ant.data.qpos.copy(), np.zeros(ant.model.nv)
        offset = np.asarray(waypoint) - qpos[:2]
        distance = np.linalg.norm(offset)
        qpos[:2] += offset * min(1.0, stride / max(distance, 1e-9))
        ant.set_state(qpos, qvel)
        return np.zeros(8)

    return act


@pytest.fixture
def controller_dir(tmp_path):
    write_random_policy(tmp_path, generate.CONTROLLER, env="AntGoalReaching-v0", hidden=(8, 8))
    return tmp_path


def test_a_perfect_controller_follows_the_waypoints_and_its_rows_are_labelled_as_d4rl_v2():
    spec = generate.dataset_spec("antmaze-umaze")
    env = exact_umaze(90)
    collected = generate.collect(spec, teleporter(env), transitions=90, seed=0, episode_steps=90, env=env)
    eval_goal = spec.eval_goal()
    np.testing.assert_allclose(collected["goal"], np.tile(eval_goal, (90, 1)), atol=1e-6)  # umaze: one goal cell
    cells = [U_MAZE.xy_to_cell(xy) for xy in collected["next_observation"][:, :2]]
    assert [c for i, c in enumerate(cells) if i == 0 or c != cells[i - 1]] == UMAZE_PATH

    rows, reaching = generate.d4rl_rows(collected, eval_goal, time_limit=90)
    near = np.linalg.norm(rows["next_observation"][:, :2] - eval_goal, axis=1) <= GOAL_RADIUS
    assert near.any() and not near[:10].any()
    np.testing.assert_array_equal(rows["reward"], near.astype(np.float32))  # by where the step arrives
    np.testing.assert_array_equal(rows["terminal"], near)
    # the collector does not stop at the goal; each terminal ends one of the contract's episodes
    assert rows["episode_id"][-1] == near.sum() - (1 if near[-1] else 0)
    assert reaching == {
        "collector_episodes": 1,
        "reached_eval_goal": 1.0,
        "time_limit": 90,
        "reached_eval_goal_in_time": 1.0,
        "reached_own_goal": 1.0,
    }
    # an evaluation that stops one step before the first arrival counts it as a failure
    first_arrival = int(np.flatnonzero(near)[0])
    for limit, in_time in ((first_arrival, 0.0), (first_arrival + 1, 1.0)):
        assert generate.d4rl_rows(collected, eval_goal, time_limit=limit)[1]["reached_eval_goal_in_time"] == in_time


def test_rewards_are_against_the_evaluation_goal_not_the_episode_goal():
    spec = generate.dataset_spec("antmaze-umaze-diverse")
    env = exact_umaze(70)
    collected = generate.collect(spec, teleporter(env, stride=1.0), transitions=210, seed=2, episode_steps=70, env=env)
    rows, reaching = generate.d4rl_rows(collected, spec.eval_goal(), spec.time_limit)
    assert reaching["collector_episodes"] == 3 and reaching["reached_own_goal"] == 1.0
    own_goal_far = np.linalg.norm(collected["goal"] - spec.eval_goal(), axis=1) > 2.0
    assert own_goal_far.any()
    parked = own_goal_far & (np.linalg.norm(collected["next_observation"][:, :2] - collected["goal"], axis=1) < 0.1)
    assert parked.any() and (rows["reward"][parked] == 0).all()
    rollouts_with_reward = {int(r) for r in collected["rollout"][rows["reward"] > 0]}
    assert reaching["reached_eval_goal"] == len(rollouts_with_reward) / 3
    assert reaching["reached_eval_goal_in_time"] == reaching["reached_eval_goal"]  # 70-step rollouts, limit 700


def test_play_and_diverse_goals_and_starts():
    for name, spec in generate.DATASETS.items():
        goals, starts = spec.goal_cells(), spec.start_cells()
        assert all(spec.maze.is_free(c) for c in (*goals, *starts)), name
        if spec.random_goals:
            assert set(goals) == set(spec.maze.free_cells())
        else:
            assert set(goals) == set(generate.PLAY_GOAL_CELLS[spec.maze.name])
        play_goals = set(generate.PLAY_GOAL_CELLS[spec.maze.name])
        if name == "antmaze-umaze":
            assert starts == (spec.maze.start_cell,)
        else:  # D4RL's multistart: anywhere but its map's goal cells
            assert set(starts) == set(spec.maze.free_cells()) - play_goals
    medium = generate.dataset_spec("antmaze-medium-play")
    assert medium.maze.goal_cell not in medium.goal_cells()  # D4RL's play goals miss the evaluation goal there
    assert not set(medium.start_cells()) & set(medium.goal_cells())
    with pytest.raises(ValueError, match="antmaze-medium-diverse"):
        generate.dataset_spec("antmaze-medium")


def test_episodes_are_cut_by_the_time_limit_and_the_budget(tmp_path, controller_dir):
    ds = generate.make_antmaze_dataset(
        "antmaze-umaze", tmp_path / "d", transitions=250, seed=1, policy_dir=controller_dir, episode_steps=100
    )
    assert ds.meta.env_id == "AntMaze_UMaze-v5" and (ds.meta.obs_dim, ds.meta.act_dim) == (29, 8)
    assert ds.meta.transitions == 250 and ds.meta.source["policies"] == {"controller": "fake-0"}
    assert ds.meta.source["waypoint_norm"] == GOAL_INPUT_NORM
    # a random network does not walk 24 m: nothing reaches a goal, so only the time limit cuts
    assert ds.episode_bounds()[2].tolist() == [100, 100, 50]
    assert np.flatnonzero(ds.column("timeout")).tolist() == [99, 199, 249] and not ds.column("terminal").any()
    assert ds.meta.source["goal_reaching"] == {
        "collector_episodes": 3,
        "reached_eval_goal": 0.0,
        "time_limit": 700,
        "reached_eval_goal_in_time": 0.0,
        "reached_own_goal": 0.0,
    }
    goals = ds.column("goal")
    assert {U_MAZE.xy_to_cell(g) for g in goals} == {U_MAZE.goal_cell}
    assert len(np.unique(goals[:100], axis=0)) == 1 and not np.array_equal(goals[0], goals[100])  # one per episode
    actions = ds.column("action")
    assert actions.min() >= -1.0 and actions.max() <= 1.0 and (np.abs(actions) == 1.0).any()  # noise, clipped
    info = read_dataset(tmp_path / "d")
    np.testing.assert_array_equal(info.column("next_observation")[:99], info.column("observation")[1:100])


def test_same_seed_same_bytes_other_seed_other_data(tmp_path, controller_dir):
    policy_dir = controller_dir
    made = {
        key: make_dataset("antmaze-medium-diverse", tmp_path / key, transitions=120, seed=seed, policy_dir=policy_dir)
        for key, seed in (("a", 5), ("b", 5), ("c", 6))
    }
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert files and all((tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes() for f in files)
    assert not np.array_equal(made["a"].column("action"), made["c"].column("action"))
    assert default_transitions("antmaze-medium-diverse") == 1_000_000


def test_data_make_refuses_without_a_shipped_controller(tmp_path, monkeypatch):
    monkeypatch.setattr(policies, "POLICY_DIR", tmp_path / "none")
    result = CliRunner().invoke(app, ["data", "make", "antmaze-umaze", "--out", str(tmp_path / "d")])
    assert result.exit_code == 2
    line = " ".join(result.output.split())
    assert "antmaze-controller.safetensors is missing" in line
    assert "otpipe policy train AntGoalReaching-v0" in line and "otpipe policy ship" in line
    assert not (tmp_path / "d").exists()


def test_data_make_and_info_show_how_often_goals_were_reached(tmp_path, controller_dir, monkeypatch):
    monkeypatch.setattr(policies, "POLICY_DIR", controller_dir)
    runner = CliRunner()
    out = tmp_path / "d"
    made = runner.invoke(app, ["data", "make", "antmaze-umaze", "--out", str(out), "--transitions", "40"])
    assert made.exit_code == 0, made.output
    info = json.loads(runner.invoke(app, ["data", "info", str(out), "--json"]).stdout)
    assert info["goal_reaching"]["collector_episodes"] == 1 and info["transitions"] == 40
    table = runner.invoke(app, ["data", "info", str(out)])
    assert "goal reaching" in table.output and "evaluation goal" in table.output
