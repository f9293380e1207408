"""The ways an AntMaze controller acts and how often each reaches the goal, on a random
controller and a teleporting one (the benchmark rolls the shipped controller out for a minute)."""

import numpy as np

from otpipe.antmaze import generate
from otpipe.antmaze.controller import ENV_ID, TARGET_RADIUS, controller_input
from otpipe.antmaze.env import OBS_DIM
from otpipe.antmaze.learnability import (
    EXPECTED,
    expected_action,
    policy_fit,
    success_rates,
    target_distances,
    ways_of_acting,
)
from tests.antmaze.test_generate import controller_dir, exact_umaze, teleporter  # noqa: F401 (a fixture)
from tests.helpers import write_random_policy


def random_controller(tmp_path):
    write_random_policy(tmp_path, generate.CONTROLLER, env=ENV_ID, hidden=(8, 8))
    return generate.load_controller(tmp_path)


def test_the_expected_action_is_the_noisy_actions_mean_and_shrinks_the_deterministic_one(tmp_path):
    controller = random_controller(tmp_path)
    rng = np.random.default_rng(0)
    obs, waypoint = rng.normal(size=OBS_DIM).astype(np.float32), np.array([3.0, -2.0])
    norm = 10.0  # a long waypoint input gives the random net's means a size to shrink
    expected = expected_action(controller, 40_000, norm)(obs, waypoint, np.random.default_rng(1))
    draws = np.stack([controller.sample(controller_input(obs, waypoint, norm), rng) for _ in range(40_000)])
    np.testing.assert_allclose(expected, draws.mean(axis=0), atol=0.01)
    # tanh(m + noise) averages to less than tanh(m) in size: a fit of the data walks weaker
    deterministic = ways_of_acting(controller, waypoint_norm=norm)["mean action"](obs, waypoint, rng)
    assert (np.abs(expected) <= np.abs(deterministic) + 0.01).all()
    assert np.abs(expected).sum() < np.abs(deterministic).sum()


def test_success_rates_count_the_episodes_that_reach_the_goal_within_the_time_limit():
    still = lambda obs, waypoint, rng: np.zeros(8)  # noqa: E731
    env = exact_umaze(700)
    rates = success_rates(
        "antmaze-umaze", {"teleported": teleporter(env), "still": still}, episodes=1, env_factory=lambda: env
    )
    assert rates["teleported"]["reached_eval_goal_in_time"] == 1.0
    assert rates["still"]["reached_eval_goal_in_time"] == 0.0
    assert rates["still"]["time_limit"] == 700 and rates["still"]["collector_episodes"] == 1


def test_the_waypoint_norm_reaches_every_way_of_acting(tmp_path):
    controller = random_controller(tmp_path)
    obs, waypoint = np.random.default_rng(0).normal(size=OBS_DIM).astype(np.float32), np.array([3.0, -2.0])
    for norm in (3.0, 10.0):
        acting = ways_of_acting(controller, waypoint_norm=norm)
        features = controller_input(obs, waypoint, norm)
        np.testing.assert_array_equal(acting["mean action"](obs, waypoint, None), controller.mean_action(features))
        collector, expected = (acting[k](obs, waypoint, np.random.default_rng(1)) for k in ("collector", EXPECTED))
        rng = np.random.default_rng(1)
        np.testing.assert_array_equal(collector, controller.sample(features, rng) + 0.2 * rng.standard_normal(8))
        assert not np.allclose(expected, expected_action(controller, waypoint_norm=13 - norm)(obs, waypoint, rng))


def test_target_distances_are_the_open_ground_targets_seen_at_each_step(tmp_path):
    distances = target_distances(random_controller(tmp_path), episodes=2, steps=5)
    assert distances.shape == (10,)
    # each episode starts with a target drawn 1-10 m out, and a random ant barely moves in 5 steps
    for first in (distances[0], distances[5]):
        assert TARGET_RADIUS[0] - 0.1 <= first <= TARGET_RADIUS[1] + 0.1
    assert not np.allclose(distances[0], distances[5])


class Stub:
    """A policy or controller whose mean action is `scale` tanh of the ant's first 8 joint
    angles (which both the maze observation and the controller's input carry), with no noise."""

    def __init__(self, scale: float, reads_controller_input: bool):
        self.scale, self.offset = scale, 0 if reads_controller_input else 2

    def mean_action(self, obs):
        return self.scale * np.tanh(obs[self.offset : self.offset + 8])

    def mean_and_log_std(self, features):
        return np.arctanh(self.mean_action(features)), np.full(8, -30.0)


def test_policy_fit_compares_the_learnt_action_with_the_collectors_expected_one(tmp_path, controller_dir):  # noqa: F811
    data = generate.make_antmaze_dataset("antmaze-umaze", tmp_path / "d", transitions=300, policy_dir=controller_dir)
    collector = Stub(0.5, reads_controller_input=True)
    same = policy_fit(Stub(0.5, reads_controller_input=False), collector, data, rows=100)
    assert same["rows"] == 100 and same["mean_abs_difference"] < 1e-5 and same["correlation"] > 0.9999
    shrunk = policy_fit(Stub(0.25, reads_controller_input=False), collector, data, rows=100)
    assert shrunk["correlation"] > 0.9999  # a shrunk action is off in size, not in direction
    np.testing.assert_allclose(shrunk["mean_abs_policy"], shrunk["mean_abs_expected"] / 2, rtol=1e-5)
    assert shrunk["mean_abs_difference"] > 0.01
    assert policy_fit(Stub(0.5, reads_controller_input=False), collector, data, rows=1000)["rows"] == 300
