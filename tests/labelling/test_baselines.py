"""The baseline labellers (UDS, ORIL, PWIL, SEABO) on tiny hand-made trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist
from typer.testing import CliRunner

from otpipe.cli import app
from otpipe.config import load_config
from otpipe.data.schema import Dataset, DatasetMeta, make_table, read_dataset
from otpipe.labelling.oril import ORILConfig, pu_loss
from otpipe.labelling.pwil import PWILConfig, greedy_step_costs, pwil_rewards
from otpipe.labelling.registry import get_labeller, labeller_config
from otpipe.labelling.seabo import SEABOConfig, nearest_expert
from otpipe.labelling.uds import UDSConfig, expert_row_mask

OBS, ACT, T = 4, 2, 40
# Small enough to train in a second; one set of shapes, so one compilation for the module.
ORIL_FAST = {"steps": 300, "hidden": [32, 32], "batch_size": 64}
FAST = {"uds": {}, "oril": ORIL_FAST, "pwil": {}, "seabo": {}}


def expert_episode(length=T):
    """A smooth loop through state space and the actions that go with it: (states (T+1, d), actions (T, a))."""
    t = np.arange(length + 1) / 6.0
    states = np.stack([np.sin(t), np.cos(t), np.sin(2 * t), t / length], axis=1)
    actions = 0.5 * np.stack([np.cos(t[:-1]), -np.sin(t[:-1])], axis=1)
    return states.astype(np.float32), actions.astype(np.float32)


def noisy(episode, scale=0.05, seed=1):
    rng = np.random.default_rng(seed)
    states, actions = episode
    jitter = lambda x: (x + scale * rng.normal(size=x.shape)).astype(np.float32)  # noqa: E731
    return jitter(states), jitter(actions)


def random_episode(length=T, seed=2):
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 1.5, (length + 1, OBS)).astype(np.float32), rng.uniform(-1, 1, (length, ACT)).astype(
        np.float32
    )


def dataset_of(*episodes) -> Dataset:
    """An in-memory contract dataset, one episode per (states, actions) pair, ids 0, 1, ..."""
    lengths = [len(actions) for _, actions in episodes]
    last = np.concatenate([np.arange(n) == n - 1 for n in lengths])
    table = make_table(
        episode_id=np.repeat(np.arange(len(episodes)), lengths),
        step=np.concatenate([np.arange(n) for n in lengths]),
        observation=np.concatenate([s[:-1] for s, _ in episodes]),
        action=np.concatenate([a for _, a in episodes]),
        reward=None,
        terminal=np.zeros(len(last), bool),
        timeout=last,
        next_observation=np.concatenate([s[1:] for s, _ in episodes]),
    )
    meta = DatasetMeta("tiny", "Hopper-v5", OBS, ACT, episodes=len(episodes), transitions=table.num_rows)
    return Dataset(meta, table)


def episode_returns(dataset: Dataset, rewards: np.ndarray) -> np.ndarray:
    return np.add.reduceat(rewards.astype(np.float64), dataset.episode_bounds()[1])


def label(method, dataset, experts, **params):
    return get_labeller(method)(dataset, experts, labeller_config(method, {**FAST[method], **params}))


# ------------------------------------------------------------------ every labeller


@pytest.mark.parametrize(
    "method, params",
    [
        ("uds", {}),
        ("oril", {}),
        ("pwil", {}),
        ("pwil", {"atoms": "obs"}),
        ("seabo", {}),
        ("seabo", {"use_action": False}),
    ],
)
def test_an_expert_like_episode_earns_more_than_random_ones(method, params):
    expert = expert_episode()
    # UDS recognises the expert's own rows only; the others must also score a noisy copy.
    expert_like = expert if method == "uds" else noisy(expert)
    data = dataset_of(random_episode(seed=3), expert_like, random_episode(seed=4), random_episode(seed=5))
    labels = label(method, data, dataset_of(expert), **params)
    assert labels.rewards.shape == (data.table.num_rows,) and labels.rewards.dtype == np.float32
    returns = episode_returns(data, labels.rewards)
    assert returns[1] > np.delete(returns, 1).max(), returns


@pytest.mark.parametrize("method", ["uds", "oril", "pwil", "seabo"])
def test_unknown_parameters_are_refused_by_name(method):
    with pytest.raises(ValueError, match=rf"labellers.{method}.alpah: unknown parameter"):
        labeller_config(method, {"alpah": 1.0})


@pytest.mark.parametrize(
    "method, params, message",
    [
        ("pwil", {"atoms": "obs+next_obs"}, "unknown atoms"),
        ("pwil", {"horizon": 0}, "horizon"),
        ("seabo", {"beta": 0.0}, "beta must be positive"),
        ("seabo", {"beta": "abc"}, r"labellers.seabo.beta: Input should be a valid number.*'abc'"),
        ("oril", {"eta": 1.0}, "eta"),
        ("oril", {"hidden": []}, "hidden"),
    ],
)
def test_bad_parameter_values_are_refused(method, params, message):
    with pytest.raises(ValueError, match=message) as err:
        labeller_config(method, params)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("method", ["uds", "oril", "pwil", "seabo"])
def test_labels_are_deterministic(method):
    data = dataset_of(noisy(expert_episode()), random_episode(seed=3))
    experts = dataset_of(expert_episode())
    first, second = (label(method, data, experts).rewards for _ in range(2))
    np.testing.assert_array_equal(first, second)


def test_oril_seed_changes_the_labels_and_the_loss_falls():
    from otpipe.labelling.oril import train_discriminator

    data = dataset_of(noisy(expert_episode()), random_episode(seed=3))
    experts = dataset_of(expert_episode())
    seed0, seed1 = (label("oril", data, experts, seed=s).rewards for s in (0, 1))
    assert not np.array_equal(seed0, seed1)
    config = labeller_config("oril", ORIL_FAST)
    _, losses = train_discriminator(experts.column("observation"), data.column("observation"), config)
    assert losses.shape == (300,) and losses[-50:].mean() < losses[:50].mean() - 0.03


def test_oril_reports_the_pu_risk_diverging_into_saturated_labels():
    # No expert-like states among the unlabeled ones, where eta = 0.5 claims half: the
    # published (unclamped) risk falls below 0 and keeps falling, and the labels go to 0 or
    # 1; the nnPU variant stops the bracket at 0, and here its labels stay graded.
    from otpipe.labelling.oril import saturated

    data = dataset_of(random_episode(seed=3), random_episode(seed=4))
    experts = dataset_of(expert_episode())
    published, clamped = (label("oril", data, experts, steps=3000, non_negative=nn) for nn in (False, True))
    assert published.info["max_final_loss"] < -1.0 < 0.0 < clamped.info["max_final_loss"]
    for labels in (published, clamped):
        assert labels.info["saturated_labels"] == int(saturated(np.asarray(labels.rewards)).sum())
    assert published.info["saturated_labels"] > len(published.rewards) // 4 > clamped.info["saturated_labels"]


def test_pu_loss_is_the_published_formula_and_clamps_when_non_negative():
    bce = lambda p, y: -(y * np.log(p) + (1 - y) * np.log(1 - p))  # noqa: E731
    sig = lambda x: 1 / (1 + np.exp(-x))  # noqa: E731
    e, u = np.array([0.3, -1.0, 2.0]), np.array([-0.5, 0.1])
    expected = 0.5 * bce(sig(e), 1).mean() + bce(sig(u), 0).mean() - 0.5 * bce(sig(e), 0).mean()
    np.testing.assert_allclose(float(pu_loss(e, u, 0.5)), expected, rtol=1e-5)
    # Unlabeled states the discriminator already calls negative, expert states it calls positive
    # less surely: the negative risk goes below 0 and the nnPU variant stops it there.
    e, u = np.array([1.0, 1.0]), np.array([-8.0, -8.0])
    positive = 0.5 * bce(sig(e), 1).mean()
    assert float(pu_loss(e, u, 0.5)) < positive - 0.1
    np.testing.assert_allclose(float(pu_loss(e, u, 0.5, non_negative=True)), positive, rtol=1e-5)


# ------------------------------------------------------------------------------ UDS


def test_uds_marks_exactly_the_expert_rows():
    expert = expert_episode()
    data = dataset_of(random_episode(seed=3), expert, random_episode(seed=4))
    labels = label("uds", data, dataset_of(expert))
    np.testing.assert_array_equal(labels.rewards, np.repeat([0.0, 1.0, 0.0], T).astype(np.float32))
    assert labels.info == {"expert_transitions": T}
    obs, act = expert[0][:-1], expert[1]
    one_ulp = np.nextafter(obs, np.float32(np.inf))
    assert not expert_row_mask(one_ulp, act, obs, act).any()  # exact match, no tolerance
    assert expert_row_mask(-np.zeros((1, OBS), np.float32), act[:1], np.zeros((1, OBS), np.float32), act[:1]).all()
    assert labeller_config("uds", {}) == UDSConfig()


# ----------------------------------------------------------------------------- PWIL


def published_pwil_costs(x, y):
    """The published rewarder's loop (weights in floats, atoms deleted as they run out)."""
    atoms, weights, costs = y.copy(), np.full(len(y), 1.0 / len(y)), []
    for point in x:
        weight, cost = 1.0 / len(x), 0.0
        norms = np.linalg.norm(atoms - point, axis=1)
        while weight > 1e-12 and len(atoms):
            j = norms.argmin()
            if weight >= weights[j]:
                weight -= weights[j]
                cost += weights[j] * norms[j]
                atoms, weights, norms = (np.delete(a, j, 0) for a in (atoms, weights, norms))
            else:
                cost += weight * norms[j]
                weights[j] -= weight
                weight = 0.0
        costs.append(cost)
    return np.array(costs)


def test_pwil_coupling_matches_hand_computation_and_the_published_loop():
    # Step 0 (x=0) takes all of atom 0 (distance 0) and half of atom 0.5; step 1 (x=1)
    # takes the other half (0.5 away) and all of atom 3 (2 away).  Weights 1/2 vs 1/3.
    np.testing.assert_allclose(greedy_step_costs([[0.0], [1.0]], [[0.0], [0.5], [3.0]]), [0.5 / 6, 4.5 / 6])
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(23, 3)), rng.normal(size=(17, 3))
    np.testing.assert_allclose(greedy_step_costs(x, y), published_pwil_costs(x, y), rtol=1e-9, atol=1e-12)


def test_pwil_of_the_expert_against_itself_is_maximal_everywhere():
    expert = expert_episode()
    for atoms in ("obs+action", "obs"):
        for horizon in (None, T):
            rewards = label("pwil", dataset_of(expert), dataset_of(expert), atoms=atoms, horizon=horizon).rewards
            np.testing.assert_array_equal(rewards, np.full(T, 5.0, np.float32))
    # The coupling restarts with every episode: a random episode before it changes nothing.
    rewards = label("pwil", dataset_of(random_episode(seed=3), expert), dataset_of(expert), alpha=2.0).rewards
    np.testing.assert_array_equal(rewards[T:], np.full(T, 2.0, np.float32))
    assert (rewards[:T] < 2.0).all()


def test_pwil_scales_by_the_expert_std_and_a_fixed_horizon():
    rng = np.random.default_rng(0)
    expert = rng.normal(size=(30, 3)) * [1.0, 10.0, 0.0]  # one constant dimension: its std counts as 1
    episode = expert[:20] + 0.1
    std = np.array([expert[:, 0].std(), expert[:, 1].std(), 1.0])
    cost = greedy_step_costs(episode / std, expert / std, horizon=25)
    (rewards,) = pwil_rewards([episode], expert, scale_dim=3, alpha=5.0, beta=5.0, horizon=25)
    np.testing.assert_allclose(rewards, 5.0 * np.exp(-5.0 * 25 / np.sqrt(3) * cost), rtol=1e-6)
    with pytest.raises(ValueError, match="longer than the horizon"):
        pwil_rewards([episode], expert, scale_dim=3, horizon=10)


# ---------------------------------------------------------------------------- SEABO


def test_seabo_neighbours_equal_a_brute_force_search():
    rng = np.random.default_rng(0)
    queries, keys = rng.normal(size=(300, 7)), rng.normal(size=(60, 7))
    distances, indices = nearest_expert(queries, keys)
    brute = cdist(queries, keys)
    np.testing.assert_array_equal(indices, brute.argmin(axis=1))
    np.testing.assert_allclose(distances, brute.min(axis=1), rtol=1e-12)


def test_seabo_labels_are_the_squashed_distance_over_s_a_next_s():
    expert = expert_episode()
    data = dataset_of(noisy(expert), random_episode(seed=3))
    experts = dataset_of(expert)
    keys = lambda d: np.concatenate([d.column("observation"), d.column("action"), d.column("next_observation")], 1)  # noqa: E731
    d = cdist(keys(data).astype(np.float64), keys(experts).astype(np.float64)).min(axis=1)
    labels = label("seabo", data, experts, alpha=10.0, beta=0.1, bias=-1.0)
    np.testing.assert_allclose(labels.rewards, 10.0 * np.exp(-0.1 * d / ACT) - 1.0, rtol=1e-6)
    assert labels.info["max_nearest_distance"] == pytest.approx(d.max())
    np.testing.assert_array_equal(label("seabo", experts, experts).rewards, np.ones(T, np.float32))


# ----------------------------------------------------------------- CLI and config


@pytest.mark.parametrize(
    "method, params",
    [("uds", []), ("pwil", ['atoms="obs"']), ("seabo", ["beta=1.0"]), ("oril", ["steps=20", "hidden=[16]"])],
)
def test_otpipe_label_runs_every_baseline(tmp_path, make_dataset, method, params):
    source = make_dataset(lengths=(6, 9, 4))
    out = tmp_path / "labelled"
    args = ["label", str(source), "--out", str(out), "--method", method, "--experts", "1"]
    result = CliRunner().invoke(app, args + [a for p in params for a in ("--param", p)])
    assert result.exit_code == 0, result.output
    labelled = read_dataset(out)
    assert labelled.meta.labeller["method"] == method and np.isfinite(labelled.column("reward")).all()
    bad = CliRunner().invoke(
        app, ["label", str(source), "--out", str(tmp_path / "bad"), "--method", method, "--param", "nope=1"]
    )
    assert bad.exit_code == 2 and "nope" in bad.output


def test_the_quickstart_config_holds_valid_baseline_settings():
    cfg = load_config("conf/quickstart.yaml", {"methods": [{"labeller": m} for m in ("uds", "oril", "pwil", "seabo")]})
    assert [m.name for m in cfg.methods] == ["iql+uds", "iql+oril", "iql+pwil", "iql+seabo"]
    for method, config_class in zip(cfg.resolved(), (UDSConfig, ORILConfig, PWILConfig, SEABOConfig)):
        assert method.labeller_config == config_class()  # the published defaults
