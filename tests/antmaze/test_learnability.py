"""The ways an AntMaze controller acts and how often each reaches the goal, on a random
controller and a teleporting one (the benchmark rolls the shipped controller out for a minute)."""

import numpy as np

from otpipe.antmaze import generate
from otpipe.antmaze.controller import ENV_ID, controller_input
from otpipe.antmaze.env import OBS_DIM
from otpipe.antmaze.learnability import expected_action, success_rates, ways_of_acting
from tests.antmaze.test_generate import exact_umaze, teleporter
from tests.helpers import write_random_policy


def random_controller(tmp_path):
    write_random_policy(tmp_path, generate.CONTROLLER, env=ENV_ID, hidden=(8, 8))
    return generate.load_controller(tmp_path)


def test_the_expected_action_is_the_noisy_actions_mean_and_shrinks_the_deterministic_one(tmp_path):
    controller = random_controller(tmp_path)
    rng = np.random.default_rng(0)
    obs, waypoint = rng.normal(size=OBS_DIM).astype(np.float32), np.array([3.0, -2.0])
    expected = expected_action(controller, samples=40_000)(obs, waypoint, np.random.default_rng(1))
    draws = np.stack([controller.sample(controller_input(obs, waypoint), rng) for _ in range(40_000)])
    np.testing.assert_allclose(expected, draws.mean(axis=0), atol=0.01)
    # tanh(m + noise) averages to less than tanh(m) in size: a fit of the data walks weaker
    deterministic = ways_of_acting(controller)["mean action"](obs, waypoint, rng)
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
