import json
import types

import numpy as np
import pytest

from otpipe.agents import behaviour
from otpipe.agents.behaviour import shortlist
from otpipe.antmaze import learnability
from otpipe.antmaze.controller import (
    ENV_ID,
    GOAL_INPUT_NORM,
    PROGRESS_WEIGHT,
    TARGET_RADIUS,
    controller_input,
    heading,
    progress_reward,
    to_heading_frame,
)
from otpipe.envs import check_env_id, env_info, make_env
from otpipe.evaluation import EvalResult, evaluate
from otpipe.nn.numpy_policy import load_sac_actor
from tests.helpers import write_random_policy


@pytest.fixture
def env():
    env = make_env(ENV_ID)
    yield env
    env.close()


def place(env, xy, velocity=(0.0, 0.0)):
    """Teleport the ant's torso to `xy` with planar velocity `velocity`, legs as they are."""
    ant = env.unwrapped.ant
    qpos, qvel = ant.data.qpos.copy(), np.zeros(ant.model.nv)
    qpos[:2], qvel[:2] = xy, velocity
    ant.set_state(qpos, qvel)


def test_the_controller_env_is_a_gymnasium_env_otpipe_knows():
    info = env_info(ENV_ID)
    assert check_env_id(ENV_ID) == ENV_ID
    assert (info.obs_dim, info.act_dim, info.scored_by_success) == (29, 8, True)


def yaw_quaternion(yaw):
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])  # MuJoCo's (w, x, y, z)


def test_heading_is_the_yaw_of_the_torso_quaternion_and_the_heading_frame_turns_with_it():
    for yaw in (0.0, 0.5, np.pi / 2, -2.0, 3.0):
        assert heading(yaw_quaternion(yaw)) == pytest.approx(yaw)
    np.testing.assert_allclose(to_heading_frame([1.0, 0.0], 0.0), [1.0, 0.0])
    np.testing.assert_allclose(to_heading_frame([1.0, 0.0], np.pi / 2), [0.0, -1.0], atol=1e-12)  # now on its right
    np.testing.assert_allclose(to_heading_frame([0.0, 2.0], np.pi / 2), [2.0, 0.0], atol=1e-12)  # now ahead
    np.testing.assert_allclose(np.linalg.norm(to_heading_frame([[3.0, 4.0]], [1.2]), axis=-1), [5.0])


def test_observation_is_the_ant_state_without_xy_then_the_target_ahead_of_the_torso(env):
    obs, info = env.reset(seed=3)
    ant = env.unwrapped.ant
    assert obs.shape == (29,)
    np.testing.assert_allclose(obs[:13], ant.data.qpos[2:15])
    np.testing.assert_allclose(obs[13:27], ant.data.qvel[:14])
    relative = info["target"] - ant.data.qpos[:2]
    np.testing.assert_allclose(obs[27:], to_heading_frame(relative, heading(ant.data.qpos[3:7])))
    assert TARGET_RADIUS[0] <= np.linalg.norm(obs[27:]) <= TARGET_RADIUS[1] + 0.2  # drawn around the reset noise
    # Turned a quarter left, the same target is seen a quarter further to the right.
    qpos = ant.data.qpos.copy()
    qpos[3:7] = yaw_quaternion(heading(qpos[3:7]) + np.pi / 2)
    ant.set_state(qpos, ant.data.qvel.copy())
    turned, *_ = env.step(np.zeros(8))
    ahead, left = obs[27:]
    np.testing.assert_allclose(turned[27:], [left, -ahead], atol=0.05)  # it moved a little in the step


def test_targets_are_drawn_around_the_ant_in_every_direction():
    env = make_env(ENV_ID)
    offsets = np.array([env.reset(seed=s)[0][27:] for s in range(40)])
    env.close()
    distances = np.linalg.norm(offsets, axis=1)
    assert distances.min() >= TARGET_RADIUS[0] - 0.2 and distances.max() <= TARGET_RADIUS[1] + 0.2
    assert (offsets[:, 0] > 0).any() and (offsets[:, 0] < 0).any() and (offsets[:, 1] < 0).any()


def test_walking_toward_the_target_is_rewarded_and_away_from_it_is_not(env):
    obs, info = env.reset(seed=0)
    target = info["target"]
    xy = env.unwrapped.xy
    heading = (target - xy) / np.linalg.norm(target - xy)
    place(env, xy, velocity=3.0 * heading)
    _, toward, _, _, step_info = env.step(np.zeros(8))
    assert step_info["reward_progress"] > 1.0
    assert toward == pytest.approx(
        PROGRESS_WEIGHT * step_info["reward_progress"]
        + step_info["reward_survive"]
        + step_info["reward_ctrl"]
        + step_info["reward_contact"]
    )
    env.reset(seed=0)
    place(env, xy, velocity=-3.0 * heading)
    _, away, _, _, step_info = env.step(np.zeros(8))
    assert step_info["reward_progress"] < -1.0 and away < toward - 2.0


def test_progress_reward_is_the_closing_speed():
    assert progress_reward([0, 0], [0.1, 0], [5, 0], dt=0.05) == pytest.approx(2.0)
    assert progress_reward([0, 0], [0, 0.1], [-5, 0], dt=0.05) == pytest.approx(-0.02, abs=0.01)  # sideways: ~0


def test_next_to_the_target_is_a_success_and_a_new_target_is_drawn(env):
    obs, info = env.reset(seed=1)
    target = info["target"]
    place(env, target + [2.0, 0.0])  # far: no success
    _, _, _, _, far = env.step(np.zeros(8))
    assert not far["success"]
    place(env, target + [0.2, 0.0])
    obs, _, _, _, near = env.step(np.zeros(8))
    assert near["success"]
    new_target = env.unwrapped.target
    assert np.linalg.norm(new_target - target) > 0.5 and np.linalg.norm(obs[27:]) >= TARGET_RADIUS[0] - 0.1


def test_an_episode_scores_its_success_not_its_return():
    # Standing still collects Ant's healthy reward (~1 a step) but reaches no target (>= 1 m away).
    result = evaluate(ENV_ID, lambda obs: np.zeros(8), episodes=1)
    assert result.returns == (0.0,) and result.lengths == (1000,)


def test_controller_input_from_a_maze_observation_and_a_waypoint():
    obs = np.arange(29, dtype=np.float32)
    obs[:2], obs[3:7] = (0.0, 1.0), yaw_quaternion(0.0)  # torso at (0, 1), facing +x
    x = controller_input(obs, [3.0, 5.0])
    np.testing.assert_array_equal(x[:27], obs[2:])
    np.testing.assert_allclose(x[27:], np.array([3.0, 4.0]) / 5.0 * GOAL_INPUT_NORM, rtol=1e-6)
    np.testing.assert_array_equal(controller_input(obs, [0.0, 1.0])[27:], [0.0, 0.0])  # no direction: zero
    obs[3:7] = yaw_quaternion(np.pi / 2)  # facing +y: the waypoint (3, 4) away is ahead and to the right
    ahead = controller_input(obs, [3.0, 5.0], norm=10.0)[27:]
    np.testing.assert_allclose(ahead, np.array([4.0, -3.0]) * 2.0, atol=1e-5)
    batch = controller_input(np.stack([obs, obs]), [[3.0, 5.0], [0.0, 0.0]])
    assert batch.shape == (2, 29) and batch.dtype == np.float32
    with pytest.raises(ValueError, match="29"):
        controller_input(np.zeros(27), [0.0, 0.0])


def test_ship_shortlists_the_latest_of_equally_successful_controllers():
    history = [{"step": s, "normalized_score": v} for s, v in [(25, 60.0), (50, 100.0), (75, 100.0), (100, 90.0)]]
    assert shortlist(history, "controller", size=3) == [75, 50, 100]
    assert shortlist(history, "expert", size=1) == [50]  # unchanged for the locomotion levels


def test_the_maze_not_open_ground_picks_the_controller(tmp_path, monkeypatch):
    # open ground: (step, success %); the maze: the data's expected action's umaze success %
    open_ground = {25: 60.0, 50: 95.0, 75: 100.0, 100: 90.0, 125: 95.0, 150: 85.0}
    maze = {50: 20.0, 75: 5.0, 100: 20.0, 125: 10.0}
    (tmp_path / "history.jsonl").write_text(
        "".join(json.dumps({"step": s, "normalized_score": v}) + "\n" for s, v in open_ground.items())
    )
    for step in open_ground:
        write_random_policy(tmp_path / "snapshots", f"step_{step:09d}", seed=step, hidden=(8,), env=ENV_ID)
    step_of = lambda policy: policy.metadata["seed"]  # noqa: E731
    monkeypatch.setattr(behaviour, "own_env_score", lambda policy, episodes: open_ground[step_of(policy)])
    monkeypatch.setattr(behaviour, "maze_success", lambda policy, episodes: maze[step_of(policy)])
    best, selection = behaviour.choose(tmp_path, "controller")
    assert set(selection["normalized_scores"]) == {50, 75, 100, 125, 150}  # five shortlisted
    assert set(selection["maze"]["success"]) == {50, 75, 100, 125}  # those meeting the 90 % target
    assert best == 100  # the maze's best, the later of two equals; open ground's best was 75
    assert selection["maze"]["dataset"] == "antmaze-umaze" and selection["maze"]["acting_by"] == "expected action"

    # Shipping copies that snapshot and keeps both sets of numbers in its record.
    (tmp_path / "progress.json").write_text(json.dumps({"step": 150}))
    reported = EvalResult(ENV_ID, (1.0, 0.0), (400, 1000), 0.0, 1.0)
    monkeypatch.setattr(behaviour, "evaluate", lambda env_id, policy, episodes, seed: reported)
    record = behaviour.ship(tmp_path, "antmaze", "controller", tmp_path / "out", command="otpipe policy train ...")
    shipped = tmp_path / "out" / "antmaze-controller.safetensors"
    assert record["snapshot_step"] == 100 and load_sac_actor(shipped).metadata["seed"] == 100
    on_disk = json.loads(shipped.with_suffix(".json").read_text())
    assert on_disk["selection"]["maze"]["success"] == {"50": 20.0, "75": 5.0, "100": 20.0, "125": 10.0}
    assert (
        on_disk["selection"]["normalized_scores"]["150"] == 85.0 and on_disk["evaluation"]["normalized_score"] == 50.0
    )


def test_maze_success_rolls_the_expected_action_out_in_umaze_and_gives_percent(tmp_path, monkeypatch):
    controller = load_sac_actor(write_random_policy(tmp_path, "step_000000001", hidden=(8,), env=ENV_ID))
    calls = []

    def rates(name, acting, episodes, seed):
        calls.append((name, sorted(acting), episodes, seed))
        return {"expected action": {"reached_eval_goal_in_time": 0.25}}

    monkeypatch.setattr(learnability, "success_rates", rates)
    assert behaviour.maze_success(controller, episodes=4) == 25.0
    assert calls == [("antmaze-umaze", ["expected action"], 4, behaviour.SELECTION_SEED)]


def test_the_progress_term_is_weighted_by_progress_weight():
    from otpipe.antmaze.controller import GoalReachingAnt

    rewards = {}
    for weight in (1.0, 5.0):
        env = GoalReachingAnt(progress_weight=weight)
        _, info = env.reset(seed=0)
        xy = env.xy
        place(
            types.SimpleNamespace(unwrapped=env),
            xy,
            velocity=3.0 * (info["target"] - xy) / np.linalg.norm(info["target"] - xy),
        )
        _, reward, _, _, step = env.step(np.zeros(8))
        rewards[weight] = reward - step["reward_survive"] - step["reward_ctrl"] - step["reward_contact"]
        env.close()
    assert rewards[1.0] > 1.0 and rewards[5.0] == pytest.approx(5.0 * rewards[1.0])
