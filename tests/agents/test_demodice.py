"""DemoDICE: its sampler, its losses, expert pairs weighted above the rest, and a run
folder (unlabeled dataset + experts) whose tanh-Gaussian policy evaluates in Hopper."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otpipe import checkpoint
from otpipe.agents import demodice, loop
from otpipe.agents.demodice import DemoDICEConfig
from otpipe.agents.learner import Learner
from otpipe.agents.train import evaluate_run, load_policy, make_learner, train
from otpipe.data.schema import DatasetMeta, make_table, read_dataset, write_dataset
from otpipe.nn.networks import GaussianPolicy
from tests.helpers import ACT_DIM, OBS_DIM, random_transitions

TINY = dict(hidden=(32, 32), batch_size=32, actor_lr=1e-3, nu_lr=1e-3, disc_lr=1e-3)
EXPERT_ACTION = np.array([0.8, -0.6, 0.4], np.float32)


def tiny() -> Learner:
    return DemoDICEConfig(**TINY).create()


@pytest.fixture
def datasets(tmp_path):
    """Unlabeled random episodes (no rewards), and as the expert one of their stretches of
    states, where the expert always does about the same: plain BC on the union would
    average its actions with the random ones, weighted BC should follow the expert."""
    cols = random_transitions((20, 30, 14), OBS_DIM, ACT_DIM, seed=1, rewards=False)
    rows = slice(20, 36)
    expert = {k: v[rows].copy() for k, v in cols.items() if v is not None}
    expert["action"] = (EXPERT_ACTION + np.random.default_rng(7).normal(0, 0.05, (16, ACT_DIM))).astype(np.float32)
    expert["episode_id"][:], expert["step"] = 0, np.arange(16)
    expert["terminal"][-1] = True

    def write(name, cols):
        meta = DatasetMeta(name, "Hopper-v5", OBS_DIM, ACT_DIM, ref_min_score=0.0, ref_max_score=100.0)
        return write_dataset(tmp_path / name, make_table(**cols), meta)

    return write("unlabeled", cols), write("experts", {**expert, "reward": None})


def test_defaults_are_the_papers():
    cfg = make_learner("demodice", 1000).config
    assert cfg == DemoDICEConfig()
    assert (cfg.alpha, cfg.disc_grad_penalty, cfg.nu_grad_penalty, cfg.discount) == (0.0, 0.1, 1e-4, 0.99)
    assert (cfg.actor_lr, cfg.nu_lr, cfg.disc_lr, cfg.batch_size, cfg.hidden) == (3e-4, 3e-4, 3e-4, 512, (256, 256))


def test_the_authors_networks_he_normal_kernels_and_no_output_bias_on_d_and_nu(datasets):
    unlabeled, experts = datasets
    cfg = DemoDICEConfig(**TINY, kernel_init="he_normal", output_bias=False)
    data = demodice.prepare_data(unlabeled, experts, cfg)
    state = demodice.init(jax.random.PRNGKey(0), data, cfg)
    default = demodice.init(jax.random.PRNGKey(0), data, DemoDICEConfig(**TINY))
    for net in ("nu", "disc"):
        out = getattr(state, net)["MLP_0"]["Dense_2"]
        assert set(out) == {"kernel"}, net  # the output layer is linear without a bias
        assert set(getattr(default, net)["MLP_0"]["Dense_2"]) == {"kernel", "bias"}
    # He's variance 2 / fan_in on every layer (orthogonal rows have norm sqrt(2) instead,
    # and the actor's orthogonal head is scaled to 1e-2)
    wide = demodice.init(jax.random.PRNGKey(0), data, DemoDICEConfig(hidden=(512, 512), kernel_init="he_normal"))
    hidden = np.asarray(wide.disc["MLP_0"]["Dense_1"]["kernel"])
    assert hidden.var() == pytest.approx(2 / 512, rel=0.05)
    head = np.asarray(wide.actor["MLP_0"]["Dense_2"]["kernel"])
    assert head.var() == pytest.approx(2 / 512, rel=0.05)
    # the actor's parameters keep their layout: the evaluation code reads the policy as before
    assert jax.tree.structure(state.actor) == jax.tree.structure(default.actor)
    with pytest.raises(ValueError, match="kernel_init='glorot'"):
        DemoDICEConfig(kernel_init="glorot")


def test_prepare_data_and_the_union_sampler(datasets):
    unlabeled, experts = datasets
    data = demodice.prepare_data(unlabeled, experts)
    assert data["observation"].shape == (64, OBS_DIM) and data["expert_action"].shape == (16, ACT_DIM)
    # The first state of every episode of both datasets.
    starts = np.concatenate([unlabeled.column("observation")[[0, 20, 50]], experts.column("observation")[:1]])
    np.testing.assert_array_equal(data["init_observation"], starts)

    learner = DemoDICEConfig(**{**TINY, "batch_size": 4000}).create()
    batch = learner.sample(jax.random.PRNGKey(0), {k: jnp.asarray(v) for k, v in data.items()})
    assert {k: v.shape[0] for k, v in batch.items()} == {k: 4000 for k in [*data, "from_expert"]}
    # Union rows are whole transitions of one dataset or the other, in proportion 64 : 16.
    expert_rows = {tuple(r) for r in np.concatenate([data["expert_observation"], data["expert_action"]], 1)}
    unlabeled_rows = {tuple(r) for r in np.concatenate([data["observation"], data["action"]], 1)}
    union = [tuple(r) for r in np.concatenate([batch["observation"], batch["action"]], 1)]
    from_expert = np.array([r in expert_rows for r in union])
    assert all(r in expert_rows or r in unlabeled_rows for r in union)
    assert 0.15 < from_expert.mean() < 0.25
    np.testing.assert_array_equal(batch["from_expert"], from_expert)  # the flag the update's trace reads
    assert {tuple(r) for r in np.concatenate([batch["expert_observation"], batch["expert_action"]], 1)} <= expert_rows
    assert {tuple(r) for r in np.asarray(batch["init_observation"])} <= {tuple(r) for r in data["init_observation"]}


def advantages(state, cfg, obs, action, next_obs):
    """A = -c + discount * nu(s') - nu(s), with c = -D, on standardised states."""
    _, nu_net, disc_net = demodice.networks(ACT_DIM, cfg)
    norm = lambda s: (s - state.obs_mean) / state.obs_std
    logit = disc_net.apply({"params": state.disc}, norm(obs), action)
    nu = lambda s: nu_net.apply({"params": state.nu}, norm(s))
    return np.asarray(logit + cfg.discount * nu(next_obs) - nu(obs))


def test_losses_fall_and_expert_pairs_get_the_weight(datasets):
    unlabeled, experts = datasets
    learner = tiny()
    data = learner.prepare_data(unlabeled, experts)
    state, history = loop.train_offline(learner, data, 500, seed=0, log_every=100)
    first, last = history[0], history[-1]
    assert last["disc_loss"] < first["disc_loss"] - 0.2
    assert last["expert_logit"] > 0.5 > -0.5 > last["union_logit"]
    assert last["nu_loss"] < first["nu_loss"]
    assert last["actor_loss"] < first["actor_loss"] - 1.0
    # The weights exp(A) of weighted BC favour the expert's pairs, so the policy imitates them.
    cfg = learner.config
    a_expert = advantages(
        state, cfg, data["expert_observation"], data["expert_action"], data["expert_next_observation"]
    )
    a_unlabeled = advantages(state, cfg, data["observation"], data["action"], data["next_observation"])
    assert a_expert.mean() > a_unlabeled.mean() + 1.0
    # the history traces the batches' weights: the expert's fifth of the rows gains on its share
    assert last["expert_weight_share"] > max(0.3, first["expert_weight_share"])
    assert 0.0 < last["weight_effective_fraction"] < first["weight_effective_fraction"] <= 1.0
    # the library's A (what benchmarks.demodice_weights reads) is this formula
    expert_rows = (data["expert_observation"], data["expert_action"], data["expert_next_observation"])
    np.testing.assert_allclose(demodice.advantages(state, *expert_rows, cfg), a_expert, rtol=1e-5, atol=1e-5)
    policy = learner.policy(state)
    # (Unweighted, the union's random actions at the same states pull it ~0.4 away.)
    assert np.abs(policy(data["expert_observation"]) - EXPERT_ACTION).mean() < 0.2


def test_run_folder_reads_unlabeled_data_and_experts_and_evaluates(tmp_path, datasets):
    unlabeled, experts = datasets
    run = tmp_path / "run"
    summary = train(unlabeled.path, run, algo="demodice", experts_dir=experts.path, steps=20, config=TINY, log_every=10)
    assert summary["experts"]["name"] == "experts" and summary["dataset"]["name"] == "unlabeled"
    policy = load_policy(run)
    meta = policy.metadata
    assert meta["kind"] == "tanh-gaussian" and policy.squash and not policy.deterministic
    obs = unlabeled.column("observation")
    np.testing.assert_allclose(meta["obs_mean"], obs.mean(0), rtol=1e-5)  # the unlabeled data's statistics
    net = GaussianPolicy(ACT_DIM, TINY["hidden"], state_dependent_std=True)
    actor = checkpoint.load(run / "policy.safetensors", net.init(jax.random.PRNGKey(0), obs[:1])["params"])
    mean, _ = net.apply({"params": actor}, (obs[:5] - policy.obs_mean) / policy.obs_std)
    np.testing.assert_allclose(policy(obs[:5]), np.tanh(mean), rtol=1e-5, atol=1e-6)
    result = evaluate_run(run, episodes=1, seed=0)
    assert result.env_id == "Hopper-v5" and np.isfinite(result.normalized_score)

    with pytest.raises(ValueError, match="needs the expert demos"):
        train(unlabeled.path, tmp_path / "no-experts", algo="demodice", steps=10, config=TINY)
    with pytest.raises(ValueError, match="reads no expert demos"):
        train(read_dataset(unlabeled.path).path, tmp_path / "iql", algo="iql", experts_dir=experts.path, steps=10)


def test_cli_trains_demodice_with_experts(tmp_path, datasets):
    from typer.testing import CliRunner

    from otpipe.cli import app

    unlabeled, experts = datasets
    args = [
        "train",
        str(unlabeled.path),
        "--out",
        str(tmp_path / "run"),
        "--algo",
        "demodice",
        "--steps",
        "10",
        "--log-every",
        "10",
    ]
    params = [
        "--param",
        "hidden=[32, 32]",
        "--param",
        "batch_size=32",
        "--param",
        "actor_lr=0.001",
        "--param",
        "nu_lr=0.001",
        "--param",
        "disc_lr=0.001",
    ]
    result = CliRunner().invoke(app, args + params + ["--experts", str(experts.path)])
    assert result.exit_code == 0, result.output
    assert load_policy(tmp_path / "run").metadata["experts"]["name"] == "experts"
    missing = CliRunner().invoke(app, [*args[:3], str(tmp_path / "other"), *args[4:], *params])
    assert missing.exit_code == 2 and "needs the expert demos" in missing.output
