"""IQL: its losses, its data preparation, and a run folder that evaluates in Hopper."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest
from safetensors.numpy import load_file

from otpipe.agents import iql, loop
from otpipe.agents.train import evaluate_run, load_policy, make_learner, train
from otpipe.data.schema import DatasetMeta, make_table, read_dataset, write_dataset
from otpipe.nn.networks import GaussianPolicy, gaussian_log_prob
from tests.helpers import ACT_DIM, OBS_DIM, TINY, random_data, tiny_learner


def write_episodes(path, rewards, terminal_last, actions=None, obs_dim=OBS_DIM, act_dim=ACT_DIM, env_id="Hopper-v5"):
    """A dataset of one episode per entry of `rewards` (a list of per-step reward lists)."""
    rng = np.random.default_rng(0)
    cols = {
        k: []
        for k in ("episode_id", "step", "observation", "action", "reward", "terminal", "timeout", "next_observation")
    }
    for i, (r, term) in enumerate(zip(rewards, terminal_last)):
        T = len(r)
        states = rng.normal(size=(T + 1, obs_dim)).astype(np.float32)
        cols["episode_id"].append(np.full(T, i))
        cols["step"].append(np.arange(T))
        cols["observation"].append(states[:-1])
        cols["next_observation"].append(states[1:])
        cols["action"].append(rng.uniform(-0.9, 0.9, (T, act_dim)))
        cols["reward"].append(np.asarray(r, np.float32))
        cols["terminal"].append(np.arange(T) == T - 1 if term else np.zeros(T, bool))
        cols["timeout"].append(np.zeros(T, bool) if term else np.arange(T) == T - 1)
    cols = {k: np.concatenate(v) for k, v in cols.items()}
    if actions is not None:
        cols["action"][: len(actions)] = actions
    table = make_table(**cols)
    return write_dataset(
        path, table, DatasetMeta("tiny", env_id, obs_dim, act_dim, ref_min_score=0.0, ref_max_score=100.0)
    )


# ---------------------------------------------------------------- the maths


def test_expectile_loss_on_a_hand_example():
    diff = np.array([-2.0, 1.0, 0.0, 3.0], np.float32)
    # Positive errors weigh 0.7, negative ones 0.3: 0.3*4, 0.7*1, 0, 0.7*9.
    np.testing.assert_allclose(iql.expectile_loss(diff, 0.7), [1.2, 0.7, 0.0, 6.3], rtol=1e-6)
    np.testing.assert_allclose(iql.expectile_loss(diff, 0.5), 0.5 * diff**2, rtol=1e-6)


def test_advantage_weights_are_exponential_and_clipped_at_100():
    q, v = np.array([0.0, 1.0, 10.0], np.float32), np.zeros(3, np.float32)
    np.testing.assert_allclose(iql.advantage_weights(q, v, 3.0, 100.0), [1.0, np.exp(3.0), 100.0], rtol=1e-6)


def test_weight_spread_counts_how_many_rows_the_weights_learn_from():
    even = iql.weight_spread(np.zeros(40), 10.0, 100.0)
    assert even == pytest.approx({"effective_fraction": 1.0, "clipped_fraction": 0.0, "top_share": 0.05})
    one = iql.weight_spread(np.r_[50.0, np.full(39, -50.0)], 1.0, 1e30)  # one row carries (almost) all
    assert one["effective_fraction"] == pytest.approx(1 / 40) and one["top_share"] == pytest.approx(1.0)
    # Half the rows at the clip, half at weight 1: ESS (50 * 20 + 20)^2 / (100^2 * 20 + 20) / 40.
    half = iql.weight_spread(np.r_[np.full(20, 5.0), np.zeros(20)], 10.0, 100.0)
    assert half["clipped_fraction"] == 0.5 and half["effective_fraction"] == pytest.approx(2020**2 / 200020 / 40)


def test_one_update_moves_the_target_critic_by_tau():
    learner, data = tiny_learner(), random_data()
    start = loop.initial_state(learner, data, seed=5)
    critic0 = [np.array(x) for x in jax.tree_util.tree_leaves(start.target_critic)]
    state, _ = loop.per_update_baseline(learner, data, 1, seed=5)
    tau = learner.config.tau
    for new, target, old in zip(*(jax.tree_util.tree_leaves(t) for t in (state.critic, state.target_critic)), critic0):
        np.testing.assert_allclose(target, tau * np.asarray(new) + (1 - tau) * old, rtol=1e-5, atol=1e-7)
    assert not np.allclose(jax.tree_util.tree_leaves(state.critic)[0], critic0[0])


def test_update_order_is_value_then_actor_then_critic():
    """The losses of update 2 recomputed from the state after update 1, the batch known.

    V regresses on the target Q of that state; the actor's weights and the critic's
    target use the V *after* this update's value step.
    """
    learner, data = tiny_learner(), random_data()
    cfg = learner.config
    after_1, _ = loop.per_update_baseline(learner, data, 1, seed=7)
    after_2, infos = loop.per_update_baseline(learner, data, 2, seed=7)
    # The batch of update 2, as the loop draws it.
    b = {k: np.asarray(v) for k, v in learner.sample(loop.batch_keys(7, 2)[1], data).items()}

    actor_net, critic_net, value_net = iql.networks(ACT_DIM, cfg)
    q_target = np.asarray(critic_net.apply({"params": after_1.target_critic}, b["observation"], b["action"])).min(0)
    v_old = np.asarray(value_net.apply({"params": after_1.value}, b["observation"]))
    v_new = np.asarray(value_net.apply({"params": after_2.value}, b["observation"]))
    diff = q_target - v_old
    value_loss = np.mean(np.where(diff > 0, cfg.expectile, 1 - cfg.expectile) * diff**2)
    weights = np.minimum(np.exp(cfg.temperature * (q_target - v_new)), cfg.max_weight)
    mean, log_std = actor_net.apply({"params": after_1.actor}, b["observation"])
    actor_loss = -np.mean(weights * np.asarray(gaussian_log_prob(mean, log_std, b["action"])))
    target = b["reward"] + cfg.discount * b["mask"] * np.asarray(
        value_net.apply({"params": after_2.value}, b["next_observation"])
    )
    q = np.asarray(critic_net.apply({"params": after_1.critic}, b["observation"], b["action"]))
    critic_loss = np.mean(((q - target) ** 2).sum(0))

    assert not np.allclose(v_new, v_old, rtol=1e-4)  # so the test tells old V from new V
    np.testing.assert_allclose(infos[1]["value_loss"], value_loss, rtol=1e-4)
    np.testing.assert_allclose(infos[1]["actor_loss"], actor_loss, rtol=1e-4)
    np.testing.assert_allclose(infos[1]["critic_loss"], critic_loss, rtol=1e-4)


def test_losses_fall_on_a_small_fixed_dataset():
    learner = tiny_learner()
    data = random_data(seed=2)
    data["mask"][:] = 0.0  # every transition terminal: Q regresses on r alone, a fixed target

    def log_likelihood(actor):
        net = GaussianPolicy(ACT_DIM, TINY["hidden"], state_dependent_std=False, tanh_mean=True)
        mean, log_std = net.apply({"params": actor}, data["observation"])
        return float(gaussian_log_prob(mean, log_std, data["action"]).mean())

    before = log_likelihood(loop.initial_state(learner, data, seed=0).actor)
    state, history = loop.train_offline(learner, data, 400, seed=0, log_every=100)
    first, last = history[0], history[-1]
    assert last["critic_loss"] < 0.2 * first["critic_loss"]
    assert last["actor_loss"] < first["actor_loss"]
    assert log_likelihood(state.actor) > before + 0.5
    # V is an upper expectile of Q(s, a) = r here: it ends near the rewards, above their mean.
    assert last["value_loss"] < 0.5 * max(r["value_loss"] for r in history)


# ---------------------------------------------------------------- data


def test_prepare_data_scales_rewards_by_the_return_range_and_masks_terminals(tmp_path):
    actions = np.array([[1.0, -1.0, 0.5]], np.float32)
    ds = write_episodes(tmp_path / "d", [[1.0, 1.0], [2.0, 2.0, 2.0], [0.5]], [True, False, True], actions=actions)
    data = iql.prepare_data(ds)
    # Returns 2, 6 and 0.5: scale 1000 / 5.5.
    np.testing.assert_allclose(data["reward"], np.array([1, 1, 2, 2, 2, 0.5]) * 1000 / 5.5, rtol=1e-6)
    # Terminals stop bootstrapping; the timeout (episode 1's last step) does not.
    np.testing.assert_array_equal(data["mask"], [1, 0, 1, 1, 1, 0])
    np.testing.assert_allclose(data["action"][0], [1 - 1e-5, -(1 - 1e-5), 0.5], rtol=0, atol=1e-7)
    assert np.abs(data["action"]).max() < 1.0
    np.testing.assert_array_equal(data["observation"], ds.column("observation"))
    assert {k: v.dtype for k, v in data.items()} == {k: np.float32 for k in data}

    antmaze = iql.prepare_data(ds, iql.IQLConfig(reward_scaling="antmaze"))
    np.testing.assert_allclose(antmaze["reward"], np.array([1, 1, 2, 2, 2, 0.5]) - 1)
    raw = iql.prepare_data(ds, iql.IQLConfig(reward_scaling="none"))
    np.testing.assert_allclose(raw["reward"], [1, 1, 2, 2, 2, 0.5])


def test_equal_returns_make_locomotion_scaling_an_error(tmp_path):
    ds = write_episodes(tmp_path / "d", [[1.0, 1.0], [2.0]], [True, True])
    with pytest.raises(ValueError, match="same return"):
        iql.prepare_data(ds)


def test_unlabelled_dataset_is_a_clear_error(tmp_path, make_dataset):
    path = make_dataset(rewards=False)
    with pytest.raises(ValueError, match="dataset is unlabelled; label it first"):
        iql.prepare_data(read_dataset(path))
    with pytest.raises(ValueError, match="dataset is unlabelled; label it first"):
        train(path, tmp_path / "run", steps=10, config=TINY, log_every=10)
    assert not (tmp_path / "run" / "policy.safetensors").exists()


def test_make_learner_defaults_and_overrides():
    learner = make_learner("iql", 5000)
    assert learner.config == iql.IQLConfig(max_steps=5000)
    assert (learner.config.expectile, learner.config.temperature, learner.config.hidden) == (0.7, 3.0, (256, 256))
    assert make_learner("iql", 10, {"hidden": [64, 64]}).config.hidden == (64, 64)
    with pytest.raises(ValueError, match="unknown iql config keys"):
        make_learner("iql", 10, {"expectil": 0.9})
    with pytest.raises(ValueError, match="unknown algo"):
        make_learner("cql", 10)


# ---------------------------------------------------------------- a run folder


def test_train_writes_a_run_whose_policy_loads_and_evaluates_in_hopper(tmp_path, make_dataset):
    # Same shapes and config as the loop tests: the compiled loop is reused.
    path = make_dataset(lengths=(20, 30, 14), obs_dim=OBS_DIM, act_dim=ACT_DIM, env_id="Hopper-v5")
    run = tmp_path / "run"
    logged = []
    summary = train(
        path, run, steps=20, seed=0, config=TINY, log_every=10, eval_every=20, eval_episodes=1, on_log=logged.append
    )

    assert sorted(p.name for p in run.iterdir()) == ["checkpoints", "history.jsonl", "policy.safetensors", "run.json"]
    assert json.loads((run / "run.json").read_text()) == summary
    assert summary["steps"] == 20 and summary["updates_this_run"] == 20 and summary["updates_per_s"] > 0
    assert summary["config"]["max_steps"] == TINY["max_steps"] and summary["algo"] == "iql"
    history = [json.loads(line) for line in (run / "history.jsonl").read_text().splitlines()]
    assert [r["step"] for r in history] == [10, 20] == [r["step"] for r in logged]
    assert "critic_loss" in history[0] and "eval/normalized_score" in history[1]
    assert summary["evaluation"]["step"] == 20

    policy = load_policy(run)
    meta = policy.metadata
    assert meta["kind"] == "gaussian-tanh-mean" and meta["env_id"] == "Hopper-v5"
    assert (meta["obs_dim"], meta["act_dim"], meta["hidden"]) == (OBS_DIM, ACT_DIM, [32, 32])
    assert meta["obs_mean"] is None and meta["steps"] == 20 and meta["seed"] == 0 and meta["algo"] == "iql"
    assert len(meta["dataset"]["dataset_json_sha256"]) == 64

    # The saved actor is the trained one: same arrays as the final checkpoint's actor,
    # and the NumPy policy computes what the flax network computes.
    saved = load_file(str(run / "policy.safetensors"))
    state_arrays = load_file(str(next((run / "checkpoints").glob("*.safetensors"))))
    for key, value in saved.items():
        np.testing.assert_array_equal(value, state_arrays[f"learner/actor/{key}"])
    net = GaussianPolicy(ACT_DIM, TINY["hidden"], state_dependent_std=False, tanh_mean=True)
    params = jax.tree_util.tree_map(np.asarray, load_file(str(run / "policy.safetensors")))
    tree = {
        "MLP_0": {
            f"Dense_{i}": {"kernel": params[f"MLP_0/Dense_{i}/kernel"], "bias": params[f"MLP_0/Dense_{i}/bias"]}
            for i in range(3)
        },
        "log_std": params["log_std"],
    }
    obs = np.random.default_rng(0).normal(size=(4, OBS_DIM)).astype(np.float32)
    np.testing.assert_allclose(policy(obs), net.apply({"params": tree}, obs)[0], rtol=1e-5, atol=1e-6)

    result = evaluate_run(run, episodes=2, seed=0)
    assert result.env_id == "Hopper-v5" and len(result.returns) == 2 and min(result.lengths) >= 1
    assert np.isfinite(result.normalized_score)
    # acting by draws from the Gaussian: other episodes than the mean's, the same ones for a seed
    sampled = evaluate_run(run, episodes=2, seed=0, sampled=True)
    assert sampled.returns != result.returns
    assert sampled.returns == evaluate_run(run, episodes=2, seed=0, sampled=True).returns

    # The same call again finds the finished checkpoint and trains nothing.
    again = train(path, run, steps=20, seed=0, config=TINY, log_every=10, eval_every=20, eval_episodes=1)
    assert again["resumed_at"] == 20 and again["updates_this_run"] == 0
    assert load_file(str(run / "policy.safetensors")).keys() == saved.keys()
