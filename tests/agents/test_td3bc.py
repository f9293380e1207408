"""TD3+BC: its losses, the delayed actor update inside the fused loop, resume, and a
run folder whose policy standardises states as in training and evaluates in Hopper."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from otpipe import checkpoint
from otpipe.agents import loop
from otpipe.agents.learner import Learner
from otpipe.agents.td3bc import TD3BCConfig
from otpipe.agents.train import evaluate_run, load_policy, make_learner, train
from otpipe.checkpoint import read_metadata
from otpipe.data.schema import DatasetMeta, make_table, write_dataset
from otpipe.nn.networks import DeterministicPolicy
from tests.helpers import ACT_DIM, OBS_DIM, N, leaves, losses, random_data, random_transitions

# One config and one data shape for the whole module: the fused loop compiles once.
TINY = dict(hidden=(32, 32), batch_size=32, actor_lr=1e-3, critic_lr=1e-3)
SHIFT, SCALE = 3.0, 5.0  # states far from standard, so that normalisation matters
LENGTHS = (20, 30, 14)  # N transitions


def tiny() -> Learner:
    return TD3BCConfig(**TINY).create()


def shifted_data(seed=2) -> dict[str, np.ndarray]:
    data = random_data(seed)
    for key in ("observation", "next_observation"):
        data[key] = data[key] * SCALE + SHIFT
    return data


def test_defaults_are_the_papers():
    cfg = make_learner("td3bc", 1000).config
    assert cfg == TD3BCConfig()
    assert (cfg.alpha, cfg.policy_noise, cfg.noise_clip, cfg.policy_freq, cfg.tau) == (2.5, 0.2, 0.5, 2, 0.005)
    assert (cfg.actor_lr, cfg.critic_lr, cfg.batch_size, cfg.hidden, cfg.discount) == (
        3e-4,
        3e-4,
        256,
        (256, 256),
        0.99,
    )
    assert cfg.normalise_obs and cfg.obs_std_eps == 1e-3


def test_losses_fall_on_a_small_fixed_dataset():
    data = shifted_data()
    data["mask"][:] = 0.0  # every transition terminal: Q regresses on r alone, a fixed target
    _, history = loop.train_offline(tiny(), data, 400, seed=0, log_every=100)
    first, last = history[0], history[-1]
    assert last["critic_loss"] < 0.2 * first["critic_loss"]
    assert last["actor_loss"] < first["actor_loss"] - 0.5
    assert all(np.isfinite(r["lambda"]) and r["lambda"] > 0 for r in history)


def test_actor_and_targets_update_on_every_second_step_only():
    learner, data = tiny(), shifted_data()
    start = loop.initial_state(learner, data, seed=0)
    one, _ = loop.train_offline(learner, data, 1, seed=0, log_every=1)
    two, _ = loop.train_offline(learner, data, 2, seed=0, log_every=1)
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(b)))

    assert not same(one.critic, start.critic)  # the critic learns on every step
    assert (
        same(one.actor, start.actor)
        and same(one.target_actor, start.target_actor)
        and same(one.target_critic, start.target_critic)
    )
    assert not same(two.actor, start.actor)
    tau = learner.config.tau
    for new, target, old in zip(leaves(two.actor), leaves(two.target_actor), leaves(start.target_actor)):
        np.testing.assert_allclose(target, tau * new + (1 - tau) * old, rtol=1e-5, atol=1e-7)
    for new, target, old in zip(leaves(two.critic), leaves(two.target_critic), leaves(start.target_critic)):
        np.testing.assert_allclose(target, tau * new + (1 - tau) * old, rtol=1e-5, atol=1e-7)
    # The statistics are the data's, fixed in the state.
    np.testing.assert_allclose(start.obs_mean, data["observation"].mean(0), rtol=1e-5)
    np.testing.assert_allclose(two.obs_std, data["observation"].std(0) + 1e-3, rtol=1e-4)


class Interrupted(Exception):
    pass


def test_resume_from_checkpoint_equals_uninterrupted_run(tmp_path):
    learner, data = tiny(), shifted_data()
    kwargs = dict(seed=1, log_every=5, checkpoint_every=10)
    full, full_history = loop.train_offline(learner, data, 25, checkpoint_dir=tmp_path / "a", **kwargs)

    def crash_at_15(record):
        if record["step"] == 15:  # an odd step count at the checkpoint would miss a delayed update
            raise Interrupted

    with pytest.raises(Interrupted):
        loop.train_offline(learner, data, 25, checkpoint_dir=tmp_path / "b", on_log=crash_at_15, **kwargs)
    resumed, history = loop.train_offline(learner, data, 25, checkpoint_dir=tmp_path / "b", **kwargs)
    for a, b in zip(leaves(full), leaves(resumed)):
        np.testing.assert_array_equal(a, b)
    assert losses(history) == losses(full_history)


def test_run_folder_keeps_the_normalisation_and_its_policy_applies_it(tmp_path):
    cols = random_transitions(LENGTHS, OBS_DIM, ACT_DIM, seed=1)
    for key in ("observation", "next_observation"):
        cols[key] = cols[key] * SCALE + SHIFT
    meta = DatasetMeta("shifted", "Hopper-v5", OBS_DIM, ACT_DIM, ref_min_score=0.0, ref_max_score=100.0)
    ds = write_dataset(tmp_path / "d", make_table(**cols), meta)
    assert ds.meta.transitions == N  # the shapes the fused loop was compiled for
    run = tmp_path / "run"
    summary = train(ds.path, run, algo="td3bc", steps=20, config=TINY, log_every=10)
    assert summary["algo"] == "td3bc" and summary["config"]["alpha"] == 2.5

    policy = load_policy(run)
    meta = read_metadata(run / "policy.safetensors")
    assert meta["kind"] == "deterministic-tanh" and policy.deterministic
    obs = ds.column("observation")
    np.testing.assert_allclose(meta["obs_mean"], obs.mean(0), rtol=1e-5)
    np.testing.assert_allclose(meta["obs_std"], obs.std(0) + 1e-3, rtol=1e-4)

    # The NumPy policy is the saved flax actor on standardised states.
    net = DeterministicPolicy(ACT_DIM, TINY["hidden"])
    actor = checkpoint.load(run / "policy.safetensors", net.init(jax.random.PRNGKey(0), obs[:1])["params"])
    np.testing.assert_allclose(
        policy(obs[:5]),
        net.apply({"params": actor}, (obs[:5] - policy.obs_mean) / policy.obs_std),
        rtol=1e-5,
        atol=1e-6,
    )
    assert not np.allclose(policy(obs[:5]), net.apply({"params": actor}, obs[:5]), atol=1e-3)

    result = evaluate_run(run, episodes=1, seed=0)
    assert result.env_id == "Hopper-v5" and np.isfinite(result.normalized_score)
    with pytest.raises(ValueError, match="deterministic-tanh.*deterministic; nothing to sample"):
        evaluate_run(run, episodes=1, sampled=True)
